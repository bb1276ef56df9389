"""Tree height on tuning pairs as the ground contact's precision rule is relaxed (MAX_BASE_ERROR).

The base row is refused where 0.25 px of disparity moves it by more than MAX_BASE_ERROR of the box's height;
the box's own bottom then stands in. Each pair is detected once (cached) and measured at every setting.

    python docs/experiments/ground_plane/base_error_sweep.py PAIRS [PAIRS ...] --values 0.03,0.05,0.08,1
"""

import argparse
import json
from pathlib import Path

import numpy as np

from applepheno.bench.ab_options import CachedDetector
from applepheno.device.capture.pair import find_pairs
from applepheno.device.detect.detector import load_detector
from applepheno.device.measure import ground_contact as gc
from applepheno.device.pipeline import run_pair

p = argparse.ArgumentParser()
p.add_argument("pairs", type=Path, nargs="+")
p.add_argument("--values", default="0.03,0.05,0.08,1.0")
a = p.parse_args()
values = [float(v) for v in a.values.split(",")]
det = load_detector("models/yolov5s-apple.yaml", backend="ncnn")
for root in a.pairs:
    errs = {v: [] for v in values}
    refused = {v: 0 for v in values}
    for pair in find_pairs(root):
        cached = CachedDetector(det)
        truth = json.loads((pair / "truth.json").read_text())["tree_height_mm"]
        for v in values:
            gc.MAX_BASE_ERROR = v
            r = run_pair(pair, cached)
            h = r.phenotypes.tree_height
            base = h.detail.get("base") or {}
            refused[v] += "reason" in base
            if h.value_mm is not None:
                errs[v].append(abs(h.value_mm / truth - 1) * 100)
    print(root, " | ".join(f"{v:g}: height MAPE {np.mean(errs[v]):.2f} (n={len(errs[v])}, base refused {refused[v]})"
                           for v in values), flush=True)
