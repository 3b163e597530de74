"""`gnv2 predict --weights W(.pt|.onnx|.engine) --source image|folder|video|camera|URL|pipeline [--out DIR]`.

A line per image or frame (what was found, ms), a speed line, then the summary; without --out each run
gets a new folder, runs/predict/exp, exp2, ... (--project, --name, --exist-ok as the reference has them).

Ctrl-C on a video or live source writes what it has, prints the summary and exits 130 (the shell's
code for an interrupted command, so a script can tell a stopped run from a finished one).
"""

PROJECT, NAME = "runs/predict", "exp"  # a run's folder: runs/predict/exp, exp2, ... (train's next_run_dir)
SOURCE_HELP = ("an image, a folder of images, a video file, a camera index (0), a stream URL (rtsp://, http(s)://) "
               "or a GStreamer pipeline (text with '!')")


def add_arguments(p):
    add_source_arguments(p, None)
    p.add_argument("--project", default=None, help=f"folder of the run folders (default {PROJECT})")
    p.add_argument("--name", default=None, help=f"run folder name (default {NAME}; taken: {NAME}2, {NAME}3, ...)")
    p.add_argument("--exist-ok", action="store_true", help="write into --project/--name even if it exists")
    p.add_argument("--classes", nargs="+", default=None, metavar="CLASS",
                   help="keep only these classes: names or indices (person cow, 0,2 or [0,2])")
    p.add_argument("--agnostic-nms", action="store_true", help="suppress overlapping boxes across classes too")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: cpu for a .pt, onnxruntime's "
                                                  "choice for an .onnx)")
    p.add_argument("--half", action="store_true", help="FP16 inference of a .pt on CUDA (refused on a CPU)")
    p.add_argument("--save-txt", action="store_true", help="YOLO labels per image in OUT/labels (class cx cy w h)")
    p.add_argument("--save-conf", action="store_true", help="with --save-txt: the score as a sixth column")
    p.add_argument("--features", choices=["orb"], default=None,
                   help="draw ORB keypoints kept (green) and dropped (red) by the person/cow mask; counts in the JSON")
    p.add_argument("--nfeatures", type=int, default=1000, help="ORB keypoints per frame with --features (default 1000)")


def parse_classes(tokens):
    """``--classes`` tokens as class names and indices: ``person cow``, ``0,2``, ``[0, 2]`` (key=value's form)."""
    from gnv2.utils.errors import UserError

    if tokens is None:
        return None
    items = [t.strip(" []()'\"") for token in tokens for t in str(token).split(",")]
    classes = [int(t) if t.isdigit() else t for t in items if t]
    if not classes:
        raise UserError(f"--classes {' '.join(tokens)!r}: name at least one class (a name or an index)")
    return classes


def output_folder(args):
    """--out as given, else a new --project/--name per run (train's rule); both kinds at once are refused."""
    from gnv2.runtime.predict import predict_folder
    from gnv2.utils.errors import UserError

    if args.out is not None:
        if args.project is not None or args.name is not None:
            raise UserError(f"--out {args.out} and --project/--name both name the output folder; give one "
                            f"(--out: that folder; --project/--name: a new folder per run)")
        return args.out
    return str(predict_folder(None, args.project or PROJECT, args.name or NAME, args.exist_ok))


def add_source_arguments(p, out):
    """The flags ``gnv2 predict`` and ``gnv2 track`` share: weights, detector settings, the source and its reading."""
    from gnv2.utils.defaults import load_deploy_defaults

    p.add_argument("--weights", required=True, help="gnv2 .pt weights, an exported .onnx or a TensorRT .engine")
    p.add_argument("--source", required=True, help=SOURCE_HELP)
    p.add_argument("--out", default=out, help=f"output folder (default {out or 'a new --project/--name per run'})")
    p.add_argument("--imgsz", type=int, default=None, help="input size (.pt, --dynamic exports; default trained)")
    deploy = load_deploy_defaults()  # the deploy card's fallbacks, stated once
    p.add_argument("--conf", type=float, default=None, help="score threshold (default: the best-F1 confidence "
                   f"saved with the weights, else {deploy['conf']})")
    p.add_argument("--iou", type=float, default=None, help=f"NMS IoU threshold (default {deploy['iou']})")
    p.add_argument("--max-det", type=int, default=None, help=f"detections kept per image (default {deploy['max_det']})")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    p.add_argument("--precision", choices=("fp32", "bf16"), default=None,
                   help="where the runtime offers BF16 (OpenVINO): default bf16 on CPUs with AMX or AVX-512-BF16, "
                        "else fp32; fp32 forces FP32")
    p.add_argument("--max-frames", type=int, default=None,
                   help="stop after N frames (images of a folder); default: all, or until Ctrl-C on a live source")
    p.add_argument("--vid-stride", type=int, default=1, metavar="N",
                   help="keep every N-th frame of a video or live source (the rest skipped undecoded), every N-th "
                        "image of a folder (default 1)")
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
                precision=args.precision,
                max_frames=args.max_frames, reconnect=args.reconnect, vid_stride=args.vid_stride,
                credentials=credentials_from(args.credentials_env, args.credentials_file),
                log=f"{args.out}/videoio.log" if args.verbose else None)


def run(args):
    args.out = output_folder(args)
    settings = source_settings(args)
    from gnv2.runtime.predict import StreamInterrupted, predict

    code = 0
    try:
        records = predict(args.weights, args.source, args.out, features=args.features, nfeatures=args.nfeatures,
                          classes=parse_classes(args.classes), agnostic=args.agnostic_nms, device=args.device,
                          half=args.half, save_txt=args.save_txt, save_conf=args.save_conf, echo=print, **settings)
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
