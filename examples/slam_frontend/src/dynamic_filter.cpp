#include "dynamic_filter.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace gnv2 {

std::vector<int> class_indices(const std::vector<std::string>& names, const std::vector<std::string>& wanted) {
    std::vector<int> out;
    for (const std::string& w : wanted) {
        auto it = std::find(names.begin(), names.end(), w);
        if (it != names.end()) out.push_back(static_cast<int>(it - names.begin()));
    }
    if (out.empty() && !wanted.empty()) {
        std::string all;
        for (const std::string& n : names) all += (all.empty() ? "" : ",") + n;
        throw std::runtime_error("--classes: none of the names is among the model's classes (" + all + ")");
    }
    return out;
}

std::vector<PixelRect> reject_rects(const std::vector<Detection>& dets, const std::vector<int>& classes, int dilate) {
    std::vector<PixelRect> rects;
    const double d = dilate;
    for (const Detection& det : dets) {
        if (std::find(classes.begin(), classes.end(), det.cls) == classes.end()) continue;
        rects.push_back({static_cast<long long>(std::floor(static_cast<double>(det.x1) - d)),
                         static_cast<long long>(std::floor(static_cast<double>(det.y1) - d)),
                         static_cast<long long>(std::ceil(static_cast<double>(det.x2) + d)),
                         static_cast<long long>(std::ceil(static_cast<double>(det.y2) + d))});
    }
    return rects;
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
