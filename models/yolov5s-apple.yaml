format: applepheno-detector/1
names: [fruit, graft, trunk, whole_tree]
input_size: [1280, 960]
strides: [8, 16, 32]
anchors:
- [13, 17, 21, 40, 44, 31]
- [40, 81, 83, 60, 79, 159]
- [155, 120, 208, 264, 497, 435]
preprocess:
  channel_order: RGB
  scale: 0.00392156862745098
  letterbox_color: [114, 114, 114]
input_blob: images
output_blobs: [head_p3, head_p4, head_p5]
output_layout: raw_conv
# the fp32 .bin is left out of git (28 MB): `make export-ncnn` writes it beside the fp16 one
files: {onnx: yolov5s-apple.onnx, ncnn_param: yolov5s-apple.param, ncnn_bin: yolov5s-apple.bin,
  ncnn_bin_fp16: yolov5s-apple.bin}
