"""Tree height from perfect inputs in the stem's vertical plane: what the geometry alone gets wrong.

For each simulator pair the true top row (the true whole-tree box's top), the true base (the trunk axis at the
ground, projected), its true depth and the true gravity go into the height model of measure/phenotypes.py
(the top's ray meets the vertical plane through the stem that faces the camera). The error left is the
model's: a crown seen from below shows its near side at its top row, nearer than the stem's plane.

    python docs/experiments/tree_top/plane_model.py runs/tune9001 runs/tune_random30
"""

import json
import sys
from pathlib import Path

import numpy as np

for root in sys.argv[1:]:
    errs = []
    for truth_file in sorted(Path(root).glob("*/truth.json")):
        truth = json.loads(truth_file.read_text())
        cam, main = truth["camera"], truth["camera"]["main"]
        down = np.array(cam["gravity_down_main"]) / np.linalg.norm(cam["gravity_down_main"])
        base = np.array(truth["tree"]["trunk_base_mm"])
        normal = np.array([0.0, 0.0, 1.0]) - down[2] * down
        normal /= np.linalg.norm(normal)
        u = main["cx_px"] + main["focal_px"] * base[0] / base[2]
        top_row = truth["tree"]["box_px"][1]
        ray = np.array([(u - main["cx_px"]) / main["focal_px"], (top_row - main["cy_px"]) / main["focal_px"], 1.0])
        top = ray * np.dot(base, normal) / np.dot(ray, normal)
        errs.append(100.0 * (np.dot(base - top, down) / truth["tree_height_mm"] - 1.0))
    e = np.array(errs)
    print(f"{root}: {e.size} trees, height error of the model with true inputs: mean {e.mean():+.2f} %, "
          f"median {np.median(e):+.2f} %, sd {e.std():.2f}")
