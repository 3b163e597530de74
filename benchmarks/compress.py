"""Distillation and pruning on one budget: does a teacher help, and what does pruning cost in mAP for its speed?

On a `gnv2 data synth` barn set (people and cows), per seed:

    teacher     yolov8s, trained ``--teacher-epochs`` (longer than the students)
    yolov8n     alone, and distilled from the teacher (--teacher)
    gnv2        alone, and distilled from the teacher
    yolov8s-p   the teacher pruned to its --gflops ratio of its GFLOPs (gnv2 prune), each step fine-tuned from it
    gnv2-p      gnv2 (alone) pruned to its ratio the same way, its fine-tunes distilled from the teacher

Each model has its own ratio (--gflops yolov8s=0.5 gnv2=0.3 by default): the cut that brings its latency to
0.6x, not one figure for both. A one-shot prune of the --quick run's seed-0 weights, timed in OpenVINO at 640
on an AMD EPYC (Zen 5), gave yolov8s 0.65x / 0.60x / 0.55x its latency at targets 0.6 / 0.5 / 0.45 (0.57x /
0.45x / 0.40x GFLOPs reached) and GNV2 0.72x / 0.66x / 0.60x at 0.5 / 0.4 / 0.3 (0.45x / 0.40x / 0.27x
reached): GNV2's depthwise and gating layers shed time more slowly than FLOPs. Fine-tuned (--quick, 3 seeds),
yolov8s at 0.45 lost 3.9 pt mAP50 (one seed 8 pt), at 0.5 1.3 pt, scored on the 32-image val split before the
held-out set below (on the held-out set the 0.5 row is 2.6 pt above its teacher).

Columns: params, GFLOPs (640), latency at --imgsz and at 640 (where the GFLOPs are quoted and where the
per-layer overhead of a 160 px input no longer hides the FLOPs; --latency-imgsz to choose) on this CPU in
ONNX Runtime FP32 and (with the openvino
extra) OpenVINO at the precision its deploy card picks for this CPU (BF16 with AMX/AVX-512-BF16), all rows
timed round-robin in one process after every run (the report's timer, gnv2.export.bench.onnx_latency), the
best of the two named per row; mAP50 / mAP50-95 of each row's final weights scored by pycocotools (COCOeval
on the predictions ``gnv2 val --save-json`` writes) on a held-out synth set of its own (``--test-images``,
another generator seed: no training run sees it; the training set's small val split only picks each run's
best epoch); wall seconds of each step (a pruned row: pruning and its fine-tunes); mean +- std over the seeds.
The held-out set is there because the --quick set's val split is 32 images: on it one row's seeds spread by
2.4-5.0 pt mAP50, more than the effects the targets ask about, so the scores mixed the noise of a tiny test
set into the seeds' spread.

    python benchmarks/compress.py --quick          # 3 seeds on a budget that fits 60 min on 2 cores
    python benchmarks/compress.py --seeds 0 1 2 --epochs 30 --teacher-epochs 60 --imgsz 320

Nothing here is a pass/fail test; the issue's targets are printed beside the table for the reader to judge.
"""

import argparse
import json
import shutil
import statistics
import time
from pathlib import Path

from finetune_vs_scratch import gnv2  # one subprocess runner (benchmarks/ is on sys.path)

START = time.time()
DEFAULT_GFLOPS = {"yolov8s": 0.5, "gnv2": 0.3}  # see the docstring: where each one's latency reaches 0.6x


def once(out, name, weights, work):
    """``work()`` unless an earlier run of this benchmark finished that step (a rerun continues, it does not
    retrain); (weights, wall seconds of the step when it ran)."""
    done = Path(out) / f"{name}.done.json"
    if done.is_file() and Path(weights).is_file():
        return Path(weights), json.loads(done.read_text())["wall_s"]
    t0 = time.time()
    work()
    done.write_text(json.dumps({"wall_s": time.time() - t0}))
    return Path(weights), time.time() - t0


