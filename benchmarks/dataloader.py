"""Images per second of the training data pipeline (mosaic on, imgsz 640, batch 16), and where the time goes.

Default: 0 and 2 workers over --batches batches, with the share of decoding (read + resize), mosaic paste,
affine warp, HSV, flips and collate (wrappers around the stage functions in one process, so every call is
counted; the worker run is timed end to end only). Cache none here, to show the cost of each stage: each
process keeps only its last 8 batches' decodes (gnv2.datasets.image_cache.DecodeMemo).

--reference ../shared/bench/reference.sh: gnv2 beside the reference implementation on the same images, each
in a fresh process as a training run would use it (gnv2 with its default image cache, 2 workers), both
timed the same way: full passes over the train split after the loader is built, images per second of
each pass, median of --rounds passes; the two processes alternate --pairs times (2). gnv2's figure with
the time to build its loader (indexing and, when the cache is on, decoding every image once) is printed
beside it.
``--cache auto none`` measures both settings in one run: gnv2 at its default image cache, and with the
cache off as the reference runs at its defaults (cache=False; both keep a bounded buffer of recent decodes).

Input: the real photos in ../shared/data/coco256 when present, else a synthetic barn set at 640.

    .venv/bin/python benchmarks/dataloader.py [--batches 12] [--imgsz 640] [--batch 16]
    .venv/bin/python benchmarks/dataloader.py --reference ../shared/bench/reference.sh [--cache auto none]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import gnv2.augment.pipeline as pipeline
from gnv2.datasets import build_dataloader, load_data_config
from gnv2.utils.defaults import load_defaults

COCO256 = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "coco256"


def _input_images(tmp):
    if (COCO256 / "data.yaml").is_file():
        cfg = load_data_config(COCO256 / "data.yaml")
        return cfg["train"] + cfg["val"], cfg["names"], "coco256 (real photos, up to 640 px)"
    from gnv2.datasets.synth import generate

    cfg = load_data_config(generate(Path(tmp) / "synth", n=256, imgsz=640, seed=0))
    return cfg["train"] + cfg["val"], cfg["names"], "synthetic barn set (640 px; coco256 not found)"


def _timed(fn, key, totals):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[key] += time.perf_counter() - t

    return wrapper


def _run(images, names, args, workers, totals=None):
    loader = build_dataloader(images, names, args.imgsz, args.batch, augment=True, hyp=load_defaults(),
                              workers=workers, shuffle=True, seed=0, cache_dir=args.cache_dir, cache="none")
    if totals is not None:
        ds = loader.dataset
        ds.load = _timed(ds.load, "decode", totals)
        loader.collate_fn = _timed(loader.collate_fn, "collate", totals)
    it = iter(loader)
    next(it)  # warm-up: worker start, first decodes
    if totals is not None:
        totals.clear()
    t = time.perf_counter()
    n = 0
    for _ in range(args.batches):
        try:
            batch = next(it)
        except StopIteration:
            loader.dataset.set_epoch(loader.dataset.epoch + 1)
            it = iter(loader)
            batch = next(it)
        n += len(batch["paths"])
    return n / (time.perf_counter() - t), time.perf_counter() - t


def passes(args):
    """gnv2's side of --reference, in this fresh process: build the loader, then full passes; one JSON line."""
    cfg = load_data_config(args.data)
    t = time.perf_counter()
    loader = build_dataloader(cfg["train"], cfg["names"], args.imgsz, args.batch, augment=True,
                              hyp=load_defaults(), workers=args.workers, shuffle=True, seed=0, cache=args.cache[0])
    build = time.perf_counter() - t
    rates = []
    for epoch in range(args.rounds):
        loader.dataset.set_epoch(epoch)
        n, t = 0, time.perf_counter()
        for batch in loader:
            n += len(batch["paths"])
        rates.append(n / (time.perf_counter() - t))
    first = len(loader.dataset) / (build + len(loader.dataset) / rates[0])
    print(json.dumps({"impl": "gnv2", "img_per_s_median": statistics.median(rates), "img_per_s_all": rates,
                      "build_s": build, "cached": loader.dataset.images is not None,
                      "first_pass_with_build_img_per_s": first}))


