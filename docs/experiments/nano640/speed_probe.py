"""How fast a YOLOv5n and a YOLOv5s of our four classes run in onnxruntime fp32 (2 threads) at 640x480 and
1280x960, untrained (speed does not depend on the weights): whether a smaller network could meet the
detection budget before it is trained. Median of 10 runs after 3 warm-ups.

    python docs/experiments/nano640/speed_probe.py
"""

import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from applepheno.train.model import Model

torch.set_num_threads(2)
with tempfile.TemporaryDirectory() as tmp:
    for variant in ("n", "s"):
        model = Model("train/yolov5s.yaml", nc=4, variant=variant, verbose=False).eval()
        for h, w in ((480, 640), (960, 1280)):
            path = str(Path(tmp) / f"y5{variant}_{w}.onnx")
            torch.onnx.export(model, torch.zeros(1, 3, h, w), path, opset_version=13, dynamo=False)
            so = ort.SessionOptions()
            so.intra_op_num_threads = 2
            sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
            feed = {sess.get_inputs()[0].name: np.random.rand(1, 3, h, w).astype(np.float32)}
            for _ in range(3):
                sess.run(None, feed)
            times = []
            for _ in range(10):
                t = time.perf_counter()
                sess.run(None, feed)
                times.append((time.perf_counter() - t) * 1000)
            print(f"YOLOv5{variant} {w}x{h}: {np.median(times):.1f} ms")
