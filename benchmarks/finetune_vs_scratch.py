"""Fine-tuning from a trained model against the same budget from scratch, on the person set.

The person set is the one-class copy of ../shared/data/coco256 (256 real photos, 604 boxes) made by
../shared/bench/person_subset.py. Both runs use one recipe (gnv2's defaults; model, epochs, imgsz, batch,
workers and seed given), the only difference being ``--weights``: the fine-tuned run starts from the
source checkpoint's tensors wherever name and shape match (gnv2.train.transfer), the other from random.

The source is ``--weights`` (a gnv2 .pt or a YOLOv8-reference checkpoint, e.g. COCO yolov8s.pt, which is
what users start from); without it a model of the same kind is first trained here on a different data set,
a `gnv2 data synth` barn set (drawn people and cows), which is all an offline machine has at hand.

    python benchmarks/finetune_vs_scratch.py                          # yolov8n; source trained on synth first
    python benchmarks/finetune_vs_scratch.py --model yolov8s          # the same with yolov8s (about 3x the time)
    python benchmarks/finetune_vs_scratch.py --model yolov8s --weights yolov8s.pt --epochs 30 --imgsz 320

Prints the best and final mAP50-95 / mAP50 of both runs (gnv2's own validation on the val split) and
one JSON line. Figures from a tiny budget say what they say; nothing here is a pass/fail test.
"""

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from recipe_vs_reference import make_person  # the person set, made the one way (benchmarks/ is on sys.path)


def gnv2(*args, log=None):
    """Run one gnv2 command in its own process; its output goes to ``log`` (returned as text)."""
    proc = subprocess.run([sys.executable, "-m", "gnv2", *map(str, args)], capture_output=True, text=True)
    if log is not None:
        Path(log).write_text(proc.stdout + proc.stderr)
    if proc.returncode:
        raise SystemExit(f"gnv2 {' '.join(map(str, args[:2]))} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return proc.stdout


def train(model, data, a, out: Path, name, weights=None, epochs=None):
    """One `gnv2 train` run; returns its run folder and the transfer line it printed (if any)."""
    args = ["train", "--model", model, "--data", data, "--epochs", epochs or a.epochs, "--imgsz", a.imgsz,
            "--batch", a.batch, "--workers", a.workers, "--seed", a.seed, "--out", out, "--name", name,
            "--exist-ok", "--no-plots", "--conv-kernel", "direct"]  # direct: no start-up kernel timing per run
    if weights:
        args += ["--weights", weights]
    text = gnv2(*args, log=out / f"{name}.log")
    line = next((ln for ln in text.splitlines() if "transferred" in ln), None)
    return out / name, line


def scores(run: Path) -> dict:
    """Best and final mAP50-95 / mAP50 from the run's results.csv (one row per validated epoch)."""
    rows = [r for r in csv.DictReader(open(run / "results.csv")) if r.get("mAP50-95")]
    best = max(rows, key=lambda r: float(r["mAP50-95"]))
    return {"best_mAP50-95": float(best["mAP50-95"]), "best_mAP50": float(best["mAP50"]), "best_epoch": int(best["epoch"]),
            "final_mAP50-95": float(rows[-1]["mAP50-95"]), "final_mAP50": float(rows[-1]["mAP50"]),
            "curve_mAP50-95": [round(float(r["mAP50-95"]), 4) for r in rows]}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--weights", help="source checkpoint (gnv2 or reference format); default: train one on synth")
    p.add_argument("--model", default="yolov8n", help="model trained on the person set (default yolov8n)")
    p.add_argument("--data", help="data.yaml to fine-tune on (default: the person set, made here)")
    p.add_argument("--epochs", type=int, default=8, help="epochs of both person runs (default 8)")
    p.add_argument("--imgsz", type=int, default=160, help="image size of every run (default 160)")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--source-model", default=None, help="model of the source trained on synth (default: --model)")
    p.add_argument("--source-epochs", type=int, default=6, help="its epochs (default 6)")
    p.add_argument("--source-images", type=int, default=300, help="its synth images (default 300)")
    p.add_argument("--work", help="folder for data and runs (default: a temporary folder, kept)")
    a = p.parse_args()

    work = Path(a.work or tempfile.mkdtemp(prefix="gnv2-finetune-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    data = Path(a.data) if a.data else make_person(work)
    source, source_note = a.weights, f"given: {a.weights}"
    if not source:
        synth = work / "synth"
        gnv2("data", "synth", "--out", synth, "--n", a.source_images, "--imgsz", a.imgsz, "--seed", 7)
        a.source_model = a.source_model or a.model
        run, _ = train(a.source_model, synth / "data.yaml", a, work, "source", epochs=a.source_epochs)
        source = run / "weights" / "best.pt"
        src = scores(run)
        source_note = (f"{a.source_model} trained here on {a.source_images} synth barn images for {a.source_epochs} "
                       f"epochs at {a.imgsz} px (its synth val mAP50-95 {src['best_mAP50-95']:.3f})")
    t_source = time.time() - t0
    scratch_run, _ = train(a.model, data, a, work, "scratch")
    tuned_run, line = train(a.model, data, a, work, "finetune", weights=source)
    scratch, tuned = scores(scratch_run), scores(tuned_run)

    print(f"source: {source_note}")
    print(f"fine-tune start: {line}")
    print(f"{a.model} on {data}: {a.epochs} epochs, imgsz {a.imgsz}, batch {a.batch}, seed {a.seed}, "
          f"{os.cpu_count()} CPUs; source {t_source:.0f} s, all {time.time() - t0:.0f} s")
    print(f"{'':12}{'best mAP50-95':>15}{'best mAP50':>12}{'final mAP50-95':>16}{'final mAP50':>13}")
    for label, s in (("scratch", scratch), ("fine-tuned", tuned)):
        print(f"{label:12}{s['best_mAP50-95']:>15.4f}{s['best_mAP50']:>12.4f}{s['final_mAP50-95']:>16.4f}"
              f"{s['final_mAP50']:>13.4f}   per epoch {s['curve_mAP50-95']}")
    print(json.dumps({"model": a.model, "epochs": a.epochs, "imgsz": a.imgsz, "source": source_note,
                      "transfer": line, "scratch": scratch, "finetune": tuned, "work": str(work)}))


if __name__ == "__main__":
    main()
