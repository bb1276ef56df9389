# train/yolov5s.yaml with its anchors scaled for a 1280 px input (the shipped model's stage 3).
# YOLOv5 v6.0+ layout (6x6/2 stem conv, C3, SPPF, PANet neck, Detect at strides 8/16/32).
# One file for every scale: depth_multiple / width_multiple are overridden by `scales[<variant>]`
# (train --variant n|s|m|l|x); the top-level values are the 's' model.
nc: 4
depth_multiple: 0.33  # repeats of the C3 blocks
width_multiple: 0.50  # channels
scales:  # [depth_multiple, width_multiple]
  n: [0.33, 0.25]
  s: [0.33, 0.50]
  m: [0.67, 0.75]
  l: [1.00, 1.00]
  x: [1.33, 1.25]
anchors:  # the COCO anchors x 4/3, for 1280 px fine-tuned from a 960 px model: each object keeps its 960 px anchor ratio
  - [13, 17, 21, 40, 44, 31]  # P3/8
  - [40, 81, 83, 60, 79, 159]  # P4/16
  - [155, 120, 208, 264, 497, 435]  # P5/32

# [from, repeats, module, args]
backbone:
  - [-1, 1, Conv, [64, 6, 2, 2]]  # 0-P1/2
  - [-1, 1, Conv, [128, 3, 2]]  # 1-P2/4
  - [-1, 3, C3, [128]]
  - [-1, 1, Conv, [256, 3, 2]]  # 3-P3/8
  - [-1, 6, C3, [256]]
  - [-1, 1, Conv, [512, 3, 2]]  # 5-P4/16
  - [-1, 9, C3, [512]]
  - [-1, 1, Conv, [1024, 3, 2]]  # 7-P5/32
  - [-1, 3, C3, [1024]]
  - [-1, 1, SPPF, [1024, 5]]  # 9

head:
  - [-1, 1, Conv, [512, 1, 1]]
  - [-1, 1, Upsample, [2]]
  - [[-1, 6], 1, Concat, []]  # cat backbone P4
  - [-1, 3, C3, [512, false]]  # 13

  - [-1, 1, Conv, [256, 1, 1]]
  - [-1, 1, Upsample, [2]]
  - [[-1, 4], 1, Concat, []]  # cat backbone P3
  - [-1, 3, C3, [256, false]]  # 17 (P3/8-small)

  - [-1, 1, Conv, [256, 3, 2]]
  - [[-1, 14], 1, Concat, []]  # cat head P4
  - [-1, 3, C3, [512, false]]  # 20 (P4/16-medium)

  - [-1, 1, Conv, [512, 3, 2]]
  - [[-1, 10], 1, Concat, []]  # cat head P5
  - [-1, 3, C3, [1024, false]]  # 23 (P5/32-large)

  - [[17, 20, 23], 1, Detect, [nc, anchors]]  # raw P3, P4, P5 maps
