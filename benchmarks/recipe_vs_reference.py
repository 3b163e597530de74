"""gnv2's training recipe against the reference YOLOv8 implementation: one budget, from scratch, side by side.

For each data set (the one-class person set made from ../shared/data/coco256 by
../shared/bench/person_subset.py, and `gnv2 data synth` barn scenes) both trainers run from the model YAML
at their own defaults with only model, data, epochs, imgsz, batch, workers and seed given. Both runs'
val-split predictions are then scored by pycocotools against one COCO ground truth built here from the
YOLO labels, so the two mAPs come from the same scorer on the same boxes. Wall time is the whole
`gnv2 train` process (imports, indexing, training, per-epoch validation, final report) against the
reference's own `train_wall_s` (its `model.train()` call only), which favours the reference slightly.

    python benchmarks/recipe_vs_reference.py --reference ../shared/bench/reference.sh
    python benchmarks/recipe_vs_reference.py --reference ../shared/bench/reference.sh --sets synth --model yolov8n

Without --reference only gnv2 runs and no ratio is printed.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / ".." / "shared"
# (epochs, imgsz) per set: the budgets of issue 11
BUDGETS = {"person": (30, 320), "synth": (20, 160)}


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def make_person(work: Path) -> Path:
    script = SHARED / "bench" / "person_subset.py"
    if not script.is_file():
        raise SystemExit(f"{script} not found: the person set needs ../shared (coco256)")
    out = subprocess.run([sys.executable, str(script), str(work / "person")], check=True, capture_output=True,
                         text=True).stdout.strip().splitlines()[-1]
    return Path(out)


def make_synth(work: Path) -> Path:
    subprocess.run([sys.executable, "-m", "gnv2", "data", "synth", "--out", str(work / "synth"), "--n", "240",
                    "--imgsz", "160", "--seed", "1"], check=True, capture_output=True)
    return work / "synth" / "data.yaml"


def val_images(data_yaml: Path):
    """(image paths of the val split, names) as gnv2 reads them."""
    from gnv2.datasets import load_data_config

    cfg = load_data_config(data_yaml)
    return [Path(p) for p in cfg["val"]], list(cfg["names"])


def ground_truth(data_yaml: Path):
    """A COCO ground-truth dict of the val split (ids 1..N in path order) and {file stem: image id}."""
    import cv2
    from gnv2.datasets.config import label_path_for

    images, names = val_images(data_yaml)
    coco = {"images": [], "annotations": [], "categories": [{"id": i, "name": n} for i, n in enumerate(names)]}
    ids = {}
    for image_id, path in enumerate(sorted(images), start=1):
        h, w = cv2.imread(str(path)).shape[:2]
        coco["images"].append({"id": image_id, "file_name": path.name, "height": h, "width": w})
        ids[path.stem] = image_id
        label = label_path_for(path)
        for line in (label.read_text().split("\n") if label.is_file() else []):
            if not line.strip():
                continue
            c, cx, cy, bw, bh = (float(v) for v in line.split()[:5])
            box = [(cx - bw / 2) * w, (cy - bh / 2) * h, bw * w, bh * h]
            coco["annotations"].append({"id": len(coco["annotations"]) + 1, "image_id": image_id,
                                        "category_id": int(c), "bbox": box, "area": box[2] * box[3], "iscrowd": 0})
    return coco, ids, len(names)


def cocoeval(gt: dict, dets: list):
    """(mAP50-95, mAP50) of ``dets`` by pycocotools."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    if not dets:
        return 0.0, 0.0
    with tempfile.TemporaryDirectory() as tmp:
        gt_file = Path(tmp) / "gt.json"
        gt_file.write_text(json.dumps(gt))
        coco = COCO(str(gt_file))
        e = COCOeval(coco, coco.loadRes(dets), "bbox")
        e.evaluate()
        e.accumulate()
        e.summarize()
    return float(e.stats[0]), float(e.stats[1])


def reference_dets(pred_file: Path, ids: dict, nc: int):
    """The reference's results re-keyed to our ids; its category ids are 1-based on non-COCO data."""
    dets = json.loads(Path(pred_file).read_text())
    shift = 1 if dets and min(d["category_id"] for d in dets) >= 1 and max(d["category_id"] for d in dets) == nc else 0
    by_id = dict(ids, **{str(int(stem)): i for stem, i in ids.items() if stem.isdigit()})  # it writes 00001 as 1
    return [dict(d, image_id=by_id[str(d["image_id"])], category_id=int(d["category_id"]) - shift) for d in dets]


def gnv2_dets(val_dir: Path, ids: dict):
    """gnv2's predictions.json re-keyed through its ground_truth.json's file names."""
    own_gt = json.loads((val_dir / "ground_truth.json").read_text())
    to_ours = {im["id"]: ids[Path(im["file_name"]).stem] for im in own_gt["images"]}
    dets = json.loads((val_dir / "predictions.json").read_text())
    return [dict(d, image_id=to_ours[d["image_id"]]) for d in dets]


