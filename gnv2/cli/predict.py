"""`gnv2 predict --weights W(.pt|.onnx|.engine) --source image|folder|video|camera|URL|pipeline --out DIR`.

Ctrl-C on a video or live source writes what it has, prints the summary and exits 130 (the shell's
code for an interrupted command, so a script can tell a stopped run from a finished one).
"""

SOURCE_HELP = ("an image, a folder of images, a video file, a camera index (0), a stream URL (rtsp://, http(s)://) "
               "or a GStreamer pipeline (text with '!')")


def add_arguments(p):
    add_source_arguments(p, "runs/predict")
    p.add_argument("--features", choices=["orb"], default=None,
                   help="draw ORB keypoints kept (green) and dropped (red) by the person/cow mask; counts in the JSON")
    p.add_argument("--nfeatures", type=int, default=1000, help="ORB keypoints per frame with --features (default 1000)")


def add_source_arguments(p, out):
    """The flags ``gnv2 predict`` and ``gnv2 track`` share: weights, detector settings, the source and its reading."""
    p.add_argument("--weights", required=True, help="gnv2 .pt weights, an exported .onnx or a TensorRT .engine")
    p.add_argument("--source", required=True, help=SOURCE_HELP)
    p.add_argument("--out", default=out, help=f"output folder (default {out})")
    p.add_argument("--imgsz", type=int, default=None, help="input size (.pt, --dynamic exports; default trained)")
    p.add_argument("--conf", type=float, default=None,
                   help="score threshold (default: the best-F1 confidence saved with the weights, else 0.25)")
    p.add_argument("--iou", type=float, default=0.7, help="NMS IoU threshold (default 0.7)")
    p.add_argument("--max-det", type=int, default=300, help="detections kept per image (default 300)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    p.add_argument("--max-frames", type=int, default=None,
                   help="stop after N frames (images of a folder); default: all, or until Ctrl-C on a live source")
    p.add_argument("--reconnect", type=int, default=5,
                   help="tries to reopen a live source that stops delivering, waits doubling from 0.5 s (default 5; 0: none)")
    p.add_argument("--credentials-env", metavar="VAR", default=None,
                   help="a stream URL's user:password from environment variable VAR (not on the command line, "
                        "where ps shows it)")
    p.add_argument("--credentials-file", metavar="FILE", default=None,
                   help="a stream URL's user:password from FILE (one line; not readable by every user: chmod 600)")
    p.add_argument("--verbose", action="store_true",
                   help="keep OpenCV's and FFmpeg's own messages (redacted) in OUT/videoio.log")


def source_settings(args):
    """The keyword arguments of ``add_source_arguments``' flags for the runtime call (predict, track), with
    OpenCV's and FFmpeg's output set up first: FFmpeg reads its level once, before any capture opens."""
    from gnv2.runtime.credentials import credentials_from
    from gnv2.runtime.videoio import quiet_process

    quiet_process(args.verbose)
    return dict(conf=args.conf, iou=args.iou, max_det=args.max_det, threads=args.threads, imgsz=args.imgsz,
                max_frames=args.max_frames, reconnect=args.reconnect,
                credentials=credentials_from(args.credentials_env, args.credentials_file),
                log=f"{args.out}/videoio.log" if args.verbose else None)


def run(args):
    settings = source_settings(args)
    from gnv2.runtime.predict import StreamInterrupted, predict

    code = 0
    try:
        records = predict(args.weights, args.source, args.out, features=args.features, nfeatures=args.nfeatures,
                          **settings)
    except StreamInterrupted as e:
        records, code = e.records, 130
    print_summary(records, code, args.out, f"{sum(len(r['detections']) for r in records)} detection(s)")
    return code


def print_summary(records, code, out, counted):
    """``300 frame(s), 412 detection(s), 14.2 FPS -> runs/predict`` (``(interrupted)`` after Ctrl-C)."""
    from gnv2.runtime.predict import stream_fps

    if records and "frame" in records[0]:
        fps = stream_fps(records)
        rate = f", {fps:.1f} FPS" if fps else ""
        stopped = " (interrupted)" if code else ""
        print(f"{len(records)} frame(s), {counted}{rate}{stopped} -> {out}")
    else:
        print(f"{len(records)} image(s), {counted} -> {out}")
