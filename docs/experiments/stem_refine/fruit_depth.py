"""Fruit matched one by one between twins (true boxes): depth and size against each other and against the
truth, for the still scenes (still.sh), the usual landscape twin and a second portrait photo. From the
repository root: python docs/experiments/stem_refine/fruit_depth.py"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from fruit_twins import matched_fruit  # noqa: E402

PAIRS = Path("runs/landscape_9605/pairs")
RUNS = (("o_still-portrait", "still-portrait", "o_still-left", "still-left"),
        ("o_portrait", "portrait", "o_landscape-left", "landscape-left"),
        ("o_portrait", "portrait", "o_portrait-again", "portrait-again"))


def load(run: str, hold: str) -> dict:
    """(tree, simulator fruit id) -> (size mm, depth mm, the truth's near-surface depth mm, true size mm)."""
    out = {}
    for key, (r, f) in matched_fruit(Path("runs/s9605") / run / "landscape" / "results_fruits.csv",
                                     PAIRS / hold).items():
        size = f["horizontal_diameter_mm"]
        out[key] = (float(r["horizontal_mm"]), float(r["depth_mm"]), f["center_mm"][2] - size / 2, size)
    return out


def med(values) -> float:
    return float(np.median(list(values))) * 100


for a, pa, b, pb in RUNS:
    P, L = load(a, pa), load(b, pb)
    k = [x for x in sorted(set(P) & set(L)) if int(x[0][-4:]) <= 10]
    print(f"{pb} vs {pa}: {len(k)} fruit (trees 1-10); "
          f"depth L/P median abs {med(abs(L[x][1] / P[x][1] - 1) for x in k):.2f} %, "
          f"size L/P {med(abs(L[x][0] / P[x][0] - 1) for x in k):.2f} %; depth error against the truth: "
          f"{med(abs(P[x][1] / P[x][2] - 1) for x in k):.2f} / {med(abs(L[x][1] / L[x][2] - 1) for x in k):.2f} %; "
          f"size error: {med(abs(P[x][0] / P[x][3] - 1) for x in k):.2f} / "
          f"{med(abs(L[x][0] / L[x][3] - 1) for x in k):.2f} %")
