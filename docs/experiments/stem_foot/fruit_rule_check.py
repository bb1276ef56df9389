"""A flags-only rule against the run before it: per run of two tune.sh OUTs, whether every value stayed the same,
which trees changed flags, and how many trees go out `measured` with the stem depth more than 10 % off.

    python docs/experiments/stem_foot/fruit_rule_check.py BEFORE_OUT BEFORE_VARIANT AFTER_OUT AFTER_VARIANT"""
import csv
import json
import sys
from pathlib import Path

MEASURED = "measured"

SETS = {"tune_random30": "runs/tune_random30", "tune_r9202": "runs/tune_r9202", "tune_r9203": "runs/tune_r9203",
        "tune_r9211": "runs/tune_r9211", "tune9001_16": "runs/tune9001_16", "tune9001": "runs/tune9001",
        "landscape_tune64_pairs_pairs_portrait": "runs/landscape_tune64/pairs/pairs/portrait",
        "landscape_tune64_pairs_pairs_landscape_left": "runs/landscape_tune64/pairs/pairs/landscape-left",
        "landscape_tune64_pairs_pairs_landscape_right": "runs/landscape_tune64/pairs/pairs/landscape-right"}
VALUES = ("trunk_diameter_mm", "ground_diameter_mm", "tree_height_mm", "fruit_horizontal_mean_mm",
          "fruit_vertical_mean_mm", "tree_depth_mm")
FLAGS = ("trunk_diameter_flag", "ground_diameter_flag", "tree_height_flag")
if __name__ == "__main__":
    before_out, before_var, after_out, after_var = sys.argv[1:5]
    total = {"bad_before": 0, "bad_after": 0, "good_flagged": 0, "bad_flagged": 0}
    for run in sorted(p for p in Path(after_out).iterdir() if any(p.name.startswith(k + "_") for k in SETS)):
        pairs = SETS[max((k for k in SETS if run.name.startswith(k + "_")), key=len)]
        rows = [{r["tree"]: r for r in csv.DictReader(open(Path(o, run.name, v, "results.csv")))}
                for o, v in ((before_out, before_var), (after_out, after_var))]
        same = all(rows[0][t][k] == rows[1][t][k] for t in rows[0] for k in VALUES)
        changed = []
        for tree, b in rows[0].items():
            a = rows[1][tree]
            if not b["tree_depth_mm"]:
                continue
            truth = json.loads(Path(pairs, tree, "truth.json").read_text())["tree"]["graft_center_mm"][2]
            bad = abs(float(b["tree_depth_mm"]) / truth - 1) > 0.10
            was, now = (any(r[k] == MEASURED for k in FLAGS) for r in (b, a))
            total["bad_before"] += bad and was
            total["bad_after"] += bad and now
            if was and not now:
                total["bad_flagged" if bad else "good_flagged"] += 1
                changed.append(f"{tree} ({100 * (float(b['tree_depth_mm']) / truth - 1):+.0f} %)")
        print(f"{run.name}: values {'identical' if same else 'CHANGED'}; "
              f"newly unconfirmed: {', '.join(changed) or '-'}")
    print(f"measured with the stem > 10 % off: {total['bad_before']} -> {total['bad_after']}; newly unconfirmed: "
          f"{total['bad_flagged']} of those, {total['good_flagged']} within 10 %")
