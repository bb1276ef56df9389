"""One pass and two passes of an exported detector, inside the labelled tree and over every label.

    python docs/experiments/two_pass/eval_ap.py SIDECAR DATA_YAML [DATA_YAML ...]
"""

import json
import sys

from applepheno.bench.detector_map import detector_map50
from applepheno.device.detect.two_pass import TwoPassSettings

side = sys.argv[1]
for data in sys.argv[2:]:
    for label, tp in (("one pass 1280", None), ("two passes", TwoPassSettings())):
        r = detector_map50(side, "ncnn", data, split="val", two_pass=tp, inside_tree=True)
        row = {"data": data, "how": label, "inside_tree": {"map50": r["map50"], "ap50": r["ap50_per_class"]},
               "all_labels": r["all_labels"], "images": r["images"], "input_px": r["input_px_mean"]}
        print(json.dumps(row), flush=True)
