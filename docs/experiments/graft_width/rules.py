"""The union's width rules scored offline from two ab_options variants of the same pairs: `edges`
(graft_width=edges) and `box` (graft_width=box), ground MAPE % per rule.

    python docs/experiments/graft_width/rules.py OUT PAIRS [OUT2 PAIRS2 ...]

OUT: an ab_options --out folder holding edges/ and box/ (e.g. runs/gw2/tune_r9202__backend_ncnn_)."""
import json
import sys
from pathlib import Path

import numpy as np

KS = (1.0, 1.1, 1.2, 1.3, 1.5)


def ground(out: Path, variant: str, tree: str) -> tuple[float | None, str]:
    g = json.loads((out / variant / "results_trees" / f"{tree}.json").read_text())["phenotypes"]["ground_diameter"]
    return g.get("value_mm"), g.get("method", "")


for out, pairs in zip(map(Path, sys.argv[1::2]), map(Path, sys.argv[2::2])):
    errs: dict[str, list[float]] = {}
    signed = []  # the edges' own error where both were read
    for f in sorted((out / "box" / "results_trees").glob("*.json")):
        b, bm = ground(out, "box", f.stem)
        e, em = ground(out, "edges", f.stem)
        if b is None or bm != "box width":
            continue  # no graft box: the ground is trunk x 2.18 whatever the rule
        truth = json.loads((pairs / f.stem / "truth.json").read_text())["ground_diameter_mm"]
        e = e if em == "silhouette edges" else None
        if e is not None:
            signed.append(e / truth - 1)
        rules = {"box": b, "edges": e if e is not None else b, "narrower": min(b, e) if e is not None else b}
        for k in KS:
            rules[f"edges<={k}box"] = e if e is not None and e <= k * b else b
        for name, v in rules.items():
            errs.setdefault(name, []).append(abs(v / truth - 1))
    n = len(errs.get("box", []))
    print(f"{out.name} ({n} trees with a graft box): " + ", ".join(
        f"{name} {100 * np.mean(v):.2f}" for name, v in errs.items()))
    if signed:
        q = 100 * np.percentile(signed, [25, 50, 75])
        print(f"  edges' error: median {q[1]:+.1f} %, middle half {q[0]:+.1f} to {q[2]:+.1f} % ({len(signed)} trees)")
