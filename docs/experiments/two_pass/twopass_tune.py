"""The tuning comparison on random-look val images: one pass, two passes, two passes keeping cut boxes.

    python docs/experiments/two_pass/twopass_tune.py SIDECAR data/random800-1280/data.yaml 24
"""

import json
import sys
import time

from applepheno.bench.detector_map import detector_map50
from applepheno.device.detect.two_pass import TwoPassSettings

side, data, limit = sys.argv[1], sys.argv[2], int(sys.argv[3])
ways = (("one", None), ("two drop_cut", TwoPassSettings()), ("two keep cut", TwoPassSettings(drop_cut=False)))
for label, tp in ways:
    t = time.time()
    r = detector_map50(side, "ncnn", data, split="val", limit=limit, two_pass=tp, inside_tree=True)
    keys = ("map50", "ap50_per_class", "input_px_mean")
    print(label, json.dumps({k: r[k] for k in keys}), f"{time.time() - t:.0f}s", flush=True)
