"""Do the flags tell the truth? Counts, for measured pairs with truth, of what must never go out `measured`.

A tree whose stem depth is more than 10 % off the truth has every size wrong by as much, so none of its
three tree phenotypes may be flagged `measured`; and no value outside the plausibility table
(device/measure/plausibility.py) may be either. The audit reads `applepheno measure`'s CSVs and the pairs'
truth.json:

    python -m applepheno.bench.flag_audit runs/ab_test9101d/defaults/results.csv --truth runs/accuracy/pairs_final
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from applepheno.device.measure.phenotypes import MEASURED
from applepheno.device.measure.plausibility import RANGES

TREE_VALUES = ("trunk_diameter", "ground_diameter", "tree_height")  # each its own plausibility rule
DEPTH_OFF = 0.10


def audit(results_csv: Path, truth_root: Path) -> dict:
    """The counts: trees, trees with a stem depth > 10 % off, those of them with a `measured` tree value,
    and values outside the plausibility table flagged `measured` (tree values and fruit)."""
    rows = list(csv.DictReader(results_csv.open()))
    out = {"trees": 0, "with_depth": 0, "depth_off": 0, "depth_off_measured": [], "implausible_measured": []}
    for r in rows:
        truth_file = truth_root / r["tree"] / "truth.json"
        if not truth_file.is_file():
            continue
        out["trees"] += 1
        truth = json.loads(truth_file.read_text())["tree"]
        true_depth = float(truth["graft_center_mm"][2])
        if r["tree_depth_mm"]:
            out["with_depth"] += 1
            off = float(r["tree_depth_mm"]) / true_depth - 1.0
            if abs(off) > DEPTH_OFF:
                out["depth_off"] += 1
                measured = [name for name in TREE_VALUES if r[f"{name}_flag"] == MEASURED]
                if measured:
                    out["depth_off_measured"].append(f"{r['tree']} ({off:+.0%}: {', '.join(measured)})")
        for name in TREE_VALUES:
            v = r[f"{name}_mm"]
            if v and r[f"{name}_flag"] == MEASURED and not RANGES[name].holds(float(v)):
                out["implausible_measured"].append(f"{r['tree']} {name} {float(v):.1f}")
    fruits = results_csv.with_name(results_csv.stem + "_fruits.csv")
    if fruits.is_file():
        for f in csv.DictReader(fruits.open()):
            for key in ("horizontal_mm", "vertical_mm"):
                if f[key] and f["flag"] == MEASURED and not RANGES["fruit_diameter"].holds(float(f[key])):
                    out["implausible_measured"].append(f"{f['tree']} fruit {f['fruit']} {key} {float(f[key]):.1f}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", type=Path, help="results.csv of applepheno measure")
    p.add_argument("--truth", type=Path, required=True, help="the pairs' folder (tree_*/truth.json)")
    args = p.parse_args(argv)
    a = audit(args.results, args.truth)
    print(f"{a['trees']} trees, {a['with_depth']} with a stem depth; {a['depth_off']} of them more than "
          f"{DEPTH_OFF:.0%} off, {len(a['depth_off_measured'])} of those with a `measured` tree value; "
          f"{len(a['implausible_measured'])} values outside the plausibility table flagged `measured`")
    for line in a["depth_off_measured"] + a["implausible_measured"]:
        print("  " + line)
    return 1 if a["depth_off_measured"] or a["implausible_measured"] else 0


if __name__ == "__main__":
    sys.exit(main())
