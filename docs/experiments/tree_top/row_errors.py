"""Where the height's two ends landed, against the simulator's truth: the top row (the found top against the
true whole-tree box's top) and the base row (against the true trunk base, projected), each in % of the true
span between them, and the height's own error. Portrait pairs only (the truth's px are the stored photo's).

    python docs/experiments/tree_top/row_errors.py runs/ab/defaults runs/tune9001

The first argument is a `measure` output folder (one holding results_trees/), the second the pairs it measured.
"""

import json
import sys
from pathlib import Path

import numpy as np


def row_errors(out: Path, pairs: Path) -> dict[str, np.ndarray]:
    tops, bases, heights = [], [], []
    for f in sorted((out / "results_trees").glob("*.json")):
        height = json.loads(f.read_text())["phenotypes"]["tree_height"]
        if height.get("value_mm") is None or "top" not in height:
            continue
        truth = json.loads((pairs / f.stem / "truth.json").read_text())
        main, base_mm = truth["camera"]["main"], np.array(truth["tree"]["trunk_base_mm"])
        true_top = truth["tree"]["box_px"][1]
        true_base = main["cy_px"] + main["focal_px"] * base_mm[1] / base_mm[2]
        span = true_base - true_top
        tops.append(100 * (height["top"]["box_top_px"] + height["top"].get("trimmed_px", 0.0) - true_top) / span)
        if "base" in height:
            bases.append(100 * (height["base"]["box_bottom_px"] + height["base"].get("moved_px", 0.0) - true_base)
                         / span)
        heights.append(100 * (height["value_mm"] / truth["tree_height_mm"] - 1))
    return {"top row (+: low, shortens)": np.array(tops), "base row (+: low, lengthens)": np.array(bases),
            "height": np.array(heights)}


if __name__ == "__main__":
    for name, e in row_errors(Path(sys.argv[1]), Path(sys.argv[2])).items():
        print(f"{name}: median {np.median(e):+.2f} %, mean {e.mean():+.2f}, sd {e.std():.2f} (n={e.size})")
