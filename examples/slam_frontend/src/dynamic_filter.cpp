#include "dynamic_filter.hpp"

#include <algorithm>
#include <cmath>
#include <iostream>
#include <stdexcept>

#include "text.hpp"

namespace gnv2 {

const std::vector<std::string> DYNAMIC_CLASSES{"person", "cow"};

namespace {
// "3 classes: person, dog, cat" (the first 8, then "...") for messages, as gnv2.runtime.classes.shown_names.
std::string shown_names(const std::vector<std::string>& names) {
    std::string head;
    for (size_t i = 0; i < names.size() && i < 8; ++i) head += (i ? ", " : "") + names[i];
    return std::to_string(names.size()) + " classes: " + head + (names.size() > 8 ? ", ..." : "");
}

std::string quoted_list(const std::vector<std::string>& items, const char* sep) {
    std::string s;
    for (const std::string& item : items) s += (s.empty() ? "" : sep) + ("'" + item + "'");
    return s;
}
}  // namespace

std::vector<int> class_indices(const std::vector<std::string>& names, const std::vector<std::string>& wanted) {
    const bool given = !wanted.empty();
    std::vector<int> out;
    std::vector<std::string> missing;
    for (const std::string& w : given ? wanted : DYNAMIC_CLASSES) {
        auto it = std::find(names.begin(), names.end(), w);
        if (it != names.end()) out.push_back(static_cast<int>(it - names.begin()));
        else missing.push_back(w);
    }
    if (missing.empty()) return out;
    if (given)
        throw std::runtime_error("--classes: " + quoted_list(missing, ", ") + (missing.size() > 1 ? " are" : " is") +
                                 " not among the model's classes (" + shown_names(names) + ")");
    std::cerr << "slam_frontend: warning: the model has no class " << quoted_list(missing, " or ") << " (its "
              << shown_names(names) << "): nothing is masked for " << (missing.size() > 1 ? "them" : "it")
              << " (the default mask classes: person, cow)\n";
    return out;
}

std::vector<std::string> class_list(const std::string& value) {
    std::vector<std::string> names = split_commas(value);
    if (names.empty()) throw std::invalid_argument("--classes: name at least one class (a,b)");
    return names;
}

PixelRect pixel_rect(double x1, double y1, double x2, double y2, int dilate) {
    const double d = dilate;
    return {static_cast<long long>(std::floor(x1 - d)), static_cast<long long>(std::floor(y1 - d)),
            static_cast<long long>(std::ceil(x2 + d)), static_cast<long long>(std::ceil(y2 + d))};
}

namespace {
bool chosen(const std::vector<int>& classes, int cls) {
    return std::find(classes.begin(), classes.end(), cls) != classes.end();
}
}  // namespace

std::vector<PixelRect> reject_rects(const std::vector<Detection>& dets, const std::vector<int>& classes, int dilate) {
    std::vector<PixelRect> rects;
    for (const Detection& det : dets)
        if (chosen(classes, det.cls)) rects.push_back(pixel_rect(det.x1, det.y1, det.x2, det.y2, dilate));
    return rects;
}

std::vector<PixelRect> reject_rects(const std::vector<TrackedBox>& tracked, const std::vector<int>& classes, int dilate) {
    std::vector<PixelRect> rects;
    for (const TrackedBox& tb : tracked)
        if (chosen(classes, tb.cls)) rects.push_back(pixel_rect(tb.box.x1, tb.box.y1, tb.box.x2, tb.box.y2, dilate));
    return rects;
}

std::vector<PixelRect> track_rects(const std::vector<TrackedBox>& tracked, const std::vector<BoxDetection>& dets,
                                   double conf, const std::vector<int>& classes, int dilate) {
    std::vector<TrackedBox> masked = tracked;
    for (const BoxDetection& d : dets)
        if (conf >= 0 && d.score > conf) masked.push_back({0, d.box, d.score, d.cls, false, 0.0});
    return reject_rects(masked, classes, dilate);
}

cv::Mat dynamic_mask(const std::vector<PixelRect>& rects, cv::Size frame) {
    cv::Mat mask = cv::Mat::zeros(frame, CV_8U);
    auto clamp = [](long long v, int hi) { return static_cast<int>(std::min<long long>(std::max(v, 0LL), hi)); };
    for (const PixelRect& r : rects) {
        const int x1 = clamp(r.x1, frame.width), x2 = clamp(r.x2, frame.width);
        const int y1 = clamp(r.y1, frame.height), y2 = clamp(r.y2, frame.height);
        if (x2 > x1 && y2 > y1) mask(cv::Rect(x1, y1, x2 - x1, y2 - y1)).setTo(255);
    }
    return mask;
}

bool is_dropped(const cv::Point2f& pt, const std::vector<PixelRect>& rects) {
    const double px = std::floor(static_cast<double>(pt.x)), py = std::floor(static_cast<double>(pt.y));
    for (const PixelRect& r : rects)
        if (px >= r.x1 && px < r.x2 && py >= r.y1 && py < r.y2) return true;
    return false;
}

KeypointSplit split_keypoints(const std::vector<cv::KeyPoint>& keypoints, const std::vector<PixelRect>& rects) {
    KeypointSplit split;
    for (const cv::KeyPoint& kp : keypoints) (is_dropped(kp.pt, rects) ? split.dropped : split.kept).push_back(kp);
    return split;
}

}  // namespace gnv2
