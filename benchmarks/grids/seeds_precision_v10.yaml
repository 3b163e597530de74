# Issue 20's learning checks, as one grid run with --seeds 3 (mean +- std per row in report.md):
#   BF16 learns as FP32 does: yolov8n with amp (BF16 autocast on a CPU with native BF16) against --amp false;
#   YOLOv10n's one-to-one (NMS-free) output, what gnv2 validates a YOLOv10 with, against YOLOv8n;
#   a rounding control: FP32 again in NCHW (the same arithmetic in another order), which shows how far
#   another rounding alone moves each seed and the mean (the scale a BF16 difference is read against).
# The README's short-run budget: `gnv2 data synth --n 240 --imgsz 160`, 20 epochs at 160, batch 16.
#   gnv2 data synth --out runs/synth240 --n 240 --imgsz 160 --seed 0
#   gnv2 ablate --grid benchmarks/grids/seeds_precision_v10.yaml --data runs/synth240/data.yaml --seeds 3 --no-latency
name: seeds
title: BF16 against FP32, YOLOv10n against YOLOv8n, FP32 in another layout (3 seeds)
baseline: yolov8n
train: {epochs: 20, imgsz: 160, batch: 16, workers: 2}
rows:
  - model: yolov8n
  - {model: yolov8n, label: yolov8n-fp32, overrides: {amp: false}}
  - {model: yolov8n, label: yolov8n-fp32-nchw, overrides: {amp: false, channels_last: false}}
  - model: yolov10n
