"""Which trees the two-part rule (stem_from_depth.TWO_PARTS_DISAGREE) flags, from recorded per-tree outputs:
the stem's matched parts as the trunk's depth source lists them, their depths, and the truth's stem depth.

    python docs/experiments/two_parts.py [--threshold 0.2] [--parts 2] OUT/variant PAIRS [OUT2/variant PAIRS2 ...]

OUT/variant: an ab_options variant folder (results_trees/*.json), PAIRS: the pairs with truth.json;
--parts N applies the rule to stems of 2 to N matched parts (the shipped rule: 2 only)."""
import json
import re
import sys
from pathlib import Path

import numpy as np

args = sys.argv[1:]
THRESHOLD, PARTS = 0.2, 2
while args and args[0].startswith("--"):
    flag, value, args = args[0], args[1], args[2:]
    THRESHOLD, PARTS = (float(value), PARTS) if flag == "--threshold" else (THRESHOLD, int(value))
total = {"off_measured": 0, "off_caught": 0, "good_measured": 0, "good_flagged": 0}
for out, pairs in zip(args[0::2], args[1::2]):
    for f in sorted(Path(out, "results_trees").glob("*.json")):
        j = json.loads(f.read_text())
        truth = json.loads(Path(pairs, f.stem, "truth.json").read_text())["tree"]
        tr = (j.get("phenotypes") or {}).get("trunk_diameter") or {}
        src, check = tr.get("depth_source") or "", j.get("stem_check") or {}
        if not src.startswith("stem median") or tr.get("depth_mm") is None:
            continue
        depths = [j["detections"][int(i)]["depth_mm"] for i in re.findall(r"#(\d+)", src)]
        depths = [d for d in depths if d]
        spread = (max(depths) - min(depths)) / float(np.median(depths))
        n = check.get("matched_parts")
        flagged = n is not None and 2 <= n <= PARTS and len(depths) == n and spread > THRESHOLD
        off = tr["depth_mm"] / truth["graft_center_mm"][2] - 1
        measured = any(((j["phenotypes"].get(k) or {}).get("flag") == "measured")
                       for k in ("trunk_diameter", "ground_diameter", "tree_height"))
        if not measured:
            continue
        kind = "off" if abs(off) > 0.10 else "good"
        total[f"{kind}_measured"] += 1
        if flagged:
            total["off_caught" if kind == "off" else "good_flagged"] += 1
            print(f"{out} {f.stem}: stem {100 * off:+.1f} % off, two parts {100 * spread:.0f} % apart -> flagged")
print(f"trees measured with a stem depth > 10 % off: {total['off_measured']}, flagged by the rule: "
      f"{total['off_caught']}; within 10 %: {total['good_measured']}, flagged: {total['good_flagged']}")