def train(model, data, a, out, name, epochs, seed, teacher=None):
    args = ["train", "--model", model, "--data", data, "--epochs", epochs, "--imgsz", a.imgsz, "--batch", a.batch,
            "--workers", a.workers, "--seed", seed, "--out", out, "--name", name, "--exist-ok", "--no-plots"]
    if teacher:
        args += ["--teacher", teacher]
    return once(out, name, Path(out) / name / "weights" / "best.pt", lambda: gnv2(*args, log=Path(out) / f"{name}.log"))


def prune(weights, data, a, out, name, teacher, ratio):
    def work():
        if (Path(out) / name).exists():
            shutil.rmtree(Path(out) / name)  # a prune killed mid-way is redone (prune would pick name2)
        gnv2("prune", "--weights", weights, "--data", data, "--gflops", ratio, "--steps", a.prune_steps,
             "--epochs", a.epochs // 2 or 1, "--teacher", teacher, "--imgsz", a.imgsz, "--batch", a.batch,
             "--workers", a.workers, "--no-latency", "--out", out, "--name", name, log=Path(out) / f"{name}.log")

    return once(out, name, Path(out) / name / "pruned.pt", work)


def heldout_set(folder, n, imgsz):
    """A synth set no run trains on (generator seed 1 draws other scenes than the training set's seed 0), made
    once; its val split, 90% of its ``n`` images, is what gets scored."""
    folder = Path(folder)
    if not (folder / "data.yaml").is_file():
        gnv2("data", "synth", "--out", folder, "--n", n, "--imgsz", imgsz, "--seed", 1, "--val-fraction", 0.9)
    return folder


def scored_images(folder):
    """How many images of the held-out set ``folder`` get scored (its val split)."""
    return len(list((Path(folder) / "images" / "val").iterdir()))