def run_reference(script, data_yaml, a, epochs, imgsz):
    cmd = ["bash", str(script), "train", "--data", str(data_yaml), "--model", a.model, "--epochs", str(epochs),
           "--imgsz", str(imgsz), "--batch", str(a.batch), "--workers", str(a.workers), "--seed", str(a.seed)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads([line for line in out.splitlines() if line.startswith("{")][-1])


def run_gnv2(data_yaml, a, epochs, imgsz, work: Path, tag: str):
    gnv2 = [sys.executable, "-m", "gnv2"]
    t = time.perf_counter()
    subprocess.run(gnv2 + ["train", "--model", a.model, "--data", str(data_yaml), "--epochs", str(epochs),
                           "--imgsz", str(imgsz), "--batch", str(a.batch), "--workers", str(a.workers),
                           "--seed", str(a.seed), "--out", str(work), "--name", tag],
                   check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t
    run = work / tag
    val = run / "val"
    out = subprocess.run(gnv2 + ["val", "--weights", str(run / "weights" / "best.pt"), "--data", str(data_yaml),
                                 "--batch", str(a.batch), "--save-json", "--json", "--out", str(val)],
                         check=True, capture_output=True, text=True).stdout
    own = json.loads(out.strip().splitlines()[-1])
    import csv

    rows = list(csv.DictReader(open(run / "results.csv")))
    epoch_s = [float(r["epoch_time_s"]) + float(r.get("val_time_s") or 0.0) for r in rows]
    return {"train_wall_s": wall, "epoch_s": epoch_s, "mAP50": own["mAP50"], "mAP50-95": own["mAP50-95"],
            "val_dir": val}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reference", help="path to ../shared/bench/reference.sh; without it only gnv2 runs")
    ap.add_argument("--sets", nargs="+", default=["person", "synth"], choices=sorted(BUDGETS))
    ap.add_argument("--model", default="yolov8n")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, help="override the per-set epochs")
    ap.add_argument("--out", help="keep runs here (default: a temp folder)")
    a = ap.parse_args()
    work = Path(a.out or tempfile.mkdtemp(prefix="gnv2-recipe-")).resolve()
    work.mkdir(parents=True, exist_ok=True)
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; model {a.model}, batch {a.batch}, workers {a.workers}, "
          f"seed {a.seed}; runs in {work}", flush=True)
    table = []
    for name in a.sets:
        epochs, imgsz = BUDGETS[name]
        epochs = a.epochs or epochs
        data_yaml = make_person(work) if name == "person" else make_synth(work)
        gt, ids, nc = ground_truth(data_yaml)
        results = {}
        if a.reference:  # the reference first, then gnv2, on the same quiet machine
            ref = run_reference(a.reference, data_yaml, a, epochs, imgsz)
            ref["coco"] = cocoeval(gt, reference_dets(Path(ref["predictions_json"]), ids, nc))
            results["reference"] = ref
        g = run_gnv2(data_yaml, a, epochs, imgsz, work / "gnv2", f"{name}-{a.model}")
        g["coco"] = cocoeval(gt, gnv2_dets(g["val_dir"], ids))
        results["gnv2"] = g
        for impl, r in results.items():
            table.append((name, epochs, imgsz, impl, r))
            print(json.dumps({"set": name, "impl": impl, "epochs": epochs, "imgsz": imgsz,
                              "coco_mAP50": round(r["coco"][1], 4), "coco_mAP50-95": round(r["coco"][0], 4),
                              "own_mAP50": r["mAP50"], "own_mAP50-95": r["mAP50-95"],
                              "train_wall_s": round(r["train_wall_s"], 1),
                              "epoch_s": [round(s, 1) for s in r["epoch_s"]]}), flush=True)
    print(f"\n{'set':>7} {'impl':>9} {'epochs':>6} {'imgsz':>5} {'mAP50':>7} {'mAP50-95':>8} {'wall s':>7} "
          f"{'median epoch s':>14}   (mAP by pycocotools on the same ground truth)")
    for name, epochs, imgsz, impl, r in table:
        print(f"{name:>7} {impl:>9} {epochs:>6} {imgsz:>5} {r['coco'][1]:7.4f} {r['coco'][0]:8.4f} "
              f"{r['train_wall_s']:7.1f} {statistics.median(r['epoch_s']):14.1f}")
    if a.reference:
        for name in a.sets:
            ref, g = (r for n, _, _, _, r in table if n == name)
            print(f"{name}: gnv2 - reference mAP50 {g['coco'][1] - ref['coco'][1]:+.4f}, mAP50-95 "
                  f"{g['coco'][0] - ref['coco'][0]:+.4f}; wall gnv2/reference {g['train_wall_s'] / ref['train_wall_s']:.2f}x")
    print(f"CPU: {cpu_model()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
