#include "detector.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <numeric>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

namespace gnv2 {

ModelInfo read_sidecar(const std::string& onnx_path) {
    const std::string path = onnx_path + ".json";
    if (!std::filesystem::is_regular_file(onnx_path)) throw std::runtime_error(onnx_path + ": model file not found");
    if (!std::filesystem::is_regular_file(path))
        throw std::runtime_error(path + ": sidecar not found; export with `gnv2 export --format onnx-opencv`");
    cv::FileStorage fs;
    try {
        fs.open(path, cv::FileStorage::READ | cv::FileStorage::FORMAT_JSON);
    } catch (const cv::Exception& e) {
        throw std::runtime_error(path + ": not readable JSON (" + e.msg + ")");
    }
    if (!fs.isOpened()) throw std::runtime_error(path + ": cannot open the sidecar");
    ModelInfo info;
    cv::FileNode names = fs["names"];
    for (int i = 0; i < static_cast<int>(names.size()); ++i) info.names.push_back(names[i].string());
    info.imgsz = static_cast<int>(fs["imgsz"].real());
    info.end2end = static_cast<int>(fs["end2end"].real()) != 0;
    info.model_name = fs["model_name"].string();
    if (info.names.empty() || info.imgsz <= 0)
        throw std::runtime_error(path + ": lacks names or imgsz; re-export with `gnv2 export --format onnx-opencv`");
    return info;
}

Letterboxed letterbox(const cv::Mat& frame, int size) {
    Letterboxed out;
    const int h = frame.rows, w = frame.cols;
    out.ratio = static_cast<double>(size) / std::max(h, w);
    cv::Mat resized = frame;
    if (out.ratio != 1.0) {
        // std::nearbyint rounds half to even, as Python's round() in gnv2's resize_long_side does
        const int nw = std::max(1, static_cast<int>(std::nearbyint(w * out.ratio)));
        const int nh = std::max(1, static_cast<int>(std::nearbyint(h * out.ratio)));
        cv::resize(frame, resized, cv::Size(nw, nh), 0, 0, cv::INTER_LINEAR);
    }
    out.left = (size - resized.cols) / 2;
    out.top = (size - resized.rows) / 2;
    const int right = size - resized.cols - out.left, bottom = size - resized.rows - out.top;
    cv::copyMakeBorder(resized, out.image, out.top, bottom, out.left, right, cv::BORDER_CONSTANT,
                       cv::Scalar::all(114));
    return out;
}

Detector::Detector(const std::string& onnx_path, DetectorOptions options)
    : info_(read_sidecar(onnx_path)), options_(options), net_(cv::dnn::readNetFromONNX(onnx_path)) {
    net_.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
    net_.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
}

std::vector<Detection> Detector::detect(const cv::Mat& frame, Letterboxed* used) {
    Letterboxed lb = letterbox(frame, info_.imgsz);
    cv::Mat blob = cv::dnn::blobFromImage(lb.image, 1.0, cv::Size(), cv::Scalar(), /*swapRB=*/true,
                                          /*crop=*/false, CV_32F);
    float* data = blob.ptr<float>();
    for (size_t i = 0; i < blob.total(); ++i) data[i] /= 255.0f;  // gnv2: .float().div_(255.0)
    net_.setInput(blob);
    std::vector<Detection> dets = decode(net_.forward());
    const float left = static_cast<float>(lb.left), top = static_cast<float>(lb.top);
    const float r = static_cast<float>(lb.ratio), fw = static_cast<float>(frame.cols);
    const float fh = static_cast<float>(frame.rows);
    for (Detection& d : dets) {  // gnv2.utils.boxes.scale_boxes + clip_boxes, in float32 as numpy does
        d.x1 = std::min(std::max((d.x1 - left) / r, 0.0f), fw);
        d.x2 = std::min(std::max((d.x2 - left) / r, 0.0f), fw);
        d.y1 = std::min(std::max((d.y1 - top) / r, 0.0f), fh);
        d.y2 = std::min(std::max((d.y2 - top) / r, 0.0f), fh);
    }
    if (used) *used = lb;
    return dets;
}

namespace {

// Indices of the `k` largest scores, best first (ties: lower index first).
std::vector<int> top_indices(const std::vector<float>& scores, size_t k) {
    std::vector<int> idx(scores.size());
    std::iota(idx.begin(), idx.end(), 0);
    k = std::min(k, idx.size());
    std::partial_sort(idx.begin(), idx.begin() + k, idx.end(), [&](int a, int b) {
        return scores[a] > scores[b] || (scores[a] == scores[b] && a < b);
    });
    idx.resize(k);
    return idx;
}

// Class-wise NMS (what torchvision's batched_nms computes), then the best `max_det` by score.
std::vector<Detection> nms_per_class(const std::vector<Detection>& cand, float iou, int max_det) {
    std::map<int, std::vector<int>> by_class;
    for (int i = 0; i < static_cast<int>(cand.size()); ++i) by_class[cand[i].cls].push_back(i);
    std::vector<Detection> kept;
    for (const auto& [cls, members] : by_class) {
        std::vector<cv::Rect2d> rects;
        std::vector<float> scores;
        for (int i : members) {
            const Detection& d = cand[i];
            rects.emplace_back(d.x1, d.y1, static_cast<double>(d.x2) - d.x1, static_cast<double>(d.y2) - d.y1);
            scores.push_back(d.score);
        }
        std::vector<int> keep;
        cv::dnn::NMSBoxes(rects, scores, 0.0f, iou, keep);  // candidates already passed conf (>= 0)
        for (int k : keep) kept.push_back(cand[members[k]]);
    }
    std::stable_sort(kept.begin(), kept.end(), [](const Detection& a, const Detection& b) { return a.score > b.score; });
    if (static_cast<int>(kept.size()) > max_det) kept.resize(max_det);
    return kept;
}

}  // namespace

std::vector<Detection> Detector::decode(const cv::Mat& out) const {
    if (out.dims != 3 || out.size[1] < 5)
        throw std::runtime_error("model output is not (1, 4+nc, anchors); export with --format onnx-opencv");
    const int nc = out.size[1] - 4, anchors = out.size[2];
    const float* p = out.ptr<float>();
    auto at = [&](int row, int a) { return p[static_cast<size_t>(row) * anchors + a]; };
    auto box = [&](int a, float score, int cls) {  // cxcywh -> xyxy as torchvision's box_convert
        const float cx = at(0, a), cy = at(1, a), w = at(2, a), h = at(3, a);
        return Detection{cx - 0.5f * w, cy - 0.5f * h, cx + 0.5f * w, cy + 0.5f * h, score, cls};
    };
    std::vector<Detection> dets;
    if (info_.end2end) {  // one-to-one head: the max_det best (anchor, class) pairs above conf
        std::vector<float> flat(static_cast<size_t>(anchors) * nc);
        for (int a = 0; a < anchors; ++a)
            for (int c = 0; c < nc; ++c) flat[static_cast<size_t>(a) * nc + c] = at(4 + c, a);
        for (int i : top_indices(flat, options_.max_det))
            if (flat[i] > options_.conf) dets.push_back(box(i / nc, flat[i], i % nc));
        return dets;
    }
    std::vector<Detection> cand;  // one candidate per anchor: its best class
    for (int a = 0; a < anchors; ++a) {
        int best = 0;
        for (int c = 1; c < nc; ++c)
            if (at(4 + c, a) > at(4 + best, a)) best = c;
        if (at(4 + best, a) > options_.conf) cand.push_back(box(a, at(4 + best, a), best));
    }
    if (static_cast<int>(cand.size()) > options_.max_nms) {
        std::vector<float> scores;
        for (const Detection& d : cand) scores.push_back(d.score);
        std::vector<Detection> top;
        for (int i : top_indices(scores, options_.max_nms)) top.push_back(cand[i]);
        cand.swap(top);
    }
    return nms_per_class(cand, options_.iou, options_.max_det);
}

}  // namespace gnv2
