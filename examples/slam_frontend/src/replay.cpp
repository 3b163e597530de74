#include "replay.hpp"

#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "dynamic_filter.hpp"
#include "text.hpp"
#include "tracker.hpp"

namespace gnv2 {

namespace {

const char* REPLAY_USAGE =
    "usage: slam_frontend --replay DETS.txt [--mask-out DIR] [--classes a,b] [--dilate PX] [--conf F]\n"
    "                     [--hold S] [--buffer S]\n";

struct ReplayArgs {
    std::string dets, mask_dir;
    std::vector<std::string> classes;  // empty: the default mask classes (DYNAMIC_CLASSES)
    int dilate = 8;
    double conf = -1;  // also mask this frame's detections scoring above it (gnv2 track_mask's detections); < 0: off
    TrackerConfig tracker;
};

ReplayArgs parse_replay(int argc, char** argv) {
    ReplayArgs a;
    for (int i = 1; i < argc; ++i) {
        const std::string f = argv[i];
        auto value = [&]() -> std::string {
            if (i + 1 >= argc) throw std::invalid_argument(f + ": needs a value");
            return argv[++i];
        };
        if (f == "--replay") a.dets = value();
        else if (f == "--mask-out") a.mask_dir = value();
        else if (f == "--classes") a.classes = class_list(value());
        else if (f == "--dilate") a.dilate = static_cast<int>(number(f, value()));
        else if (f == "--conf") a.conf = number(f, value());
        else if (f == "--hold") a.tracker.hold_s = number(f, value());
        else if (f == "--buffer") a.tracker.buffer_s = number(f, value());
        else throw std::invalid_argument(f + ": not an option of --replay");
    }
    if (a.dilate < 0) throw std::invalid_argument("--dilate must be >= 0");
    if (a.conf != -1 && !(a.conf >= 0 && a.conf < 1)) throw std::invalid_argument("--conf: expected a value in [0, 1)");
    if (!(a.tracker.hold_s >= 0 && a.tracker.hold_s <= a.tracker.buffer_s))
        throw std::invalid_argument("--hold and --buffer: expected 0 <= hold <= buffer (seconds)");
    return a;
}

// The stream's lines, each read as a whole so an error can name its line.
class StreamReader {
public:
    explicit StreamReader(const std::string& path) : path_(path), in_(path) {
        if (!in_) throw std::runtime_error(path + ": cannot open the detection stream");
    }
    // The next line with anything on it besides a comment; false at the end.
    bool next(std::istringstream& tokens) {
        std::string line, probe;
        while (std::getline(in_, line)) {
            ++line_no_;
            line = line.substr(0, line.find('#'));
            if (std::istringstream(line) >> probe) {
                tokens.clear();
                tokens.str(line);
                return true;
            }
        }
        return false;
    }
    [[noreturn]] void fail(const std::string& what) const {
        throw std::runtime_error(path_ + ":" + std::to_string(line_no_) + ": " + what);
    }

private:
    std::string path_;
    std::ifstream in_;
    int line_no_ = 0;
};

template <typename... T>
void read_all(StreamReader& r, std::istringstream& s, const char* expected, T&... out) {
    std::string rest;
    if (!((s >> out) && ...) || (s >> rest)) r.fail(std::string("expected '") + expected + "'");
}

void print_frame(int index, double t, const std::vector<TrackedBox>& tracked, size_t masked) {
    std::cout << "{\"frame\": " << index << ", \"t\": " << num(t, 17) << ", \"masked_boxes\": " << masked
              << ", \"tracks\": " << tracks_json(tracked) << "}\n";
}

int replay(const ReplayArgs& a) {
    StreamReader reader(a.dets);
    std::istringstream s;
    std::string key;
    std::vector<std::string> names;
    std::vector<int> dynamic;
    cv::Size size(0, 0);
    ByteTracker tracker(a.tracker);
    int index = 0;
    while (reader.next(s)) {
        s >> key;
        if (key == "names") {
            std::string list;
            read_all(reader, s, "names a,b,c", list);
            names = split_commas(list);
            dynamic = class_indices(names, a.classes);
        } else if (key == "size") {
            read_all(reader, s, "size W H", size.width, size.height);
            if (size.width < 1 || size.height < 1) reader.fail("the frame size must be at least 1 x 1");
        } else if (key == "frame") {
            if (names.empty() || size.width == 0) reader.fail("'names' and 'size' must come before the first frame");
            double t = 0;
            int n = 0;
            read_all(reader, s, "frame T N", t, n);
            if (n < 0) reader.fail("a frame's detection count must be >= 0");
            std::vector<BoxDetection> dets(n);
            for (BoxDetection& d : dets) {
                if (!reader.next(s)) reader.fail("the stream ends inside a frame's detections");
                read_all(reader, s, "x1 y1 x2 y2 score cls", d.box.x1, d.box.y1, d.box.x2, d.box.y2, d.score, d.cls);
                if (d.cls < 0 || d.cls >= static_cast<int>(names.size())) reader.fail("class index out of 'names'");
            }
            std::vector<TrackedBox> tracked;
            try {
                tracked = tracker.update(dets, t);
            } catch (const std::invalid_argument& e) {
                reader.fail(e.what());
            }
            const std::vector<PixelRect> rects = track_rects(tracked, dets, a.conf, dynamic, a.dilate);
            if (!a.mask_dir.empty()) write_frame_mask(a.mask_dir, index, dynamic_mask(rects, size));
            print_frame(index++, t, tracked, rects.size());
        } else {
            reader.fail("unknown line '" + key + "' (expected names, size, frame or a detection)");
        }
    }
    std::cout.flush();
    return 0;
}

}  // namespace

std::string tracks_json(const std::vector<TrackedBox>& tracked) {
    std::string s = "[";
    for (size_t i = 0; i < tracked.size(); ++i) {
        const TrackedBox& tb = tracked[i];
        s += std::string(i ? ", " : "") + "{\"id\": " + std::to_string(tb.track_id) + ", \"box\": [" + num(tb.box.x1, 17) +
             ", " + num(tb.box.y1, 17) + ", " + num(tb.box.x2, 17) + ", " + num(tb.box.y2, 17) + "], \"score\": " +
             num(tb.score, 17) + ", \"class\": " + std::to_string(tb.cls) + ", \"predicted\": " +
             (tb.predicted ? "true" : "false") + ", \"age_s\": " + num(tb.age_s, 17) + "}";
    }
    return s + "]";
}

void write_frame_mask(const std::string& dir, int index, const cv::Mat& mask) {
    char name[32];
    std::snprintf(name, sizeof name, "/%06d.png", index);
    if (!cv::imwrite(dir + name, mask)) throw std::runtime_error("--mask-out " + dir + ": cannot write " + dir + name);
}

int replay_main(int argc, char** argv) {
    return cli_main([&] { return parse_replay(argc, argv); }, replay, REPLAY_USAGE);
}

}  // namespace gnv2
