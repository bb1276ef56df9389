"""Two signals of a stem depth's reliability, from recorded outputs: the matched parts' depth spread (range /
median) and a precision bound, the stem's disparity x sqrt(its part count). Counts the trees that go out
`measured` with the stem more than 10 % off ("bad") and within it ("good"), and how many each threshold flags.

    python docs/experiments/stem_foot/parts_signals.py FOCAL_X_BASELINE OUT/variant PAIRS [...]

FOCAL_X_BASELINE: the virtual focal (px) times the baseline (mm), e.g. 17784 for the Realme GT Neo2."""
import json
import re
import sys
from pathlib import Path

import numpy as np

fb = float(sys.argv[1])
rows = []
for out, pairs in zip(sys.argv[2::2], sys.argv[3::2]):
    for f in sorted(Path(out, "results_trees").glob("*.json")):
        j = json.loads(f.read_text())
        truth = json.loads(Path(pairs, f.stem, "truth.json").read_text())["tree"]
        ph = j.get("phenotypes") or {}
        trunk = ph.get("trunk_diameter") or {}
        n = (j.get("stem_check") or {}).get("matched_parts")
        if trunk.get("depth_mm") is None or not n:
            continue
        keys = ("trunk_diameter", "ground_diameter", "tree_height")
        if not any((ph.get(k) or {}).get("flag") == "measured" for k in keys):
            continue
        depths = [j["detections"][int(i)]["depth_mm"] for i in re.findall(r"#(\d+)", trunk.get("depth_source") or "")]
        depths = [d for d in depths if d]
        spread = (max(depths) - min(depths)) / float(np.median(depths)) if depths else 0.0
        bad = abs(trunk["depth_mm"] / truth["graft_center_mm"][2] - 1) > 0.10
        rows.append((bad, spread, fb / trunk["depth_mm"] * np.sqrt(n)))
a = np.array(rows)
bad, good = a[a[:, 0] == 1], a[a[:, 0] == 0]
print(f"measured trees: {len(bad)} with the stem > 10 % off, {len(good)} within")
for t in (0.2, 0.3, 0.4):
    print(f"spread > {t}: flags {int((bad[:, 1] > t).sum())} bad, {int((good[:, 1] > t).sum())} good")
for t in (6, 7, 9, 12):
    print(f"disparity x sqrt(parts) < {t}: flags {int((bad[:, 2] < t).sum())} bad, {int((good[:, 2] < t).sum())} good")
