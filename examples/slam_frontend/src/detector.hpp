// A gnv2 detector on OpenCV's DNN module: the C++ twin of gnv2.Detector for `gnv2 export --format onnx-opencv`.
//
// Every step copies gnv2's Python runtime so both give the same boxes on the same frame: the letterbox of
// gnv2/augment/geometry.py (linear resize of the long side to the input size with Python's round-half-even,
// grey 114 padding centred with floor division), RGB in [0, 1], the decode of gnv2's postprocess (best class
// per anchor above conf, class-wise NMS, max_det by score; or the top-k (anchor, class) pairs of a YOLOv10
// one-to-one head), then boxes mapped back to the frame and clipped to it.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/dnn.hpp>

namespace gnv2 {

struct Detection {
    float x1, y1, x2, y2;  // frame pixels, xyxy
    float score;
    int cls;
};

struct Letterboxed {
    cv::Mat image;  // size x size BGR
    double ratio;   // input pixel = frame pixel * ratio + pad
    int left, top;
};

struct DetectorOptions {
    float conf = 0.25f;   // gnv2.Detector's defaults
    float iou = 0.7f;
    int max_det = 300;
    int max_nms = 30000;  // candidates entering NMS at most (gnv2.runtime postprocess)
};

// What the `<model>.onnx.json` sidecar of an onnx-opencv export says.
struct ModelInfo {
    std::vector<std::string> names;
    int imgsz = 0;
    bool end2end = false;  // YOLOv10 one-to-one head: top-k, no NMS
    std::string model_name;
};

ModelInfo read_sidecar(const std::string& onnx_path);

// run(args) with OpenCV's own exceptions (a model its DNN module cannot take) turned into one line naming the model.
template <typename Args, typename Run>
int with_model_errors(const Args& args, Run run) {
    try {
        return run(args);
    } catch (const cv::Exception& e) {
        throw std::runtime_error(args.model + ": OpenCV " + CV_VERSION + " failed: " + e.err);
    }
}  // throws std::runtime_error naming the file
Letterboxed letterbox(const cv::Mat& frame, int size);

class Detector {
public:
    Detector(const std::string& onnx_path, DetectorOptions options = {});
    std::vector<Detection> detect(const cv::Mat& frame_bgr, Letterboxed* used = nullptr);
    const ModelInfo& info() const { return info_; }

private:
    std::vector<Detection> decode(const cv::Mat& output) const;  // (1, 4+nc, A) -> input-pixel detections
    ModelInfo info_;
    DetectorOptions options_;
    cv::dnn::Net net_;
};

}  // namespace gnv2
