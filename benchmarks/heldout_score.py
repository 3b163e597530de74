"""Score a grid's trained runs on a held-out synth set: mean +- std per row, beside the grid's own figure.

``gnv2 ablate`` reports each run's best epoch on the val split it picked that epoch on; on a small set
(synth240's val split is 48 images) that figure is biased up and carries the noise of a tiny test set.
This scores every run's ``best.pt`` of one or more grid output folders with pycocotools on a synth set
none of them saw (generator seed 1; ``--test-images``, 90% of it scored), groups the runs by row (the
folder name without its ``-sN`` seed suffix) and prints both figures. ``--compare A B`` prints the
difference of two rows' held-out mAP50 against 2x the larger std (issue 20's BF16 check), ``--ratio A B``
their ratio (its YOLOv10n check).

    gnv2 ablate --grid benchmarks/grids/seeds_precision_v10.yaml --data runs/synth240/data.yaml --seeds 3 \\
        --no-latency --out runs/ablate
    python benchmarks/heldout_score.py runs/ablate/seeds --compare seeds-yolov8n seeds-yolov8n-fp32 \\
        --ratio seeds-yolov10n seeds-yolov8n

Nothing here is a pass/fail test.
"""

import argparse
import json
import re
from pathlib import Path

# one scorer, held-out set and summary (benchmarks/ is on sys.path when this script runs)
from compress import coco_map, heldout_set, mean_std, scored_images

RUN = re.compile(r"^(?P<row>.+)-s(?P<seed>\d+)$")


def runs_of(folders):
    """{row: [(seed, best.pt, the run's own mAP50 from metrics.json or None)]} over the grid folders."""
    rows = {}
    for folder in folders:
        for best in sorted(Path(folder).glob("*/train/weights/best.pt")):
            run = best.parents[2]
            m = RUN.match(run.name)
            if not m:
                continue
            metrics = run / "train" / "metrics.json"
            own = json.loads(metrics.read_text()).get("mAP50") if metrics.is_file() else None
            rows.setdefault(m["row"], []).append((int(m["seed"]), best, own))
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", nargs="+", help="grid output folders (holding <row>-s<seed>/train/weights/best.pt)")
    p.add_argument("--test-images", type=int, default=400)
    p.add_argument("--imgsz", type=int, default=160)
    p.add_argument("--out", default="runs/heldout")
    p.add_argument("--compare", nargs=2, action="append", default=[], metavar=("A", "B"))
    p.add_argument("--ratio", nargs=2, action="append", default=[], metavar=("A", "B"))
    a = p.parse_args()
    out = Path(a.out)
    test = heldout_set(out / "synth-test", a.test_images, a.imgsz)
    n_scored = scored_images(test)
    table = {}
    for row, runs in runs_of(a.folders).items():
        scores = [coco_map(best, test / "data.yaml", out / "coco" / f"{row}-s{seed}") for seed, best, _ in runs]
        own = [o for _, _, o in runs if o is not None]
        table[row] = dict(seeds=[s for s, _, _ in runs], mAP50=mean_std([s[0] for s in scores]),
                          mAP50_95=mean_std([s[1] for s in scores]), per_seed=[round(s[0], 4) for s in scores],
                          own_mAP50=mean_std(own) if own else None)
    print(f"held-out: {n_scored} synth images at {a.imgsz} px (seed 1), scored by pycocotools")

    def cell(v):
        return f"{v[0]:.3f}+-{v[1]:.3f}" if v else "-"

    print(f"{'row':28s} {'seeds':>5s} {'mAP50 held-out':>15s} {'mAP50-95':>15s} {'own mAP50 (val)':>16s}  per seed")
    for row, r in table.items():
        print(f"{row:28s} {len(r['seeds']):>5d} {cell(r['mAP50']):>15s} {cell(r['mAP50_95']):>15s} "
              f"{cell(r['own_mAP50']):>16s}  {r['per_seed']}")
    for x, y in a.compare:
        (mx, sx), (my, sy) = table[x]["mAP50"], table[y]["mAP50"]
        print(f"compare {x} - {y}: {100 * (mx - my):+.1f} pt mAP50 against 2x std {200 * max(sx, sy):.1f} pt")
    for x, y in a.ratio:
        print(f"ratio {x} / {y}: {table[x]['mAP50'][0] / table[y]['mAP50'][0]:.3f}")
    print(json.dumps({"heldout_images": n_scored, "rows": table}))


if __name__ == "__main__":
    main()
