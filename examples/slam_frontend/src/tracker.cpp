#include "tracker.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace gnv2 {

namespace {

constexpr double STD_POSITION = 1.0 / 20, STD_VELOCITY = 1.0 / 160;
constexpr double GATED = 1e3;  // a pair below the IoU gate: above any sum of real costs (as tracker.py)

using Vec8 = std::array<double, 8>;
using Mat8 = std::array<double, 64>;  // row-major

std::array<double, 4> xyah(const Box& b) {
    const double w = b.x2 - b.x1, h = b.y2 - b.y1;
    return {b.x1 + w / 2, b.y1 + h / 2, w / h, h};
}

Box xyxy(const Vec8& m) {
    const double w = m[2] * m[3], h = m[3];
    return {m[0] - w / 2, m[1] - h / 2, m[0] + w / 2, m[1] + h / 2};
}

// std devs [w h, w h, aspect_std, w h]
std::array<double, 4> noise_std(double h, double w, double aspect_std) { return {w * h, w * h, aspect_std, w * h}; }

void kalman_init(const std::array<double, 4>& z, Vec8& mean, Mat8& cov) {
    const auto p = noise_std(z[3], 2 * STD_POSITION, 1e-2), v = noise_std(z[3], 10 * STD_VELOCITY, 1e-5);
    cov.fill(0.0);
    for (int i = 0; i < 4; ++i) {
        mean[i] = z[i];
        mean[i + 4] = 0.0;
        cov[i * 9] = p[i] * p[i];
        cov[(i + 4) * 9] = v[i] * v[i];
    }
}

// F P F^T for dt = 1 in blocks [[A, B], [B^T, C]] -> [[A + B + B^T + C, B + C], [B^T + C, C]], plus Q.
void kalman_predict(Vec8& mean, Mat8& cov) {
    const auto qp = noise_std(mean[3], STD_POSITION, 1e-2), qv = noise_std(mean[3], STD_VELOCITY, 1e-5);
    for (int i = 0; i < 4; ++i) mean[i] = mean[i] + mean[i + 4];
    Mat8 out;
    auto at = [&](int r, int c) { return cov[r * 8 + c]; };
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) {
            const double a = at(r, c), b = at(r, c + 4), bt = at(r + 4, c), cc = at(r + 4, c + 4);
            out[r * 8 + c] = a + b + bt + cc;
            out[r * 8 + c + 4] = b + cc;
            out[(r + 4) * 8 + c] = bt + cc;
            out[(r + 4) * 8 + c + 4] = cc;
        }
    for (int i = 0; i < 4; ++i) {
        out[i * 9] += qp[i] * qp[i];
        out[(i + 4) * 9] += qv[i] * qv[i];
    }
    cov = out;
}

// Solve S X = B for a 4 x 4 S and a 4 x 8 B (Gaussian elimination, partial pivoting); B becomes X.
void solve4(std::array<double, 16> s, std::array<double, 32>& b) {
    for (int k = 0; k < 4; ++k) {
        int piv = k;
        for (int r = k + 1; r < 4; ++r)
            if (std::fabs(s[r * 4 + k]) > std::fabs(s[piv * 4 + k])) piv = r;
        if (piv != k) {
            for (int c = 0; c < 4; ++c) std::swap(s[k * 4 + c], s[piv * 4 + c]);
            for (int c = 0; c < 8; ++c) std::swap(b[k * 8 + c], b[piv * 8 + c]);
        }
        for (int r = k + 1; r < 4; ++r) {
            const double f = s[r * 4 + k] / s[k * 4 + k];
            for (int c = k; c < 4; ++c) s[r * 4 + c] -= f * s[k * 4 + c];
            for (int c = 0; c < 8; ++c) b[r * 8 + c] -= f * b[k * 8 + c];
        }
    }
    for (int k = 3; k >= 0; --k)
        for (int c = 0; c < 8; ++c) {
            double v = b[k * 8 + c];
            for (int j = k + 1; j < 4; ++j) v -= s[k * 4 + j] * b[j * 8 + c];
            b[k * 8 + c] = v / s[k * 4 + k];
        }
}

void kalman_update(Vec8& mean, Mat8& cov, const std::array<double, 4>& z) {
    const auto r = noise_std(mean[3], STD_POSITION, 1e-1);
    std::array<double, 16> s;
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) s[i * 4 + j] = cov[i * 8 + j] + (i == j ? r[i] * r[i] : 0.0);
    std::array<double, 32> x;  // S^-1 P[:4, :], so gain = x^T (8 x 4)
    for (int i = 0; i < 4; ++i)
        for (int c = 0; c < 8; ++c) x[i * 8 + c] = cov[i * 8 + c];
    solve4(s, x);
    auto gain = [&](int row, int k) { return x[k * 8 + row]; };
    std::array<double, 4> innov;
    for (int k = 0; k < 4; ++k) innov[k] = z[k] - mean[k];
    for (int i = 0; i < 8; ++i) {
        double d = 0.0;
        for (int k = 0; k < 4; ++k) d += gain(i, k) * innov[k];
        mean[i] += d;
    }
    std::array<double, 32> gs;  // gain S (8 x 4)
    for (int i = 0; i < 8; ++i)
        for (int j = 0; j < 4; ++j) {
            double d = 0.0;
            for (int k = 0; k < 4; ++k) d += gain(i, k) * s[k * 4 + j];
            gs[i * 4 + j] = d;
        }
    for (int i = 0; i < 8; ++i)
        for (int j = 0; j < 8; ++j) {
            double d = 0.0;
            for (int k = 0; k < 4; ++k) d += gs[i * 4 + k] * gain(j, k);
            cov[i * 8 + j] -= d;
        }
}

}  // namespace

