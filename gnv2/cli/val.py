"""`gnv2 val`: P, R, mAP50, mAP50-95 (overall and per class) of a .pt or .onnx on a dataset split.

Each run writes its own folder, as the reference's does: runs/val/exp, exp2, ... (``--project`` /
``--name`` / ``--exist-ok``, picked by train's rule, gnv2.utils.fileio.next_run_dir), or exactly ``--out``;
inside: metrics.json and, unless ``--no-plots``, the P/R/F1/PR curves, both confusion matrices and the
first batch's labels and predictions. Python callers of validate_weights write nothing unless they ask.
"""

import argparse
import json
import sys
from pathlib import Path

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
                        help="write predictions.json (COCO results) and ground_truth.json into the run folder")
    parser.add_argument("--plots", action=argparse.BooleanOptionalAction, default=True,
                        help="P/R/F1/PR curves, confusion matrices and val_batch0_labels/pred.jpg in the run folder "
                             "(default on)")
    parser.add_argument("--project", default="runs/val", help="folder of the run folders (default runs/val)")
    parser.add_argument("--name", default="exp", help="run folder name; exp2, exp3, ... when it exists (default exp)")
    parser.add_argument("--exist-ok", action="store_true", help="write into project/name even when it exists")
    parser.add_argument("--out", default=None, help="write exactly into this folder instead of project/name")


def run(args):
    from gnv2.eval.validate import validate_weights

    from gnv2.utils.fileio import next_run_dir

    run_dir = Path(args.out) if args.out else next_run_dir(args.project, args.name, args.exist_ok)
    metrics = validate_weights(args.weights, args.data, split=args.split, imgsz=args.imgsz, batch=args.batch,
                               conf=args.conf, iou=args.iou, max_det=args.max_det, device=args.device,
                               workers=args.workers, half=args.half, out=run_dir, save_json=args.save_json,
                               plots=args.plots, save_metrics=True, progress=not args.json)
    if args.json:
        print(json.dumps(metrics.as_dict()))
        print(f"results saved to {run_dir}", file=sys.stderr)  # stdout stays one JSON object
    else:
        print(metrics.table())
        print(f"results saved to {run_dir}")
    return 0
