"""The fruit-behind-the-stem signal at several thresholds, from a tune.sh OUT measured with the patch
(fruit_behind_stem.patch records `fruit_to_stem` in the per-tree JSON's stem_check) and the same runs
before it: of the trees measured before, how many with the stem > 10 % off, and within, each threshold flags.

    python docs/experiments/stem_foot/fruit_curve.py BEFORE_OUT BEFORE_VARIANT AFTER_OUT AFTER_VARIANT"""
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from fruit_rule_check import SETS  # noqa: E402

FLAGS = ("trunk_diameter_flag", "ground_diameter_flag", "tree_height_flag")
before_out, before_var, after_out, after_var = sys.argv[1:5]
bad, good = [], []
for run in sorted(p for p in Path(after_out).iterdir() if any(p.name.startswith(k + "_") for k in SETS)):
    pairs = SETS[max((k for k in SETS if run.name.startswith(k + "_")), key=len)]
    before = {r["tree"]: r for r in csv.DictReader(open(Path(before_out, run.name, before_var, "results.csv")))}
    for f in sorted((run / after_var / "results_trees").glob("*.json")):
        b = before[f.stem]
        if not b["tree_depth_mm"] or not any(b[k] == "measured" for k in FLAGS):
            continue
        ratio = (json.loads(f.read_text()).get("stem_check") or {}).get("fruit_to_stem")
        truth_mm = json.loads(Path(pairs, f.stem, "truth.json").read_text())["tree"]["graft_center_mm"][2]
        (bad if abs(float(b["tree_depth_mm"]) / truth_mm - 1) > 0.10 else good).append(ratio)
print(f"measured before: {len(bad)} with the stem > 10 % off, {len(good)} within")
for t in (1.10, 1.12, 1.15, 1.18):
    n_bad = sum(r is not None and r > t for r in bad)
    n_good = sum(r is not None and r > t for r in good)
    print(f"fruit median > {t:.2f} x the stem's depth: flags {n_bad} and {n_good}")
