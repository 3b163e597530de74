// The paper's dynamic-feature filter: keypoints on people and cows belong to things that move, so a SLAM
// tracker must not use them. Same rules as gnv2.runtime.detector (reject_rects, dynamic_mask, filter_keypoints):
// each chosen box grown by `dilate` px becomes the half-open pixel rectangle [floor(x1 - d), ceil(x2 + d)) x
// [floor(y1 - d), ceil(y2 + d)); a keypoint at (x, y) is dropped iff pixel (floor x, floor y) is in one.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

#include "detector.hpp"
#include "tracker.hpp"

namespace gnv2 {

struct PixelRect {
    long long x1, y1, x2, y2;  // half-open, may reach outside the frame
};

// The default mask classes, used when --classes is not given (gnv2.runtime.classes.DYNAMIC_CLASSES).
extern const std::vector<std::string> DYNAMIC_CLASSES;

// Class indices of `wanted` names in `names`, gnv2.runtime.classes' rule: a name given with --classes that the
// model lacks throws std::runtime_error naming it and the model's first classes; `wanted` empty means the
// default DYNAMIC_CLASSES, and those the model lacks are a warning on stderr and nothing masked for them.
std::vector<int> class_indices(const std::vector<std::string>& names, const std::vector<std::string>& wanted);

// --classes a,b as names; an empty list is refused (std::invalid_argument), so it cannot mean the default.
std::vector<std::string> class_list(const std::string& value);

// The half-open pixel rectangle a box grown by `dilate` px touches.
PixelRect pixel_rect(double x1, double y1, double x2, double y2, int dilate);

std::vector<PixelRect> reject_rects(const std::vector<Detection>& dets, const std::vector<int>& classes, int dilate);
// The same rule on a tracker's report, matched and predicted boxes alike (gnv2.runtime.track_mask).
std::vector<PixelRect> reject_rects(const std::vector<TrackedBox>& tracked, const std::vector<int>& classes, int dilate);

// What the mask covers while tracking (gnv2.runtime.track_mask.tracked_mask): every reported track, matched or
// predicted, plus this frame's detections scoring above `conf` (conf < 0: tracks only).
std::vector<PixelRect> track_rects(const std::vector<TrackedBox>& tracked, const std::vector<BoxDetection>& dets,
                                   double conf, const std::vector<int>& classes, int dilate);

// uint8 mask, 255 where features are rejected (pass 255 - mask to an OpenCV detector to search elsewhere).
cv::Mat dynamic_mask(const std::vector<PixelRect>& rects, cv::Size frame);

bool is_dropped(const cv::Point2f& pt, const std::vector<PixelRect>& rects);

struct KeypointSplit {
    std::vector<cv::KeyPoint> kept, dropped;
};

KeypointSplit split_keypoints(const std::vector<cv::KeyPoint>& keypoints, const std::vector<PixelRect>& rects);

}  // namespace gnv2
