# Deploy fallbacks: used only where a model file does not say. A .pt from `gnv2 train` records the size it
# trained at and its best-F1 confidence; an export carries both (and any in-graph NMS settings) in its
# metadata. Validation's scoring thresholds (conf 0.001 ...) live in configs/train/default.yaml.
imgsz: 640     # input size of weights that record none (zoo names, converted reference weights)
conf: 0.25     # score threshold of weights with no saved best-F1 confidence
iou: 0.7       # NMS IoU threshold
max_det: 300   # detections kept per image
