# Issue 20's BF16 learning check for GNV2 (3 seeds; mean +- std per row in report.md): amp (BF16 autocast on a
# CPU with native BF16) against --amp false, both with the wide-view training BatchNorm (gnv2.train.wide_batchnorm).
# The README's short-run budget: `gnv2 data synth --n 240 --imgsz 160`, 20 epochs at 160, batch 16.
#   gnv2 data synth --out runs/synth240 --n 240 --imgsz 160 --seed 0
#   gnv2 ablate --grid benchmarks/grids/seeds_precision_gnv2.yaml --data runs/synth240/data.yaml --seeds 3 --no-latency --out runs/ablate
#   python benchmarks/heldout_score.py runs/ablate/seeds_gnv2 --compare seeds_gnv2-gnv2 seeds_gnv2-gnv2-fp32
name: seeds_gnv2
title: GNV2, BF16 against FP32 (3 seeds)
baseline: gnv2
train: {epochs: 20, imgsz: 160, batch: 16, workers: 2}
rows:
  - model: gnv2
  - {model: gnv2, label: gnv2-fp32, overrides: {amp: false}}
