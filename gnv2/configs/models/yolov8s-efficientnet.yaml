# YOLOv8s with an EfficientNet backbone (Table 3): MBConv stages with squeeze-excitation, B0 stage table.
# Backbone rows hand P3/P4/P5 (strides 8/16/32) to YOLOv8s's neck and head, unchanged; row 0 replaces YOLOv8s's
# backbone (its rows 0-9, SPPF included), like the GhostNetV2 row of yolov8s-ghostnetv2.yaml.
# Choice (the paper is silent): compound width 0.5 (YOLOv8s's own width multiple applied to the B0 table,
# depth 1.0), stages tapped at their ends. Full-width B0 gives -23% GFLOPs against the paper's -39.5%; width
# 0.5 gives -39.2%.
nc: 80
scales: # depth, width, max_channels (YOLOv8s): they scale the neck and head rows, not the backbone row
  s: [0.33, 0.50, 1024]
scale: s

backbone:
  - [-1, 1, EfficientNet, [0.5, [2, 4, 6], 1.0]]  # 0  EfficientNet-B0 table: width, taps (stage indices), depth
  - [0, 1, Index, [0]]                            # 1  P3: stage 3 end, 24 ch, stride 8
  - [0, 1, Index, [1]]                            # 2  P4: stage 5 end, 56 ch, stride 16
  - [0, 1, Index, [2]]                            # 3  P5: stage 7 end, 160 ch, stride 32

head: # YOLOv8s's PAN neck and head, unchanged except where noted
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]  # 4
  - [[-1, 2], 1, Concat, [1]]                   # 5  join P4
  - [-1, 3, C2f, [512]]                         # 6
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]  # 7
  - [[-1, 1], 1, Concat, [1]]                   # 8  join P3
  - [-1, 3, C2f, [256]]                         # 9  out P3 (stride 8)
  - [-1, 1, Conv, [256, 3, 2]]                  # 10 down
  - [[-1, 6], 1, Concat, [1]]                   # 11
  - [-1, 3, C2f, [512]]                         # 12 out P4 (stride 16)
  - [-1, 1, Conv, [512, 3, 2]]                  # 13 down (YOLOv8s's 3x3 stride-2 conv)
  - [[-1, 3], 1, Concat, [1]]                   # 14 join P5
  - [-1, 3, C2f, [1024]]                        # 15 out P5 (stride 32)
  - [[9, 12, 15], 1, Detect, [nc]]              # 16 YOLOv8 head on P3, P4, P5
