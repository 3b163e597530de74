"""ByteTracker's cost per frame, and how often the dynamic mask hides every object, with and without tracking.

Cost: ``ByteTracker.update`` alone (no detector) on a synthetic 1920x1080 stream of N objects (5% misses,
10% low-band scores), timed per call after 20 warm-up frames, one core (OMP_NUM_THREADS=1,
torch.set_num_threads(1)); median and p90 in ms of the thread's CPU time (what the call costs a core, even
on a shared, loaded machine) and of wall time (what it costs a frame here, preemptions included).
Target: <= 1 ms per frame at 50 objects.

Coverage: a synthetic clip (8 objects on straight and curved paths, 1.5 px box noise, 10% of the detections
in the low band, three occlusions of 4-8 frames) with misses injected at each stated rate; a frame counts
as covered when the mask hides >= 99% of every object's true box. Masks: the detections alone at the deploy
confidence 0.25 (``dynamic_mask``, what runs without tracking), the tracks (``tracked_mask``: matched boxes
and, for hold_s = 0.5 s, predicted ones), and the tracks plus those detections.

    .venv/bin/python benchmarks/track.py [--frames 600] [--objects 10,25,50] [--misses 0.05,0.1,0.2]
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from gnv2.export.bench import cpu_model  # noqa: E402
from gnv2.runtime.detector import Detections, dynamic_mask  # noqa: E402
from gnv2.runtime.track_mask import tracked_mask  # noqa: E402
from gnv2.runtime.track_synth import mask_coverage, moving_objects, run  # noqa: E402
from gnv2.runtime.tracker import ByteTracker  # noqa: E402

DEPLOY_CONF = 0.25
WARMUP = 20


def cost_per_frame(n, frames, seed=0):
    """{"cpu": (median, p90), "wall": (median, p90)} in ms of ``update`` on n objects."""
    stream = moving_objects(seed, n=n, frames=frames, shape=(1080, 1920), n_classes=3)
    tracker, cpu, wall = ByteTracker(), [], []
    for (boxes, scores, classes, _), t in zip(stream.dets, stream.times):
        start_cpu, start = time.thread_time_ns(), time.perf_counter_ns()
        tracker.update(boxes, scores, classes, t)
        wall.append(time.perf_counter_ns() - start)
        cpu.append(time.thread_time_ns() - start_cpu)
    return {name: (float(np.median(ms)), float(np.percentile(ms, 90)))
            for name, ms in (("cpu", np.array(cpu[WARMUP:]) / 1e6), ("wall", np.array(wall[WARMUP:]) / 1e6))}


def covered_share(stream, masks):
    return float((np.nanmin(mask_coverage(stream, masks), 1) >= 0.99).mean())


def coverage(miss_rate, frames, seed=1):
    """Share of frames with every object covered: detections alone, tracks, tracks + detections."""
    stream = moving_objects(seed, n=8, frames=frames, miss_rate=miss_rate, low_rate=0.1,
                            occlusions=[(0, 40, 4), (1, 80, 6), (2, 100, 8)])
    plain, tracks, both = [], [], []
    for (boxes, scores, classes, _), report in zip(stream.dets, run(stream)):
        dets = Detections(boxes, scores, classes, stream.names)
        deploy = dets.subset(dets.scores > DEPLOY_CONF)
        plain.append(dynamic_mask(deploy, stream.shape, stream.names))
        tracks.append(tracked_mask(report, stream.shape, stream.names, classes=stream.names))
        both.append(tracked_mask(report, stream.shape, stream.names, classes=stream.names, detections=deploy))
    return covered_share(stream, plain), covered_share(stream, tracks), covered_share(stream, both)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--objects", default="10,25,50")
    parser.add_argument("--misses", default="0.05,0.1,0.2")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"CPU: {cpu_model()}; one thread (OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}, torch 1)")
    print(f"\nByteTracker.update, {args.frames} frames ({WARMUP} warm-up), 1920x1080")
    print(f"{'objects':>8} {'cpu median ms':>14} {'cpu p90 ms':>11} {'wall median ms':>15} {'wall p90 ms':>12}")
    for n in (int(v) for v in args.objects.split(",")):
        cost = cost_per_frame(n, args.frames)
        print(f"{n:>8} {cost['cpu'][0]:>14.3f} {cost['cpu'][1]:>11.3f} {cost['wall'][0]:>15.3f} {cost['wall'][1]:>12.3f}")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"\nframes with every object masked (>= 99% of its true box), 8 objects, {args.frames} frames")
    print(f"{'miss rate':>9} {'detections':>11} {'tracks':>7} {'tracks+dets':>12}")
    for rate in (float(v) for v in args.misses.split(",")):
        plain, tracks, both = coverage(rate, args.frames)
        print(f"{rate:>9.2f} {plain:>11.1%} {tracks:>7.1%} {both:>12.1%}")


if __name__ == "__main__":
    main()
