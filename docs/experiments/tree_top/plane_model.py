"""Tree height from perfect inputs in the stem's vertical plane: what the geometry alone gets wrong.

For each simulator pair the true top row (the true whole-tree box's top), the true base (the trunk axis at the
ground, projected), its true depth and the true gravity go into the height model of measure/phenotypes.py
(the top's ray meets the vertical plane through the stem that faces the camera). The error left is the
model's: a crown seen from below shows its near side at its top row, nearer than the stem's plane. Each
roundness r then reads the top on the plane r * (box half-width) * tan(elevation / 2) nearer the phone
(MeasureOptions.crown_roundness: the tangent plane of a spherical crown top).

    python docs/experiments/tree_top/plane_model.py runs/tune9001 runs/tune_random30 --roundness 0 0.5 0.75 1
"""

import argparse
import json
from pathlib import Path

import numpy as np


def height_errors(root: Path, roundness: float) -> np.ndarray:
    errs = []
    for truth_file in sorted(root.glob("*/truth.json")):
        truth = json.loads(truth_file.read_text())
        cam, main = truth["camera"], truth["camera"]["main"]
        down = np.array(cam["gravity_down_main"]) / np.linalg.norm(cam["gravity_down_main"])
        base = np.array(truth["tree"]["trunk_base_mm"])
        normal = np.array([0.0, 0.0, 1.0]) - down[2] * down
        normal /= np.linalg.norm(normal)
        u = main["cx_px"] + main["focal_px"] * base[0] / base[2]
        x1, top_row, x2, _ = truth["tree"]["box_px"]
        ray = np.array([(u - main["cx_px"]) / main["focal_px"], (top_row - main["cy_px"]) / main["focal_px"], 1.0])
        elevation = np.arcsin(-np.dot(ray, down) / np.linalg.norm(ray))
        radius = roundness * 0.5 * (x2 - x1) * np.dot(base, normal) / main["focal_px"]
        plane = base - radius * np.tan(elevation / 2) * normal
        top = ray * np.dot(plane, normal) / np.dot(ray, normal)
        errs.append(100.0 * (np.dot(base - top, down) / truth["tree_height_mm"] - 1.0))
    return np.array(errs)


p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("roots", nargs="+", type=Path)
p.add_argument("--roundness", nargs="+", type=float, default=[0.0])
args = p.parse_args()
for root in args.roots:
    for r in args.roundness:
        e = height_errors(root, r)
        print(f"{root} roundness {r:g}: {e.size} trees, height error with true inputs: mean {e.mean():+.2f} %, "
              f"median {np.median(e):+.2f} %, sd {e.std():.2f}, MAPE {np.abs(e).mean():.2f}")
