"""A run's trunk error split into its depth's and its width's in px: trunk = depth x px width, so per tree
(1 + trunk error) = (1 + depth error) x (1 + px error).

    python docs/experiments/heldout_true/decompose.py OUT/variant PAIRS"""
import json
import sys
from pathlib import Path

import numpy as np

rows = []
for f in sorted(Path(sys.argv[1], "results_trees").glob("*.json")):
    j = json.loads(f.read_text())
    truth = json.loads(Path(sys.argv[2], f.stem, "truth.json").read_text())["tree"]
    trunk = (j.get("phenotypes") or {}).get("trunk_diameter") or {}
    if trunk.get("value_mm") is None:
        continue
    t = trunk["value_mm"] / truth["trunk_diameter_mm"] - 1
    d = trunk["depth_mm"] / truth["graft_center_mm"][2] - 1
    rows.append((t, d, (1 + t) / (1 + d) - 1))
a = np.abs(np.array(rows))
print(f"{len(rows)} trunks: MAPE {100 * a[:, 0].mean():.2f} %; depth mean |error| {100 * a[:, 1].mean():.2f} %; "
      f"px width mean |error| {100 * a[:, 2].mean():.2f} %, median {100 * np.median([r[2] for r in rows]):+.2f} %")
