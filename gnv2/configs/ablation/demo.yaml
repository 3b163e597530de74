# The `make demo` grid: YOLOv8n, the nano YOLO that barn robots start from, against GNV2, the paper's
# detector (YOLOv8s neck and head on a GhostNetV2 backbone with CBAM and SCDown), trained from scratch on
# the synthetic barn scenes of `gnv2 data synth` at a budget two CPU cores finish in minutes. Read the
# table left to right: what GNV2's extra parameters and GFLOPs buy in mAP, and what they cost in CPU
# latency (which GFLOPs understate for GNV2's depthwise and attention layers).
name: demo
title: YOLOv8n against GNV2 on synthetic barn scenes
baseline: yolov8n
train: {epochs: 12, imgsz: 128, batch: 8}
rows:
  - model: yolov8n
  - model: gnv2
