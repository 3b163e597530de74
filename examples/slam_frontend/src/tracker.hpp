// ByteTrack, the C++ twin of gnv2/runtime/tracker.py: same defaults, same steps, double precision, so the
// same detection stream gives the same ids and the same masks (tests/export/test_slam_tracker.py).
//
// A Kalman filter per track on (cx, cy, aspect, h) with constant velocity (8 states, noise scaled by h with
// std weights 1/20 position and 1/160 velocity); the motion model steps once per update (dt = 1 frame) while
// the buffer and the hold are seconds. Per class, cost 1 - IoU, exact linear assignment:
//   1. score >= high against tracked and lost tracks (IoU >= match_iou)
//   2. low <= score < high against the tracked tracks left (IoU >= low_match_iou)
//   3. unconfirmed tracks against the high detections left (IoU >= match_iou); unmatched ones are dropped
//   4. a new track from each high detection left with score >= new_track
// A track is forgotten buffer_s after its last detection (checked before matching); a lost track is reported,
// and masked, at its predicted box for hold_s; a matched track reports its detection's box.
#pragma once

#include <array>
#include <vector>

namespace gnv2 {

struct TrackerConfig {
    double high = 0.5, low = 0.1, new_track = 0.6;
    double match_iou = 0.2, low_match_iou = 0.5;
    double buffer_s = 1.0, hold_s = 0.5;
    int min_hits = 2;
};

struct Box {
    double x1, y1, x2, y2;
};

struct BoxDetection {
    Box box;
    double score;
    int cls;
};

struct TrackedBox {
    int track_id;
    Box box;
    double score;
    int cls;
    bool predicted;  // no detection this frame: the motion model's box
    double age_s;    // seconds since the last detection (0 when matched this frame)
};

double box_iou(const Box& a, const Box& b);

// Min-cost assignment of an n x m cost matrix (row-major), exact; returns col of each row or -1.
std::vector<int> linear_assignment(const std::vector<double>& cost, int n, int m);

class ByteTracker {
public:
    explicit ByteTracker(TrackerConfig config = {}) : config_(config) {}
    // One frame at time t (seconds, non-decreasing; throws std::invalid_argument otherwise).
    std::vector<TrackedBox> update(const std::vector<BoxDetection>& dets, double t);
    void reset();
    const TrackerConfig& config() const { return config_; }

private:
    struct Track {
        int id, cls;
        bool lost = false, confirmed = false;
        int hits = 1;
        double t_last, score;
        Box box;
        std::array<double, 8> mean;
        std::array<double, 64> cov;
    };
    void stage(const std::vector<int>& tracks, const std::vector<int>& dets, double min_iou,
               const std::vector<BoxDetection>& in, const std::vector<Box>& pred, std::vector<int>& track_det,
               std::vector<bool>& det_used) const;

    TrackerConfig config_;
    std::vector<Track> tracks_;
    int next_id_ = 1;
    bool started_ = false;
    double last_t_ = 0.0;
};

}  // namespace gnv2
