// slam_frontend --track: the detector over a sequence of frames with ByteTrack between them, as gnv2's
// Detector.track does: the model runs at min(--conf, the tracker's low threshold) so the tracker's second
// stage sees the weak candidates, the reported detections keep --conf, and the mask covers every track
// (a lost one at its predicted box for --hold seconds) plus this frame's detections above --conf.
#pragma once

namespace gnv2 {

// main() of `slam_frontend MODEL.onnx FRAME... --track [--fps F] [--conf F] [--iou F] [--classes a,b]
// [--dilate PX] [--hold S] [--buffer S] [--track-high F] [--track-low F] [--track-new F] [--mask-out DIR]`:
// frame i is at i / fps seconds; one JSON line per frame; exit codes as the one-frame mode.
int track_main(int argc, char** argv);

}  // namespace gnv2
