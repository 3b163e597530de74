// slam_frontend --replay: a recorded detection stream through the tracker and the mask, no model needed, so
// tests feed gnv2.runtime.tracker and this program the same detections and compare ids and masks.
//
// The stream is text, one token group per line ('#' starts a comment):
//   names person,cow,dog        the class names, index order (once, first)
//   size W H                    frame size in pixels (once, before the first frame)
//   frame T N                   a frame at T seconds with N detections, then N lines of
//   x1 y1 x2 y2 score cls       a box in frame pixels, its score and class index
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "tracker.hpp"

namespace gnv2 {

// The tracker's report as a JSON list of {id, box, score, class, predicted, age_s} (17 digits: exact doubles).
std::string tracks_json(const std::vector<TrackedBox>& tracked);
// DIR/000042.png for frame 42; throws std::runtime_error naming the file when it cannot be written.
void write_frame_mask(const std::string& dir, int index, const cv::Mat& mask);

// main() of `slam_frontend --replay DETS [--mask-out DIR] [--classes a,b] [--dilate PX] [--conf F] [--hold S]
// [--buffer S]`: tracks each frame, writes its mask (the tracks', plus with --conf the detections scoring above F)
// as DIR/000000.png, ... and prints one JSON line per frame; exit codes as the one-frame mode (0 done, 1 a file problem, 2 a bad flag).
int replay_main(int argc, char** argv);

}  // namespace gnv2
