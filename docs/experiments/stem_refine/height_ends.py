"""Where a landscape twin's height differs from its portrait twin's: the top row, the base row (each as an
offset from the principal point, % of the tree's span in portrait) and the depth. An ab_options variant per
hold, PREFIX_HOLD/VARIANT, on `bench.landscape`'s pairs:

    python docs/experiments/stem_refine/height_ends.py runs/sr/T9605o defaults runs/landscape_9605/pairs
"""

import json
import sys
from pathlib import Path

import numpy as np


def ends(run: Path, pairs: Path, tree: str) -> tuple[float, float, float, float] | None:
    d = json.loads((run / "results_trees" / f"{tree}.json").read_text())
    h = d["phenotypes"]["tree_height"]
    if h.get("value_mm") is None or "top" not in h or "base" not in h:
        return None
    cy = json.loads((pairs / tree / "truth.json").read_text())["camera"]["main"]["cy_px"]
    top = h["top"]["box_top_px"] + h["top"].get("trimmed_px", 0.0)
    base = h["base"]["box_bottom_px"] + h["base"].get("moved_px", 0.0)
    return top - cy, base - cy, h["depth_mm"], h["value_mm"]


def main(prefix: str, variant: str, pairs_root: Path) -> None:
    trees = sorted(p.stem for p in (Path(f"{prefix}_portrait") / variant / "results_trees").glob("*.json"))
    for hold in ("landscape-left", "landscape-right"):
        rows = []
        for t in trees:
            p = ends(Path(f"{prefix}_portrait") / variant, pairs_root / "portrait", t)
            q = ends(Path(f"{prefix}_{hold}") / variant, pairs_root / hold, t)
            if p and q:
                span = p[1] - p[0]
                rows.append((100 * (q[0] - p[0]) / span, 100 * (q[1] - p[1]) / span, 100 * (q[2] / p[2] - 1),
                             100 * (q[3] / p[3] - 1)))
        r = np.array(rows)
        med = np.median(np.abs(r), axis=0)
        print(f"{hold}, {len(r)} trees, median abs (mean) %: top row {med[0]:.2f} ({r[:, 0].mean():+.2f}), "
              f"base row {med[1]:.2f} ({r[:, 1].mean():+.2f}), depth {med[2]:.2f} ({r[:, 2].mean():+.2f}), "
              f"height {med[3]:.2f} ({r[:, 3].mean():+.2f})")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], Path(sys.argv[3]))