double box_iou(const Box& a, const Box& b) {
    const double w = std::max(std::min(a.x2, b.x2) - std::max(a.x1, b.x1), 0.0);
    const double h = std::max(std::min(a.y2, b.y2) - std::max(a.y1, b.y1), 0.0);
    const double inter = w * h;
    const double uni = (a.x2 - a.x1) * (a.y2 - a.y1) + (b.x2 - b.x1) * (b.y2 - b.y1) - inter;
    return uni > 0 ? inter / uni : 0.0;
}

// Shortest augmenting paths with row and column potentials (the Hungarian method in O(n^2 m)); rows <= cols,
// else it solves the transpose. Exact: the same optimum as scipy's linear_sum_assignment; where two
// assignments cost exactly the same, the one chosen may differ.
std::vector<int> linear_assignment(const std::vector<double>& cost, int n, int m) {
    const bool flip = n > m;
    const int rows = flip ? m : n, cols = flip ? n : m;
    auto c = [&](int i, int j) { return flip ? cost[static_cast<size_t>(j) * m + i] : cost[static_cast<size_t>(i) * m + j]; };
    const double inf = std::numeric_limits<double>::infinity();
    std::vector<double> u(rows + 1, 0.0), v(cols + 1, 0.0);
    std::vector<int> owner(cols + 1, 0), way(cols + 1, 0);  // owner[j]: the row (1-based) holding column j
    for (int i = 1; i <= rows; ++i) {
        owner[0] = i;
        int j0 = 0;
        std::vector<double> minv(cols + 1, inf);
        std::vector<char> used(cols + 1, 0);
        do {
            used[j0] = 1;
            const int i0 = owner[j0];
            int j1 = 0;
            double delta = inf;
            for (int j = 1; j <= cols; ++j) {
                if (used[j]) continue;
                const double cur = c(i0 - 1, j - 1) - u[i0] - v[j];
                if (cur < minv[j]) minv[j] = cur, way[j] = j0;
                if (minv[j] < delta) delta = minv[j], j1 = j;
            }
            for (int j = 0; j <= cols; ++j) {
                if (used[j]) u[owner[j]] += delta, v[j] -= delta;
                else minv[j] -= delta;
            }
            j0 = j1;
        } while (owner[j0] != 0);
        do {
            const int j1 = way[j0];
            owner[j0] = owner[j1];
            j0 = j1;
        } while (j0);
    }
    std::vector<int> out(n, -1);
    for (int j = 1; j <= cols; ++j) {
        if (owner[j] == 0) continue;
        if (flip) out[j - 1] = owner[j] - 1;
        else out[owner[j] - 1] = j - 1;
    }
    return out;
}

void ByteTracker::reset() {
    tracks_.clear();
    next_id_ = 1;
    started_ = false;
}

// Pairs of one class with IoU >= min_iou, by min-cost assignment on 1 - IoU over the rows and columns that
// have any such pair (tracker.match).
void ByteTracker::stage(const std::vector<int>& tracks, const std::vector<int>& dets, double min_iou,
                        const std::vector<BoxDetection>& in, const std::vector<Box>& pred,
                        std::vector<int>& track_det, std::vector<bool>& det_used) const {
    const size_t n = tracks.size(), m = dets.size();
    std::vector<double> iou(n * m);
    std::vector<char> allowed(n * m);
    std::vector<char> row_any(n, 0), col_any(m, 0);
    for (size_t i = 0; i < n; ++i)
        for (size_t j = 0; j < m; ++j) {
            iou[i * m + j] = box_iou(pred[tracks[i]], in[dets[j]].box);
            allowed[i * m + j] = tracks_[tracks[i]].cls == in[dets[j]].cls && iou[i * m + j] >= min_iou;
            if (allowed[i * m + j]) row_any[i] = col_any[j] = 1;
        }
    std::vector<int> rows, cols;
    for (size_t i = 0; i < n; ++i) if (row_any[i]) rows.push_back(static_cast<int>(i));
    for (size_t j = 0; j < m; ++j) if (col_any[j]) cols.push_back(static_cast<int>(j));
    if (rows.empty()) return;
    const int r = static_cast<int>(rows.size()), c = static_cast<int>(cols.size());
    std::vector<double> cost(static_cast<size_t>(r) * c);
    for (int i = 0; i < r; ++i)
        for (int j = 0; j < c; ++j) {
            const size_t k = rows[i] * m + cols[j];
            cost[static_cast<size_t>(i) * c + j] = allowed[k] ? 1.0 - iou[k] : GATED;
        }
    const std::vector<int> col_of = linear_assignment(cost, r, c);
    for (int i = 0; i < r; ++i) {
        if (col_of[i] < 0 || !allowed[rows[i] * m + cols[col_of[i]]]) continue;
        track_det[tracks[rows[i]]] = dets[cols[col_of[i]]];
        det_used[dets[cols[col_of[i]]]] = true;
    }
}

