# The `make demo` grid: YOLOv8n, the nano YOLO that barn robots start from, against GNV2, the paper's
# detector (YOLOv8s neck and head on a GhostNetV2 backbone with CBAM and SCDown), trained from scratch on
# the synthetic barn scenes of `gnv2 data synth` at a budget two CPU cores finish in minutes. Read the
# table left to right: what GNV2's extra parameters and GFLOPs buy in mAP, and what they cost in CPU
# latency (which GFLOPs understate for GNV2's depthwise and attention layers).
name: demo
title: YOLOv8n against GNV2 on synthetic barn scenes
baseline: yolov8n
# 20 epochs: mosaic closes for the last 10 (close_mosaic), so at 12 a model saw mosaics for 2 epochs only and
# GNV2 stopped at mAP50 0.41; at 20 both rows pass 0.5 (0.80 / 0.70 on an AMD EPYC Zen 5, 3.5 min for the grid).
train: {epochs: 20, imgsz: 128, batch: 8}
rows:
  - model: yolov8n
  - model: gnv2