def coco_map(weights, data, folder):
    """(mAP50, mAP50-95) of ``weights`` on the val split of ``data``, scored by pycocotools' COCOeval."""
    import contextlib
    import io

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    from gnv2.eval.validate import validate_weights

    validate_weights(weights, data, out=folder, save_json=True, progress=False)
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(str(Path(folder) / "ground_truth.json"))
        preds = json.loads((Path(folder) / "predictions.json").read_text())
        if not preds:
            return 0.0, 0.0
        ev = COCOeval(gt, gt.loadRes(preds), "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return max(float(ev.stats[1]), 0.0), max(float(ev.stats[0]), 0.0)


def latencies(targets, runs=30):
    """{key: (best ms, its format)}: ONNX Runtime FP32 and, where installed, OpenVINO at the card's precision."""
    import importlib.util

    from gnv2.export.bench import onnx_latency

    formats = ("onnx", "openvino") if importlib.util.find_spec("openvino") else ("onnx",)
    timed = onnx_latency(targets, formats=formats, runs=runs)
    out = {}
    for key, row in timed.items():
        ok = {f: v["median_ms"] for f, v in row.items() if isinstance(v, dict) and "median_ms" in v}
        best = min(ok, key=ok.get)
        out[key] = (ok[best], best)
    return out, formats


def one_seed(data, a, out, seed):
    rows = {}
    teacher, t = train("yolov8s", data, a, out, f"teacher-s{seed}", a.teacher_epochs, seed)
    rows["teacher yolov8s"] = (teacher, t)
    for model in ("yolov8n", "gnv2"):
        rows[f"{model} alone"] = train(model, data, a, out, f"{model}-s{seed}", a.epochs, seed)
        rows[f"{model} distilled"] = train(model, data, a, out, f"{model}-kd-s{seed}", a.epochs, seed, teacher)
    # yolov8s' fine-tunes learn from its unpruned parent, gnv2's from the teacher
    for model, parent, kd in (("yolov8s", teacher, "parent"), ("gnv2", rows["gnv2 alone"][0], teacher)):
        ratio = a.gflops[model]  # the ratio is in the step's name: a rerun at another ratio trains it anew
        rows[f"{model} pruned {ratio}x + KD"] = prune(parent, data, a, out, f"{model}-p{ratio}-s{seed}", str(kd), ratio)
    return rows


def gflops_ratios(values):
    """``--gflops``: one ratio for both pruned models, or MODEL=RATIO for yolov8s and gnv2 (the defaults stay for
    a model not named)."""
    ratios = dict(DEFAULT_GFLOPS)
    for v in values:
        model, _, ratio = v.rpartition("=")
        if model and model not in ratios:
            raise SystemExit(f"--gflops {v}: the pruned models are {', '.join(ratios)}")
        try:
            r = float(ratio)
        except ValueError:
            raise SystemExit(f"--gflops {v}: not a ratio") from None
        if not 0 < r < 1:
            raise SystemExit(f"--gflops {v}: a ratio of the GFLOPs is between 0 and 1")
        ratios.update({model: r} if model else dict.fromkeys(ratios, r))
    return ratios


def mean_std(values):
    return (statistics.mean(values), statistics.stdev(values) if len(values) > 1 else 0.0)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="3 seeds, 160 images at 160 px, batch 8, students 20 epochs, teacher 30, fine-tunes 10 "
                        "per step (within 60 min on 2 cores; at 10 student epochs they had not begun to learn)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--images", type=int, default=600)
    p.add_argument("--test-images", type=int, default=400,
                   help="size of the held-out set the table's mAP is scored on (90%% of it; default 400)")
    p.add_argument("--imgsz", type=int, default=320)
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--teacher-epochs", type=int, default=60)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--gflops", nargs="+", default=[],
                   help="GFLOPs ratio of the pruned rows: R for both, or yolov8s=R gnv2=R "
                        f"(default {' '.join(f'{k}={v}' for k, v in DEFAULT_GFLOPS.items())})")
    p.add_argument("--prune-steps", type=int, default=2)
    p.add_argument("--out", default="runs/compress")
    p.add_argument("--latency-imgsz", type=int, nargs="+",
                   help="sizes to time at (default: --imgsz and 640, the size GFLOPs are quoted at)")
    a = p.parse_args()
    a.gflops = gflops_ratios(a.gflops)
    if a.quick:
        a.seeds, a.images, a.imgsz, a.batch, a.epochs, a.teacher_epochs = [0, 1, 2], 160, 160, 8, 20, 30
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    data = out / "synth"
    if not (data / "data.yaml").is_file():
        gnv2("data", "synth", "--out", data, "--n", a.images, "--imgsz", a.imgsz, "--seed", 0)
    test = heldout_set(out / "synth-test", a.test_images, a.imgsz)
    per_seed = [one_seed(data / "data.yaml", a, out, seed) for seed in a.seeds]

    from gnv2.export.bench import cpu_model
    from gnv2.models.io import load_weights
    from gnv2.models.profile import count_gflops, count_params

    maps = {(name, i): coco_map(w, test / "data.yaml", out / "coco" / f"{name.replace(' ', '_')}-s{i}")
            for i, rows in enumerate(per_seed) for name, (w, _) in rows.items()}
    sizes = list(dict.fromkeys(a.latency_imgsz or [a.imgsz, 640]))
    timed = {}
    for sz in sizes:  # the trained size with 30 rounds; 640 (where GFLOPs are quoted) with 20, it costs 16x more
        part, formats = latencies({f"{name} s{i} @{sz}": (load_weights(w)[0], sz) for i, rows in enumerate(per_seed)
                                   for name, (w, _) in rows.items()}, runs=30 if sz == a.imgsz else 20)
        timed.update(part)
    table = []
    for name in per_seed[0]:
        runs = [rows[name] for rows in per_seed]
        model = load_weights(runs[0][0])[0]
        lat = {}
        for sz in sizes:
            best = [timed[f"{name} s{i} @{sz}"] for i in range(len(runs))]
            lat[sz] = dict(ms=mean_std([b[0] for b in best]), format="/".join(sorted({b[1] for b in best})))
        table.append(dict(row=name, params=count_params(model), gflops=round(count_gflops(model, 640), 2),
                          latency=lat, latency_ms=lat[sizes[0]]["ms"],
                          mAP50=mean_std([maps[name, i][0] for i in range(len(runs))]),
                          mAP50_seeds=[maps[name, i][0] for i in range(len(runs))],
                          mAP50_95=mean_std([maps[name, i][1] for i in range(len(runs))]),
                          wall_s=mean_std([t for _, t in runs])))
    print(f"CPU: {cpu_model()}; {len(a.seeds)} seed(s); {a.images} synth images at {a.imgsz} px, batch {a.batch}, "
          f"scored on {scored_images(test)} held-out ones; "
          f"students {a.epochs} epochs, teacher {a.teacher_epochs}, pruning {a.prune_steps} steps to "
          f"{', '.join(f'{k} {v}x' for k, v in a.gflops.items())} GFLOPs with {a.epochs // 2 or 1} fine-tune "
          f"epochs each; latency at {', '.join(map(str, sizes))} px: best of "
          f"{', '.join(formats)} (batch 1, median of interleaved rounds)")
    lat_head = "".join(f" {'ms @' + str(sz):>12s} {'format':>9s}" for sz in sizes)
    print(f"{'row':32s} {'params':>10s} {'GFLOPs':>7s}{lat_head} {'mAP50':>14s} {'mAP50-95':>14s} {'wall s':>10s}")

    def cell(v, f="{:.3f}"):
        return f"{f.format(v[0])}+-{f.format(v[1])}"

    for r in table:
        lat = "".join(f" {cell(v['ms'], '{:.1f}'):>12s} {v['format']:>9s}" for v in r["latency"].values())
        print(f"{r['row']:32s} {r['params']:>10,d} {r['gflops']:>7.2f}{lat} {cell(r['mAP50']):>14s} "
              f"{cell(r['mAP50_95']):>14s} {cell(r['wall_s'], '{:.0f}'):>10s}")
    for sz in sizes:
        print(f"-- targets with latency at {sz} px")
        targets_note([dict(r, latency_ms=r["latency"][sz]["ms"]) for r in table])
    print(f"whole run: {time.time() - START:.0f} s")
    print(json.dumps({"table": table, "settings": vars(a)}))


