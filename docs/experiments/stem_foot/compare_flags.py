"""A flags-only rule on one set: two results.csv of the same pairs, before and after; whether every value stayed,
which trees lost a `measured` flag, and the trees measured with the stem more than 10 % off, before and after.

    python docs/experiments/stem_foot/compare_flags.py BEFORE.csv AFTER.csv PAIRS"""
import csv
import json
import sys
from pathlib import Path

VALUES = ("trunk_diameter_mm", "ground_diameter_mm", "tree_height_mm", "fruit_horizontal_mean_mm",
          "fruit_vertical_mean_mm", "tree_depth_mm")
FLAGS = ("trunk_diameter_flag", "ground_diameter_flag", "tree_height_flag")
before, after = ({r["tree"]: r for r in csv.DictReader(open(p))} for p in sys.argv[1:3])
pairs = Path(sys.argv[3])
same = all(before[t][k] == after[t][k] for t in before for k in VALUES)
lost, bad = [], {"before": [], "after": []}
for tree, b in before.items():
    if not b["tree_depth_mm"]:
        continue
    truth_mm = json.loads((pairs / tree / "truth.json").read_text())["tree"]["graft_center_mm"][2]
    off = float(b["tree_depth_mm"]) / truth_mm - 1
    for name, r in (("before", b), ("after", after[tree])):
        if abs(off) > 0.10 and any(r[k] == "measured" for k in FLAGS):
            bad[name].append(f"{tree} ({100 * off:+.0f} %)")
    if any(b[k] == "measured" for k in FLAGS) and not any(after[tree][k] == "measured" for k in FLAGS):
        lost.append(f"{tree} ({100 * off:+.0f} %)")
print(f"{pairs}: values {'identical' if same else 'CHANGED'}; lost `measured`: {', '.join(lost) or '-'}; "
      f"measured with the stem > 10 % off: {', '.join(bad['before']) or 'none'} -> {', '.join(bad['after']) or 'none'}")
