"""`gnv2 val`: P, R, mAP50, mAP50-95 (overall and per class) of a .pt or .onnx on a dataset split."""

import json

from gnv2.utils.defaults import load_defaults


def add_arguments(parser):
    recipe = load_defaults()  # validation's conf / iou / max_det, the same as training's
    parser.add_argument("--weights", required=True, help="weights .pt (from training) or exported .onnx")
    parser.add_argument("--data", required=True, help="data.yaml of the dataset")
    parser.add_argument("--split", default="val", choices=["val", "test", "train"], help="split to score")
    parser.add_argument("--imgsz", type=int, default=None, help="image size (default: the training size)")
    parser.add_argument("--batch", type=int, default=16, help="batch size")
    parser.add_argument("--conf", type=float, default=None, help=f"score threshold (default {recipe['conf']})")
    parser.add_argument("--iou", type=float, default=None, help=f"NMS IoU threshold (default {recipe['iou']})")
    parser.add_argument("--max-det", type=int, default=None,
                        help=f"detections kept per image (default {recipe['max_det']})")
    parser.add_argument("--device", default=None, help="cpu, cuda:0 (default: cuda if available)")
    parser.add_argument("--workers", type=int, default=2, help="dataloader workers")
    parser.add_argument("--half", action="store_true", help="FP16 inference (CUDA only)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--save-json", action="store_true",
                        help="write predictions.json (COCO results) and ground_truth.json into --out")
    parser.add_argument("--plots", action="store_true",
                        help="write PR_curve.png, F1_curve.png and confusion_matrix.png into --out")
    parser.add_argument("--out", default="runs/val", help="output folder (default runs/val)")


def run(args):
    from gnv2.eval.validate import validate_weights

    metrics = validate_weights(args.weights, args.data, split=args.split, imgsz=args.imgsz, batch=args.batch,
                               conf=args.conf, iou=args.iou, max_det=args.max_det, device=args.device,
                               workers=args.workers, half=args.half, out=args.out, save_json=args.save_json,
                               plots=args.plots, progress=not args.json)
    if args.json:
        print(json.dumps(metrics.as_dict()))
    else:
        print(metrics.table())
        if args.save_json or args.plots:
            print(f"written to {args.out}")
    return 0