def targets_note(table):
    """The issue's three targets, judged from the table (printed, not asserted)."""
    rows = {r["row"]: r for r in table}
    for model in ("yolov8n", "gnv2"):
        alone, kd = rows[f"{model} alone"]["mAP50"], rows[f"{model} distilled"]["mAP50"]
        gain = 100 * (kd[0] - alone[0])
        print(f"target distilled >= +2 pt mAP50 beyond 2x std: {model} {gain:+.1f} pt (std {100 * alone[1]:.1f} / "
              f"{100 * kd[1]:.1f} pt)")
        # the same seed starts both runs from the same weights and image order: the gain seed by seed, and its std
        seeds = rows[f"{model} alone"]["mAP50_seeds"], rows[f"{model} distilled"]["mAP50_seeds"]
        pairs = [100 * (k - a) for a, k in zip(*seeds)]
        if len(pairs) > 1:
            print(f"    seed by seed: {' / '.join(f'{p:+.1f}' for p in pairs)} pt, {statistics.mean(pairs):+.1f} +- "
                  f"{statistics.stdev(pairs):.1f} pt")
    for pruned, parent in (("yolov8s pruned", "teacher yolov8s"), ("gnv2 pruned", "gnv2 alone")):
        p = next(r for name, r in rows.items() if name.startswith(pruned))
        q = rows[parent]
        print(f"target pruned+KD within 1 pt of its parent at <= 0.6x latency: {pruned}: "
              f"{100 * (p['mAP50'][0] - q['mAP50'][0]):+.1f} pt, {p['latency_ms'][0] / q['latency_ms'][0]:.2f}x latency")
    v8s = rows["teacher yolov8s"]
    for name, r in rows.items():
        if name.startswith("gnv2"):
            print(f"moonshot (<= 0.65x yolov8s latency, within 1 pt mAP50): {name}: "
                  f"{r['latency_ms'][0] / v8s['latency_ms'][0]:.2f}x, {100 * (r['mAP50'][0] - v8s['mAP50'][0]):+.1f} pt")


if __name__ == "__main__":
    main()
