// slam_frontend: one frame through a SLAM front end's first steps. Detect people and cows with a gnv2
// onnx-opencv export, mask them, detect ORB keypoints and drop those on the mask (the paper's
// dynamic-feature filter), then print boxes and the kept / dropped counts as one JSON object.
//
//   slam_frontend MODEL.onnx FRAME.jpg [--conf 0.25] [--iou 0.7] [--max-det 300] [--classes person,cow]
//                 [--dilate 8] [--features 1000] [--points] [--mask mask.png] [--draw drawn.jpg]
//   slam_frontend --replay DETS.txt [--mask-out DIR] ...   a recorded detection stream through the tracker (replay.hpp)
//   slam_frontend MODEL.onnx FRAME... --track [--fps 25] ...  frames through the detector and the tracker (track_frames.hpp)
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "detector.hpp"
#include "dynamic_filter.hpp"
#include "replay.hpp"
#include "text.hpp"
#include "track_frames.hpp"

namespace {

using gnv2::num;
using gnv2::number;
using gnv2::quoted;

struct Args {
    std::string model, frame, mask_out, draw_out;
    gnv2::DetectorOptions det;
    std::vector<std::string> classes;  // empty: the default mask classes (gnv2::DYNAMIC_CLASSES)
    int dilate = 8;
    int features = 1000;  // ORB-SLAM2's default per frame
    bool points = false;
};

const char* USAGE =
    "usage: slam_frontend MODEL.onnx FRAME [--conf F] [--iou F] [--max-det N] [--classes a,b] [--dilate PX]\n"
    "                     [--features N] [--points] [--mask OUT.png] [--draw OUT.jpg]\n";

Args parse(int argc, char** argv) {
    Args a;
    std::vector<std::string> pos;
    for (int i = 1; i < argc; ++i) {
        const std::string f = argv[i];
        auto value = [&]() -> std::string {
            if (i + 1 >= argc) throw std::invalid_argument(f + ": needs a value");
            return argv[++i];
        };
        if (f == "--conf") a.det.conf = static_cast<float>(number(f, value()));
        else if (f == "--iou") a.det.iou = static_cast<float>(number(f, value()));
        else if (f == "--max-det") a.det.max_det = static_cast<int>(number(f, value()));
        else if (f == "--classes") a.classes = gnv2::class_list(value());
        else if (f == "--dilate") a.dilate = static_cast<int>(number(f, value()));
        else if (f == "--features") a.features = static_cast<int>(number(f, value()));
        else if (f == "--points") a.points = true;
        else if (f == "--mask") a.mask_out = value();
        else if (f == "--draw") a.draw_out = value();
        else if (f.rfind("--", 0) == 0) throw std::invalid_argument(f + ": unknown flag");
        else pos.push_back(f);
    }
    if (pos.size() != 2) throw std::invalid_argument("expected MODEL.onnx and FRAME");
    if (a.det.conf < 0 || a.det.conf >= 1) throw std::invalid_argument("--conf: expected a value in [0, 1)");
    if (a.det.iou <= 0 || a.det.iou > 1) throw std::invalid_argument("--iou: expected a value in (0, 1]");
    if (a.det.max_det < 1 || a.features < 1 || a.dilate < 0)
        throw std::invalid_argument("--max-det and --features must be >= 1, --dilate >= 0");
    a.model = pos[0];
    a.frame = pos[1];
    return a;
}

std::string points_json(const std::vector<cv::KeyPoint>& kps) {
    std::string s = "[";
    for (size_t i = 0; i < kps.size(); ++i) s += (i ? ", [" : "[") + num(kps[i].pt.x) + ", " + num(kps[i].pt.y) + "]";
    return s + "]";
}

void draw(cv::Mat img, const std::vector<gnv2::Detection>& dets, const gnv2::KeypointSplit& split,
          const std::vector<std::string>& names, const std::string& path) {
    for (const auto& d : dets) {
        cv::rectangle(img, cv::Point2f(d.x1, d.y1), cv::Point2f(d.x2, d.y2), cv::Scalar(255, 128, 0), 2);
        cv::putText(img, names[d.cls] + " " + num(static_cast<int>(d.score * 100) / 100.0),
                    cv::Point2f(d.x1, std::max(d.y1 - 4.0f, 10.0f)), cv::FONT_HERSHEY_SIMPLEX, 0.45,
                    cv::Scalar(255, 128, 0), 1);
    }
    for (const auto& k : split.kept) cv::circle(img, k.pt, 3, cv::Scalar(0, 200, 0), 1);
    for (const auto& k : split.dropped) cv::circle(img, k.pt, 3, cv::Scalar(0, 0, 255), 1);
    if (!cv::imwrite(path, img)) throw std::runtime_error("--draw " + path + ": cannot write the image");
}

int run(const Args& a) {
    cv::Mat frame = cv::imread(a.frame, cv::IMREAD_COLOR);
    if (frame.empty()) throw std::runtime_error(a.frame + ": not a readable image");
    gnv2::Detector detector(a.model, a.det);
    const std::vector<int> dynamic = gnv2::class_indices(detector.info().names, a.classes);
    gnv2::Letterboxed lb;
    const std::vector<gnv2::Detection> dets = detector.detect(frame, &lb);
    const auto rects = gnv2::reject_rects(dets, dynamic, a.dilate);

    cv::Mat grey;
    cv::cvtColor(frame, grey, cv::COLOR_BGR2GRAY);
    std::vector<cv::KeyPoint> keypoints;
    cv::ORB::create(a.features)->detect(grey, keypoints);
    const gnv2::KeypointSplit split = gnv2::split_keypoints(keypoints, rects);
    if (!a.mask_out.empty() && !cv::imwrite(a.mask_out, gnv2::dynamic_mask(rects, frame.size())))
        throw std::runtime_error("--mask " + a.mask_out + ": cannot write the image");
    if (!a.draw_out.empty()) draw(frame.clone(), dets, split, detector.info().names, a.draw_out);

    const auto& names = detector.info().names;
    std::string classes;
    for (int c : dynamic) classes += (classes.empty() ? "" : ", ") + quoted(names[c]);  // the classes masked
    std::cout << "{\"opencv\": " << quoted(CV_VERSION) << ", \"model\": " << quoted(a.model)
              << ", \"frame\": " << quoted(a.frame) << ", \"width\": " << frame.cols << ", \"height\": " << frame.rows
              << ",\n \"imgsz\": " << detector.info().imgsz << ", \"end2end\": " << (detector.info().end2end ? "true" : "false")
              << ", \"ratio\": " << num(lb.ratio) << ", \"pad\": [" << lb.left << ", " << lb.top << "]"
              << ", \"conf\": " << num(a.det.conf, 6) << ", \"iou\": " << num(a.det.iou, 6)
              << ",\n \"detections\": [";
    for (size_t i = 0; i < dets.size(); ++i) {
        const auto& d = dets[i];
        const bool dyn = std::find(dynamic.begin(), dynamic.end(), d.cls) != dynamic.end();
        std::cout << (i ? ",\n   " : "\n   ") << "{\"box\": [" << num(d.x1) << ", " << num(d.y1) << ", " << num(d.x2)
                  << ", " << num(d.y2) << "], \"score\": " << num(d.score) << ", \"class\": " << d.cls
                  << ", \"name\": " << quoted(names[d.cls]) << ", \"dynamic\": " << (dyn ? "true" : "false") << "}";
    }
    std::cout << "],\n \"dynamic_classes\": [" << classes << "], \"dilate\": " << a.dilate
              << ", \"masked_boxes\": " << rects.size()
              << ",\n \"keypoints\": {\"detected\": " << keypoints.size() << ", \"kept\": " << split.kept.size()
              << ", \"dropped\": " << split.dropped.size() << "}";
    if (a.points)
        std::cout << ",\n \"points\": {\"kept\": " << points_json(split.kept) << ",\n            \"dropped\": "
                  << points_json(split.dropped) << "}";
    std::cout << "}" << std::endl;
    return 0;
}

int run_model(const Args& a) { return gnv2::with_model_errors(a, run); }

}  // namespace

int main(int argc, char** argv) {
    for (int i = 1; i < argc; ++i) {
        if (std::string(argv[i]) == "--replay") return gnv2::replay_main(argc, argv);
        if (std::string(argv[i]) == "--track") return gnv2::track_main(argc, argv);
    }
    return gnv2::cli_main([&] { return parse(argc, argv); }, run_model, USAGE);
}