std::vector<TrackedBox> ByteTracker::update(const std::vector<BoxDetection>& all, double t) {
    const TrackerConfig& cfg = config_;
    if (!std::isfinite(t)) throw std::invalid_argument("a frame's time must be a finite number of seconds");
    if (started_ && t < last_t_)
        throw std::invalid_argument("time " + std::to_string(t) + " s is before the previous frame's " +
                                    std::to_string(last_t_) + " s; timestamps must not decrease");
    const bool first_frame = !started_ || t - last_t_ > cfg.buffer_s;
    started_ = true;
    last_t_ = t;
    tracks_.erase(std::remove_if(tracks_.begin(), tracks_.end(),
                                 [&](const Track& tr) { return !(t - tr.t_last <= cfg.buffer_s); }),
                  tracks_.end());
    std::vector<BoxDetection> dets;
    for (const BoxDetection& d : all)
        if (d.box.x2 > d.box.x1 && d.box.y2 > d.box.y1) dets.push_back(d);

    std::vector<Box> pred;
    for (Track& tr : tracks_) {
        if (tr.lost) tr.mean[7] = 0.0;  // a lost box keeps its size
        kalman_predict(tr.mean, tr.cov);
        pred.push_back(xyxy(tr.mean));
    }
    std::vector<int> track_det(tracks_.size(), -1);
    std::vector<bool> det_used(dets.size(), false);
    std::vector<int> high, low, sel;
    for (size_t j = 0; j < dets.size(); ++j) {
        if (dets[j].score >= cfg.high) high.push_back(static_cast<int>(j));
        else if (dets[j].score >= cfg.low) low.push_back(static_cast<int>(j));
    }
    auto unused = [&](const std::vector<int>& idx) {
        std::vector<int> out;
        for (int j : idx) if (!det_used[j]) out.push_back(j);
        return out;
    };
    auto select = [&](auto pick) {
        sel.clear();
        for (size_t i = 0; i < tracks_.size(); ++i) if (pick(tracks_[i], track_det[i] >= 0)) sel.push_back(static_cast<int>(i));
        return sel;
    };
    stage(select([](const Track& tr, bool) { return tr.confirmed; }), high, cfg.match_iou, dets, pred, track_det, det_used);
    stage(select([](const Track& tr, bool m) { return tr.confirmed && !m && !tr.lost; }), unused(low),
          cfg.low_match_iou, dets, pred, track_det, det_used);
    stage(select([](const Track& tr, bool) { return !tr.confirmed; }), unused(high), cfg.match_iou, dets, pred,
          track_det, det_used);

    std::vector<Track> kept;
    for (size_t i = 0; i < tracks_.size(); ++i) {
        Track tr = tracks_[i];
        if (track_det[i] >= 0) {
            const BoxDetection& d = dets[track_det[i]];
            kalman_update(tr.mean, tr.cov, xyah(d.box));
            tr.box = d.box, tr.score = d.score, tr.t_last = t, tr.lost = false;
            tr.hits += 1;
            tr.confirmed = tr.confirmed || tr.hits >= cfg.min_hits;
        } else {
            tr.lost = true;
            tr.box = pred[i];
        }
        if (tr.confirmed || track_det[i] >= 0) kept.push_back(tr);  // an unconfirmed track that misses is dropped
    }
    for (int j : high) {
        if (det_used[j] || dets[j].score < cfg.new_track) continue;
        Track tr;
        tr.id = next_id_++, tr.cls = dets[j].cls, tr.confirmed = first_frame || cfg.min_hits <= 1;
        tr.t_last = t, tr.score = dets[j].score, tr.box = dets[j].box;
        kalman_init(xyah(dets[j].box), tr.mean, tr.cov);
        kept.push_back(tr);
    }
    tracks_ = std::move(kept);

    std::vector<TrackedBox> out;
    for (const Track& tr : tracks_) {
        const double age = t - tr.t_last;
        if (tr.confirmed && (!tr.lost || age <= cfg.hold_s))
            out.push_back({tr.id, tr.box, tr.score, tr.cls, tr.lost, tr.lost ? age : 0.0});
    }
    std::sort(out.begin(), out.end(), [](const TrackedBox& a, const TrackedBox& b) { return a.track_id < b.track_id; });
    return out;
}

}  // namespace gnv2
