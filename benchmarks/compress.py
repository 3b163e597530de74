"""Distillation and pruning on one budget: does a teacher help, and what does pruning cost in mAP for its speed?

On a `gnv2 data synth` barn set (people and cows), per seed:

    teacher     yolov8s, trained ``--teacher-epochs`` (longer than the students)
    yolov8n     alone, and distilled from the teacher (--teacher)
    gnv2        alone, and distilled from the teacher
    yolov8s-p   the teacher pruned to <= --gflops of its GFLOPs (gnv2 prune), each step fine-tuned from it
    gnv2-p      gnv2 (alone) pruned the same way, its fine-tunes distilled from the teacher

Columns: params, GFLOPs (640), ONNX Runtime latency at --imgsz on this CPU (all rows timed round-robin in one
process after every run: gnv2.export.bench.onnx_latency), best mAP50 / mAP50-95 (gnv2's COCO-exact AP on the
val split, from each run's metrics.json), wall seconds of each step; mean +- std over the seeds.

    python benchmarks/compress.py --quick          # 1 seed-budget small enough for 2 cores (see --help)
    python benchmarks/compress.py --seeds 0 1 2 --epochs 30 --teacher-epochs 60 --imgsz 320

Nothing here is a pass/fail test; the issue's targets are printed beside the table for the reader to judge.
"""

import argparse
import json
import statistics
import time
from pathlib import Path

from finetune_vs_scratch import gnv2  # one subprocess runner (benchmarks/ is on sys.path)


def train(model, data, a, out, name, epochs, seed, teacher=None):
    args = ["train", "--model", model, "--data", data, "--epochs", epochs, "--imgsz", a.imgsz, "--batch", a.batch,
            "--workers", a.workers, "--seed", seed, "--out", out, "--name", name, "--exist-ok", "--no-plots"]
    if teacher:
        args += ["--teacher", teacher]
    t0 = time.time()
    gnv2(*args, log=Path(out) / f"{name}.log")
    return Path(out) / name / "weights" / "best.pt", time.time() - t0


def prune(weights, data, a, out, name, teacher):
    t0 = time.time()
    gnv2("prune", "--weights", weights, "--data", data, "--gflops", a.gflops, "--steps", a.prune_steps,
         "--epochs", a.epochs // 2 or 1, "--teacher", teacher, "--imgsz", a.imgsz, "--batch", a.batch,
         "--workers", a.workers, "--no-latency", "--out", out, "--name", name, log=Path(out) / f"{name}.log")
    return Path(out) / name / "pruned.pt", time.time() - t0


def best_map(weights):
    """(mAP50, mAP50-95) of the run that wrote ``weights`` (its metrics.json; a prune: the last fine-tune's)."""
    run = Path(weights).parent.parent
    if Path(weights).name == "pruned.pt":
        record = json.loads((Path(weights).parent / "prune.json").read_text())
        run = Path(record["steps"][-1]["run"])
    best = json.loads((run / "metrics.json").read_text())  # best.pt's metrics at the top level
    return float(best["mAP50"]), float(best["mAP50-95"])


def one_seed(data, a, out, seed):
    rows = {}
    teacher, t = train("yolov8s", data, a, out, f"teacher-s{seed}", a.teacher_epochs, seed)
    rows["teacher yolov8s"] = (teacher, t)
    for model in ("yolov8n", "gnv2"):
        rows[f"{model} alone"] = train(model, data, a, out, f"{model}-s{seed}", a.epochs, seed)
        rows[f"{model} distilled"] = train(model, data, a, out, f"{model}-kd-s{seed}", a.epochs, seed, teacher)
    rows[f"yolov8s pruned {a.gflops}x + KD"] = prune(teacher, data, a, out, f"yolov8s-p-s{seed}", "parent")
    rows[f"gnv2 pruned {a.gflops}x + KD"] = prune(rows["gnv2 alone"][0], data, a, out, f"gnv2-p-s{seed}", str(teacher))
    return rows


def mean_std(values):
    return (statistics.mean(values), statistics.stdev(values) if len(values) > 1 else 0.0)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="1 seed, 160 px, 4/8 epochs, 200 images (<~60 min, 2 cores)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--images", type=int, default=600)
    p.add_argument("--imgsz", type=int, default=320)
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--teacher-epochs", type=int, default=60)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--gflops", type=float, default=0.6)
    p.add_argument("--prune-steps", type=int, default=2)
    p.add_argument("--out", default="runs/compress")
    a = p.parse_args()
    if a.quick:
        a.seeds, a.images, a.imgsz, a.epochs, a.teacher_epochs = [0], 200, 160, 4, 8
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    data = out / "synth"
    if not (data / "data.yaml").is_file():
        gnv2("data", "synth", "--out", data, "--n", a.images, "--imgsz", a.imgsz, "--seed", 0)
    per_seed = [one_seed(data / "data.yaml", a, out, seed) for seed in a.seeds]

    from gnv2.export.bench import cpu_model, onnx_latency
    from gnv2.models.io import load_weights
    from gnv2.models.profile import count_gflops, count_params

    targets = {f"{name} s{i}": (load_weights(w)[0], a.imgsz) for i, rows in enumerate(per_seed)
               for name, (w, _) in rows.items()}
    timed = onnx_latency(targets, formats=("onnx",))
    table = []
    for name in per_seed[0]:
        runs = [rows[name] for rows in per_seed]
        model = load_weights(runs[0][0])[0]
        maps = [best_map(w) for w, _ in runs]
        ms = [timed[f"{name} s{i}"]["onnx"]["median_ms"] for i in range(len(runs))]
        table.append(dict(row=name, params=count_params(model), gflops=round(count_gflops(model, 640), 2),
                          latency_ms=mean_std(ms), mAP50=mean_std([m[0] for m in maps]),
                          mAP50_95=mean_std([m[1] for m in maps]), wall_s=mean_std([t for _, t in runs])))
    print(f"CPU: {cpu_model()}; {len(a.seeds)} seed(s); {a.images} synth images at {a.imgsz} px; students "
          f"{a.epochs} epochs, teacher {a.teacher_epochs}")
    print(f"{'row':32s} {'params':>10s} {'GFLOPs':>7s} {'ms (onnx)':>14s} {'mAP50':>14s} {'mAP50-95':>14s} "
          f"{'wall s':>12s}")

    def cell(v, f="{:.3f}"):
        return f"{f.format(v[0])}+-{f.format(v[1])}"

    for r in table:
        print(f"{r['row']:32s} {r['params']:>10,d} {r['gflops']:>7.2f} {cell(r['latency_ms'], '{:.1f}'):>14s} "
              f"{cell(r['mAP50']):>14s} {cell(r['mAP50_95']):>14s} {cell(r['wall_s'], '{:.0f}'):>12s}")
    print(json.dumps({"table": table, "settings": vars(a)}))


if __name__ == "__main__":
    main()
