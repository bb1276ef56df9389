"""Offline: the union / trunk ratio of a batch (the median over its trees with both measured) in place of 2.18
for that batch's fallbacks, scored from ab_options outputs without rerunning anything.

    python docs/experiments/trunk_confirm/batch_ratio.py OUT/VARIANT [OUT2/VARIANT ...]
"""
import csv
import json
import statistics as st
import sys
from pathlib import Path


def mape(errors: list[float]) -> float:
    return round(100 * st.mean(errors), 2) if errors else float("nan")


for out in map(Path, sys.argv[1:]):
    head = open(out.parent / "ab.md").readline().split()
    pairs = Path(head[head.index("applepheno.bench.ab_options") + 1])
    rows = list(csv.DictReader(open(out / "results.csv")))
    both = [float(r["ground_diameter_mm"]) / float(r["trunk_diameter_mm"]) for r in rows
            if r["trunk_diameter_flag"] == "measured" and r["ground_diameter_flag"] == "measured"]
    ratio = st.median(both) if len(both) >= 5 else 2.18
    before, after = {"trunk": [], "ground": []}, {"trunk": [], "ground": []}
    for r in rows:
        t = json.load(open(pairs / r["tree"] / "truth.json"))
        true = {"trunk": t["trunk_diameter_mm"], "ground": t["ground_diameter_mm"]}
        read = {k: float(r[f"{k}_diameter_mm"]) if r[f"{k}_diameter_mm"] else None for k in true}
        new = dict(read)
        if r["trunk_diameter_flag"].startswith("fallback:graft/") and read["ground"]:
            new["trunk"] = read["ground"] / ratio
        if r["ground_diameter_flag"].startswith("fallback:trunk*") and read["trunk"]:
            new["ground"] = read["trunk"] * ratio
        for k in true:
            if read[k]:
                before[k].append(abs(read[k] / true[k] - 1))
            if new[k]:
                after[k].append(abs(new[k] / true[k] - 1))
    print(f"{out}: batch ratio {ratio:.2f} (n={len(both)}), trunk {mape(before['trunk'])} -> {mape(after['trunk'])}, "
          f"ground {mape(before['ground'])} -> {mape(after['ground'])}")
