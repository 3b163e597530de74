"""`gnv2 predict --weights W(.pt|.onnx|.engine) --source image|folder|video --out DIR`."""


def add_arguments(p):
    p.add_argument("--weights", required=True, help="gnv2 .pt weights, an exported .onnx or a TensorRT .engine")
    p.add_argument("--source", required=True, help="an image, a folder of images, or a video file")
    p.add_argument("--out", default="runs/predict", help="output folder (default runs/predict)")
    p.add_argument("--imgsz", type=int, default=None, help="input size (.pt, --dynamic exports; default trained)")
    p.add_argument("--conf", type=float, default=0.25, help="score threshold (default 0.25)")
    p.add_argument("--iou", type=float, default=0.7, help="NMS IoU threshold (default 0.7)")
    p.add_argument("--max-det", type=int, default=300, help="detections kept per image (default 300)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    p.add_argument("--features", choices=["orb"], default=None,
                   help="draw ORB keypoints kept (green) and dropped (red) by the person/cow mask; counts in the JSON")
    p.add_argument("--nfeatures", type=int, default=1000, help="ORB keypoints per frame with --features (default 1000)")


def run(args):
    from gnv2.runtime.predict import predict

    records = predict(args.weights, args.source, args.out, conf=args.conf, iou=args.iou, max_det=args.max_det,
                      threads=args.threads, imgsz=args.imgsz, features=args.features, nfeatures=args.nfeatures)
    n = sum(len(r["detections"]) for r in records)
    print(f"{len(records)} image(s), {n} detection(s) -> {args.out}")
    return 0
