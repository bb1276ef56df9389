"""Detect: the YOLOv5 detector on ncnn, onnxruntime or OpenCV DNN, its pre-processing, NMS and trunk stacks."""
