"""Fruit of a portrait photo against the same fruit in its twins (true boxes only: each measured fruit is
matched to the simulator's fruit by its box). Per tree, the mean over all fruit measured in each photo
against the mean over the fruit measured in both:

    python docs/experiments/stem_refine/fruit_twins.py runs/s9605/o landscape runs/landscape_9605/pairs
"""

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from applepheno.device.measure import results as res

TWINS = ("portrait-again", "landscape-left", "landscape-right")


def matched_fruit(csv: Path, pairs: Path) -> dict[tuple[str, int], tuple[dict, dict]]:
    """(tree, simulator fruit id) -> (the CSV row, the truth's fruit), for fruit flagged measured whose box
    is the simulator's own to 2 px (true boxes)."""
    out, truth = {}, {}
    for r in res.read_csv(csv):
        if r["flag"] != "measured" or not r.get("horizontal_mm"):
            continue
        t = r["tree"]
        if t not in truth:
            truth[t] = [f for f in json.loads((pairs / t / "truth.json").read_text())["fruits"] if f.get("box")]
        box = np.array([float(r[k]) for k in ("x1", "y1", "x2", "y2")])
        best = min(truth[t], key=lambda f: np.abs(np.array(f["box"]) - box).max())
        if np.abs(np.array(best["box"]) - box).max() < 2.0:
            out[(t, best["id"])] = (r, best)
    return out


def fruit_by_id(csv: Path, pairs: Path) -> dict[str, dict[int, float]]:
    """tree -> {simulator fruit id: measured horizontal diameter}."""
    out: dict[str, dict[int, float]] = defaultdict(dict)
    for (t, i), (r, _) in matched_fruit(csv, pairs).items():
        out[t][i] = float(r["horizontal_mm"])
    return out


def main(prefix: str, variant: str, pairs_root: Path) -> None:
    portrait = fruit_by_id(Path(f"{prefix}_portrait") / variant / "results_fruits.csv", pairs_root / "portrait")
    print("| twin | fruit in both / only portrait / only twin | one fruit, median abs L/P - 1 | "
          "tree mean over all its fruit: median abs, within 1 % | over the fruit in both: median abs, within 1 % |")
    print("|---|---|---|---|---|")
    for twin in TWINS:
        csv = Path(f"{prefix}_{twin}") / variant / "results_fruits.csv"
        if not csv.is_file():
            continue
        other = fruit_by_id(csv, pairs_root / twin)
        one, all_mean, common_mean, n = [], [], [], [0, 0, 0]
        for t, fp in portrait.items():
            fo = other.get(t, {})
            both = sorted(set(fp) & set(fo))
            n[0] += len(both)
            n[1] += len(set(fp) - set(fo))
            n[2] += len(set(fo) - set(fp))
            one += [abs(fo[i] / fp[i] - 1) * 100 for i in both]
            if fp and fo:
                all_mean.append(abs(np.mean(list(fo.values())) / np.mean(list(fp.values())) - 1) * 100)
            if both:
                common_mean.append(abs(np.mean([fo[i] for i in both]) / np.mean([fp[i] for i in both]) - 1) * 100)
        print(f"| {twin} | {n[0]} / {n[1]} / {n[2]} | {np.median(one):.1f} % | {np.median(all_mean):.1f} %, "
              f"{sum(x <= 1 for x in all_mean)} of {len(all_mean)} | {np.median(common_mean):.1f} %, "
              f"{sum(x <= 1 for x in common_mean)} of {len(common_mean)} |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], Path(sys.argv[3]))
