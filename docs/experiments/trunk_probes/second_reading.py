"""On the trees whose trunk fell back to union / 2.18: that fallback's error against the trunk read at the lowest
trunk boxes instead (the reading of a run with every graft box dropped), where that reading passes the check.

    for s in tune_r9201 tune_r9202 tune_r9203 tune_r9211 tune9001_16 tune9001; do
      python -m applepheno.bench.ab_options runs/$s --backend ncnn --out runs/alt_$s --variant "def:trunk_reread=false"
      python -m applepheno.bench.ab_options runs/$s --backend ncnn --drop graft --out runs/altdrop_$s --variant "drop:"
      python docs/experiments/trunk_probes/second_reading.py runs/$s runs/alt_$s/def runs/altdrop_$s/drop
    done
"""

import argparse
import csv
import json
from pathlib import Path

import numpy as np

LO, HI = 0.37, 0.57  # MeasureOptions.trunk_graft_ratio_range


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", type=Path)
    p.add_argument("run", type=Path, help="the variant folder of the run with graft boxes")
    p.add_argument("dropped", type=Path, help="the variant folder of the run with every graft box dropped")
    a = p.parse_args()
    second = {r["tree"]: r for r in csv.DictReader(open(a.dropped / "results.csv"))}
    fallback_err, second_err, passes = [], [], []
    for tj in sorted((a.run / "results_trees").glob("tree_*.json")):
        ph = json.loads(tj.read_text())["phenotypes"]
        trunk, union = ph["trunk_diameter"], ph["ground_diameter"]["value_mm"]
        other = second.get(tj.stem, {}).get("trunk_diameter_mm")
        if not (trunk.get("flag") or "").startswith("fallback:graft/") or not other or not union:
            continue
        truth = json.loads((a.pairs / tj.stem / "truth.json").read_text())["trunk_diameter_mm"]
        fallback_err.append(abs(trunk["value_mm"] / truth - 1) * 100)
        second_err.append(abs(float(other) / truth - 1) * 100)
        passes.append(LO <= float(other) / union <= HI)
    ok = np.array(passes, bool)
    fb, sr = np.array(fallback_err), np.array(second_err)
    print(f"{a.pairs.name}: {len(fb)} trees at union / 2.18, mean |error| {fb.mean() if len(fb) else np.nan:.1f} %; "
          f"the second reading passes the check on {ok.sum()}: {sr[ok].mean() if ok.any() else np.nan:.1f} % "
          f"there, against {fb[ok].mean() if ok.any() else np.nan:.1f} % for union / 2.18")


if __name__ == "__main__":
    main()
