#include "track_frames.hpp"

#include <algorithm>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "detector.hpp"
#include "dynamic_filter.hpp"
#include "replay.hpp"
#include "text.hpp"
#include "tracker.hpp"

namespace gnv2 {

namespace {

const char* TRACK_USAGE =
    "usage: slam_frontend MODEL.onnx FRAME... --track [--fps F] [--conf F] [--iou F] [--classes a,b] [--dilate PX]\n"
    "                     [--hold S] [--buffer S] [--track-high F] [--track-low F] [--track-new F] [--mask-out DIR]\n";

struct TrackArgs {
    std::string model, mask_dir;
    std::vector<std::string> frames;
    std::vector<std::string> classes;  // empty: the default mask classes (DYNAMIC_CLASSES)
    DetectorOptions det;
    TrackerConfig tracker;
    double fps = 25.0;
    int dilate = 8;
};

TrackArgs parse_track(int argc, char** argv) {
    TrackArgs a;
    std::vector<std::string> pos;
    for (int i = 1; i < argc; ++i) {
        const std::string f = argv[i];
        auto value = [&]() -> double {
            if (i + 1 >= argc) throw std::invalid_argument(f + ": needs a value");
            return number(f, argv[++i]);
        };
        if (f == "--track") continue;
        else if (f == "--fps") a.fps = value();
        else if (f == "--conf") a.det.conf = static_cast<float>(value());
        else if (f == "--iou") a.det.iou = static_cast<float>(value());
        else if (f == "--dilate") a.dilate = static_cast<int>(value());
        else if (f == "--hold") a.tracker.hold_s = value();
        else if (f == "--buffer") a.tracker.buffer_s = value();
        else if (f == "--track-high") a.tracker.high = value();
        else if (f == "--track-low") a.tracker.low = value();
        else if (f == "--track-new") a.tracker.new_track = value();
        else if (f == "--classes") {
            if (i + 1 >= argc) throw std::invalid_argument(f + ": needs a value");
            a.classes = class_list(argv[++i]);
        } else if (f == "--mask-out") {
            if (i + 1 >= argc) throw std::invalid_argument(f + ": needs a value");
            a.mask_dir = argv[++i];
        } else if (f.rfind("--", 0) == 0) throw std::invalid_argument(f + ": not an option of --track");
        else pos.push_back(f);
    }
    if (pos.size() < 2) throw std::invalid_argument("expected MODEL.onnx and at least one FRAME");
    if (!(a.fps > 0)) throw std::invalid_argument("--fps: expected a value > 0");
    if (a.det.conf < 0 || a.det.conf >= 1) throw std::invalid_argument("--conf: expected a value in [0, 1)");
    if (a.det.iou <= 0 || a.det.iou > 1) throw std::invalid_argument("--iou: expected a value in (0, 1]");
    if (a.dilate < 0) throw std::invalid_argument("--dilate must be >= 0");
    const TrackerConfig& t = a.tracker;
    if (!(t.low >= 0 && t.low <= t.high && t.high <= 1 && t.new_track >= 0 && t.new_track <= 1))
        throw std::invalid_argument("--track-low, --track-high, --track-new: expected 0 <= low <= high <= 1, new in [0, 1]");
    if (!(t.hold_s >= 0 && t.hold_s <= t.buffer_s))
        throw std::invalid_argument("--hold and --buffer: expected 0 <= hold <= buffer (seconds)");
    a.model = pos[0];
    a.frames.assign(pos.begin() + 1, pos.end());
    return a;
}

std::string detections_json(const std::vector<BoxDetection>& dets, double conf) {
    std::string s = "[";
    for (const BoxDetection& d : dets) {
        if (!(d.score > conf)) continue;
        s += std::string(s.size() > 1 ? ", " : "") + "{\"box\": [" + num(d.box.x1) + ", " + num(d.box.y1) + ", " +
             num(d.box.x2) + ", " + num(d.box.y2) + "], \"score\": " + num(d.score) + ", \"class\": " +
             std::to_string(d.cls) + "}";
    }
    return s + "]";
}

int track(const TrackArgs& a) {
    DetectorOptions candidates = a.det;
    candidates.conf = std::min(a.det.conf, static_cast<float>(a.tracker.low));  // the tracker's second stage needs them
    Detector detector(a.model, candidates);
    const std::vector<int> dynamic = class_indices(detector.info().names, a.classes);
    ByteTracker tracker(a.tracker);
    for (size_t i = 0; i < a.frames.size(); ++i) {
        const cv::Mat frame = cv::imread(a.frames[i], cv::IMREAD_COLOR);
        if (frame.empty()) throw std::runtime_error(a.frames[i] + ": not a readable image");
        std::vector<BoxDetection> dets;
        for (const Detection& d : detector.detect(frame)) dets.push_back({{d.x1, d.y1, d.x2, d.y2}, d.score, d.cls});
        const double t = static_cast<double>(i) / a.fps;
        const std::vector<TrackedBox> tracked = tracker.update(dets, t);
        const std::vector<PixelRect> rects = track_rects(tracked, dets, a.det.conf, dynamic, a.dilate);
        if (!a.mask_dir.empty()) write_frame_mask(a.mask_dir, static_cast<int>(i), dynamic_mask(rects, frame.size()));
        std::cout << "{\"frame\": " << quoted(a.frames[i]) << ", \"t\": " << num(t, 17)
                  << ", \"detections\": " << detections_json(dets, a.det.conf) << ", \"tracks\": " << tracks_json(tracked)
                  << ", \"masked_boxes\": " << rects.size() << "}\n";
    }
    std::cout.flush();
    return 0;
}

int track_model(const TrackArgs& a) { return with_model_errors(a, track); }

}  // namespace

int track_main(int argc, char** argv) {
    return cli_main([&] { return parse_track(argc, argv); }, track_model, TRACK_USAGE);
}

}  // namespace gnv2
