"""The trunks that became union / 2.18: truth, first reading, union reading and the fallback, per tree.

    python docs/experiments/trunk_confirm/fallback_trees.py OUT/def PAIRS [OUT2/def PAIRS2 ...]

OUT/def: an ab_options variant folder, e.g. runs/trunk_confirm/tuneC/tune_r9202__true_boxes_/def."""
import csv
import json
import re
import sys
from pathlib import Path


def pct(value: float, truth: float) -> str:
    return f"{100 * (value / truth - 1):+6.1f} %"


for out, pairs in zip(sys.argv[1::2], sys.argv[2::2]):
    for r in csv.DictReader(open(Path(out) / "results.csv")):
        if not r["trunk_diameter_flag"].startswith("fallback:graft"):
            continue
        t = json.load(open(Path(pairs) / r["tree"] / "truth.json"))
        m = re.search(r"read ([\d.]+) mm", r["trunk_diameter_flag"])
        first = float(m.group(1)) if m else float("nan")
        trunk, union = t["trunk_diameter_mm"], t["ground_diameter_mm"]
        union_read = float(r["ground_diameter_mm"] or "nan")
        print(f"{Path(pairs).name} {r['tree']} truth {trunk:5.1f} / {union:5.1f} mm (ratio {union / trunk:4.2f}) | "
              f"first reading {first:5.1f} ({pct(first, trunk)}), union {union_read:6.1f} ({pct(union_read, union)}),"
              f" union / 2.18 {pct(float(r['trunk_diameter_mm']), trunk)}")
