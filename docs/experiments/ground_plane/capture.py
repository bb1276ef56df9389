"""Capture what the ground-contact fit sees on each pair (the dense map, the tree box, the stem), with the
truth's plane and base, so fit variants can be compared offline.

    python docs/experiments/ground_plane/capture.py PAIRS OUT.pkl
"""

import pickle
import sys
from pathlib import Path

import numpy as np

import applepheno.device.pipeline as pl
from applepheno.bench.ab_options import CachedDetector
from applepheno.device.capture.pair import find_pairs
from applepheno.device.detect.detector import load_detector

pairs_root, out = Path(sys.argv[1]), Path(sys.argv[2])
det = CachedDetector(load_detector("models/yolov5s-apple.yaml", backend="ncnn"))
orig = pl.find_ground_contact
seen = []


def spy(dense, box_v, stem_x_v, stem_disp):
    seen.append((dense, box_v, stem_x_v, stem_disp))
    return orig(dense, box_v, stem_x_v, stem_disp)


pl.find_ground_contact = spy
rows = []
for pair in find_pairs(pairs_root):
    seen.clear()
    r = pl.run_pair(pair, det)
    truth = __import__("json").loads((pair / "truth.json").read_text())
    if not seen:
        print(pair.name, "no ground fit", file=sys.stderr)
        continue
    dense, box_v, stem_x_v, stem_disp = seen[0]
    cam = r.virtual
    vi = None
    h_mm = truth["camera"]["height_mm"]
    down = np.array(truth["camera"]["gravity_down_main"], float)
    base_mm = np.array(truth["tree"]["trunk_base_mm"], float)
    rows.append({"tree": pair.name, "dense": dense, "box_v": box_v, "stem_x_v": stem_x_v, "stem_disp": stem_disp,
                 "focal_px": cam["focal_px"], "size_px": cam["size_px"], "main_scale": cam["main_scale"],
                 "height_mm": h_mm, "down": down, "base_mm": base_mm,
                 "tree_height_mm": truth["tree_height_mm"],
                 "result_height_mm": r.phenotypes.tree_height.value_mm})
    print(pair.name, file=sys.stderr)
out.write_bytes(pickle.dumps(rows))