def compare(args):
    data = COCO256 / "data.yaml"
    if not data.is_file():
        raise SystemExit(f"--reference needs the real images of {COCO256}")
    common = ["--data", str(data), "--imgsz", str(args.imgsz), "--batch", str(args.batch),
              "--workers", str(args.workers)]
    for cache in args.cache:
        jobs = {"gnv2": [sys.executable, __file__, "--passes", "--rounds", str(args.rounds), "--cache", cache],
                "reference": ["bash", args.reference, "dataloader", "--rounds", str(args.rounds)]}
        got = {}
        print(f"gnv2 cache {cache}, reference at its defaults (cache off):", flush=True)
        for r in range(args.pairs):
            for impl in (("reference", "gnv2") if r % 2 == 0 else ("gnv2", "reference")):
                out = subprocess.run(jobs[impl] + common, check=True, capture_output=True, text=True).stdout
                res = json.loads([x for x in out.splitlines() if x.startswith("{")][-1])
                got.setdefault(impl, []).append(res)
                more = (f", loader built in {res['build_s']:.1f} s (cache {'on' if res['cached'] else 'off'}), "
                        f"first pass with the build {res['first_pass_with_build_img_per_s']:.1f} img/s"
                        if impl == "gnv2" else "")
                print(f"{impl:>9}: passes {', '.join(f'{x:.1f}' for x in res['img_per_s_all'])} img/s{more}",
                      flush=True)
        med = {impl: statistics.median(x["img_per_s_median"] for x in rs) for impl, rs in got.items()}
        print(f"coco256 train ({args.imgsz} px, batch {args.batch}, {args.workers} workers, mosaic on, gnv2 cache "
              f"{cache}): gnv2 {med['gnv2']:.1f} img/s, reference {med['reference']:.1f} img/s -> "
              f"{med['gnv2'] / med['reference']:.2f}x", flush=True)


def cpu_model():
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, default=12)
    p.add_argument("--imgsz", type=int, default=640)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--reference", help="../shared/bench/reference.sh: compare with the reference implementation")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--pairs", type=int, default=2, help="--reference: alternations of the two processes")
    p.add_argument("--cache", nargs="+", default=[load_defaults()["cache"]],
                   help="gnv2's image cache for --reference; several (auto none) measure each in turn")
    p.add_argument("--passes", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--data", help=argparse.SUPPRESS)
    args = p.parse_args()
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores", flush=True)
    if args.passes:
        return passes(args)
    if args.reference:
        return compare(args)
    with tempfile.TemporaryDirectory() as tmp:
        args.cache_dir = Path(tmp) / "cache"
        images, names, source = _input_images(tmp)
        print(f"input: {len(images)} images, {source}; imgsz {args.imgsz}, batch {args.batch}, mosaic on")
        totals = defaultdict(float)
        originals = {k: getattr(pipeline, k) for k in ("paste_tiles", "apply_affine", "augment_hsv", "flip_lr",
                                                       "flip_ud")}
        for key, fn in originals.items():
            setattr(pipeline, key, _timed(fn, key, totals))
        try:
            ips0, wall0 = _run(images, names, args, 0, totals)
        finally:
            for key, fn in originals.items():
                setattr(pipeline, key, fn)
        ips2, _ = _run(images, names, args, 2)
        print(f"workers 0: {ips0:7.1f} images/s")
        print(f"workers 2: {ips2:7.1f} images/s  ({ips2 / ips0:.2f}x)")
        labels = {"decode": "decode (memo, read, resize)", "paste_tiles": "mosaic paste (warp window)",
                  "apply_affine": "affine warp", "augment_hsv": "HSV", "flip_lr": "flip lr", "flip_ud": "flip ud",
                  "collate": "collate"}
        print("share of the single-process time:")
        for key, label in labels.items():
            print(f"  {label:27s} {100 * totals[key] / wall0:5.1f} %")
        mosaic_affine = totals["paste_tiles"] + totals["apply_affine"]  # tiles are decoded before the paste
        print(f"  {'mosaic/affine together':27s} {100 * mosaic_affine / wall0:5.1f} %")
        rest = wall0 - sum(totals[k] for k in labels)
        print(f"  {'other (boxes, sampler)':27s} {100 * rest / wall0:5.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
