"""How far the ground contact's base row lies from the true trunk base, by how far the stem depth is off.

    python docs/experiments/stem_foot/base_vs_depth.py OUT/variant PAIRS [OUT2/variant PAIRS2 ...]

OUT/variant: an ab_options variant folder (results_trees/*.json); PAIRS: its pairs with truth.json. Only
upright trees whose base came from the ground contact count. The base error is in mm along the stem at the
true depth, + when the base was found below the true base."""
import json
import sys
from pathlib import Path

import numpy as np

BINS = ((-1.0, -0.10), (-0.10, -0.05), (-0.05, -0.02), (-0.02, 0.02), (0.02, 0.05), (0.05, 0.10), (0.10, 1.0))

rows = []
for out, pairs in zip(sys.argv[1::2], sys.argv[2::2]):
    for f in sorted(Path(out, "results_trees").glob("*.json")):
        j = json.loads(f.read_text())
        truth = json.loads(Path(pairs, f.stem, "truth.json").read_text())
        tree, cam = truth["tree"], truth["camera"]["main"]
        ph = j.get("phenotypes") or {}
        depth = (ph.get("trunk_diameter") or {}).get("depth_mm")
        base = (ph.get("tree_height") or {}).get("base") or {}
        if depth is None or base.get("method") != "ground-contact" or base.get("moved_px") is None:
            continue
        _, y_mm, z_mm = tree["trunk_base_mm"]
        true_row = cam["cy_px"] + cam["focal_px"] * y_mm / z_mm
        row = base["box_bottom_px"] + base["moved_px"]
        rows.append((depth / tree["graft_center_mm"][2] - 1, (row - true_row) * z_mm / cam["focal_px"]))
a = np.array(rows)
print(f"{len(a)} trees")
print("| stem depth off | trees | base error, mm: median | 10th / 90th percentile |")
print("|---|---|---|---|")
for lo, hi in BINS:
    s = a[(a[:, 0] > lo) & (a[:, 0] <= hi), 1]
    if len(s):
        p10, p90 = np.percentile(s, [10, 90])
        print(f"| {100 * lo:+.0f} to {100 * hi:+.0f} % | {len(s)} | {np.median(s):+.0f} | {p10:+.0f} / {p90:+.0f} |")
