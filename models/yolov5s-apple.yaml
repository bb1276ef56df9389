format: applepheno-detector/1
names: [fruit, graft, trunk, whole_tree]
input_size: [960, 736]
strides: [8, 16, 32]
anchors:
- [10, 13, 16, 30, 33, 23]
- [30, 61, 62, 45, 59, 119]
- [116, 90, 156, 198, 373, 326]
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
