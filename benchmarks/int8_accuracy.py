"""What INT8 costs in accuracy: a trained .pt exported to FP32 and INT8 (ONNX Runtime and OpenVINO/NNCF),
each scored on the val split (mAP50 / mAP50-95, gnv2 val), and per-box agreement with its FP32 file on real
photos (the share of FP32 boxes that the INT8 file finds again, same class, IoU >= 0.5, and their mean IoU).

    python benchmarks/int8_accuracy.py --weights runs/.../best.pt --data synth/data.yaml \\
        --photos ../shared/data/coco256/images --out runs/int8_accuracy

The issue's bar: a model trained on synth to >= 0.5 mAP50, INT8 within 1 pt mAP50 of FP32. Calibration uses
--data's images (the exporter's default frame count). Printed, not asserted.
"""

import argparse
import importlib.util
import json
from pathlib import Path

import numpy as np
import torch
from torchvision.ops import box_iou

PAIRS = (("onnx", "onnx-int8"), ("openvino", "openvino-int8"))


def agreement(fp32, int8, photos, limit):
    """(share of FP32 boxes matched by INT8, mean IoU of the matches, FP32 boxes) over ``photos``."""
    import cv2

    from gnv2.runtime.detector import Detector

    a, b = Detector(fp32, conf=0.1), Detector(int8, conf=0.1)
    found = total = 0
    ious = []
    for path in photos[:limit]:
        frame = cv2.imread(str(path))
        if frame is None:
            continue
        da, db = a(frame), b(frame)
        total += len(da)
        if not len(da) or not len(db):
            continue
        iou = box_iou(torch.as_tensor(da.boxes, dtype=torch.float32), torch.as_tensor(db.boxes, dtype=torch.float32))
        iou[torch.as_tensor(da.classes)[:, None] != torch.as_tensor(db.classes)[None, :]] = 0
        best = iou.max(1).values
        found += int((best >= 0.5).sum())
        ious += best[best >= 0.5].tolist()
    return (found / total if total else float("nan")), (float(np.mean(ious)) if ious else float("nan")), total


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--weights", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--photos", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "coco256" / "images"))
    p.add_argument("--limit", type=int, default=128, help="photos for the agreement (default 128)")
    p.add_argument("--out", default="runs/int8_accuracy")
    head = p.add_mutually_exclusive_group()
    head.add_argument("--quantize-head", dest="keep_head", action="store_false", default=None,
                      help="both INT8 formats quantize the head's last class/box convs")
    head.add_argument("--keep-head-float", dest="keep_head", action="store_true",
                      help="both keep them float (default: each format's own choice, gnv2 export's)")
    p.add_argument("--runtimes", nargs="+", choices=[pr[0] for pr in PAIRS], default=[pr[0] for pr in PAIRS],
                   help="which FP32/INT8 pairs to score (default both)")
    a = p.parse_args()

    from gnv2.eval.validate import validate_weights
    from gnv2.export.bench import cpu_model
    from gnv2.export.exporter import export

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    photos = sorted(q for q in Path(a.photos).rglob("*") if q.suffix.lower() in (".jpg", ".jpeg", ".png"))
    pairs = [pr for pr in PAIRS if pr[0] in a.runtimes and (pr[0] == "onnx" or importlib.util.find_spec("openvino"))]
    files, rows = {}, []
    for fmt in (f for pr in pairs for f in pr):
        suffix = {"onnx": ".onnx", "onnx-int8": "-int8.onnx", "openvino": ".xml", "openvino-int8": "-int8.xml"}[fmt]
        files[fmt] = export(a.weights, fmt, data=a.data, out=out / f"model{suffix}", parity=False, progress=False,
                            int8_keep_head=a.keep_head, log=lambda *_: None)
        m = validate_weights(files[fmt], a.data, progress=False).as_dict()
        rows.append({"format": fmt, "mAP50": m["mAP50"], "mAP50-95": m["mAP50-95"]})
    base = {r["format"]: r for r in rows}
    head_scope = {None: "each format's own choice", True: "float", False: "quantized"}[a.keep_head]
    print(f"CPU: {cpu_model()}; weights {a.weights}; head's last convs in INT8: {head_scope}; val of {a.data}; "
          f"agreement on {min(a.limit, len(photos))} photos of {a.photos} (conf 0.1)")
    print(f"{'format':15s} {'mAP50':>7s} {'mAP50-95':>9s} {'d mAP50 (pt)':>13s} {'boxes kept':>11s} {'mean IoU':>9s}")
    for fp32, int8 in pairs:
        share, iou, total = agreement(files[fp32], files[int8], photos, a.limit)
        for fmt in (fp32, int8):
            r = base[fmt]
            delta = 100 * (r["mAP50"] - base[fp32]["mAP50"])
            extra = f"{share:>10.1%} {iou:>9.3f}" if fmt == int8 else f"{'(' + str(total) + ' boxes)':>11s} {'':>9s}"
            r.update(delta_pt=delta, **({"kept": share, "mean_iou": iou, "fp32_boxes": total} if fmt == int8 else {}))
            print(f"{fmt:15s} {r['mAP50']:>7.3f} {r['mAP50-95']:>9.3f} {delta:>+13.1f} {extra}")
    print(json.dumps({"rows": rows, "cpu": cpu_model()}))


if __name__ == "__main__":
    main()
