"""`gnv2 predict --weights W(.pt|.onnx|.engine) --source image|folder|video|camera|URL|pipeline --out DIR`.

Ctrl-C on a video or live source writes what it has, prints the summary and exits 130 (the shell's
code for an interrupted command, so a script can tell a stopped run from a finished one).
"""

SOURCE_HELP = ("an image, a folder of images, a video file, a camera index (0), a stream URL (rtsp://, http(s)://) "
               "or a GStreamer pipeline (text with '!')")


def add_arguments(p):
    p.add_argument("--weights", required=True, help="gnv2 .pt weights, an exported .onnx or a TensorRT .engine")
    p.add_argument("--source", required=True, help=SOURCE_HELP)
    p.add_argument("--out", default="runs/predict", help="output folder (default runs/predict)")
    p.add_argument("--imgsz", type=int, default=None, help="input size (.pt, --dynamic exports; default trained)")
    p.add_argument("--conf", type=float, default=None,
                   help="score threshold (default: the best-F1 confidence saved with the weights, else 0.25)")
    p.add_argument("--iou", type=float, default=0.7, help="NMS IoU threshold (default 0.7)")
    p.add_argument("--max-det", type=int, default=300, help="detections kept per image (default 300)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    p.add_argument("--features", choices=["orb"], default=None,
                   help="draw ORB keypoints kept (green) and dropped (red) by the person/cow mask; counts in the JSON")
    p.add_argument("--nfeatures", type=int, default=1000, help="ORB keypoints per frame with --features (default 1000)")
    p.add_argument("--max-frames", type=int, default=None,
                   help="stop after N frames (images of a folder); default: all, or until Ctrl-C on a live source")
    p.add_argument("--reconnect", type=int, default=5,
                   help="tries to reopen a live source that stops delivering, waits doubling from 0.5 s (default 5; 0: none)")


def run(args):
    from gnv2.runtime.predict import StreamInterrupted, predict, stream_fps

    code = 0
    try:
        records = predict(args.weights, args.source, args.out, conf=args.conf, iou=args.iou, max_det=args.max_det,
                          threads=args.threads, imgsz=args.imgsz, features=args.features, nfeatures=args.nfeatures,
                          max_frames=args.max_frames, reconnect=args.reconnect)
    except StreamInterrupted as e:
        records, code = e.records, 130
    n = sum(len(r["detections"]) for r in records)
    if records and "frame" in records[0]:
        fps = stream_fps(records)
        rate = f", {fps:.1f} FPS" if fps else ""
        stopped = " (interrupted)" if code else ""
        print(f"{len(records)} frame(s), {n} detection(s){rate}{stopped} -> {args.out}")
    else:
        print(f"{len(records)} image(s), {n} detection(s) -> {args.out}")
    return code
