"""The tree's depth against the truth and against its portrait twin, per variant of an ab_options run made
once per hold (OUT_portrait, OUT_landscape-left, OUT_landscape-right) on `bench.landscape`'s pairs:

    python docs/experiments/stem_refine/depth_agreement.py runs/sr/t64_oracle runs/landscape_tune64/pairs
"""

import json
import sys
from pathlib import Path

import numpy as np

from applepheno.bench.landscape import AGREE_COLUMNS, agreement
from applepheno.device.measure import results as res

HOLDS = ("portrait", "landscape-left", "landscape-right")


def depth_errors(csv: Path, pairs: Path) -> np.ndarray:
    """Signed tree depth error, % of the graft's depth (the reference bench.landscape uses)."""
    out = []
    for r in res.read_csv(csv):
        if r.get("tree_depth_mm"):
            z = json.loads((pairs / r["tree"] / "truth.json").read_text())["tree"]["graft_center_mm"][2]
            out.append(100.0 * (float(r["tree_depth_mm"]) / z - 1.0))
    return np.array(out)


def main(prefix: str, pairs_root: Path) -> None:
    variants = sorted(p.name for p in Path(f"{prefix}_portrait").iterdir() if (p / "results.csv").is_file())
    cols = [c for c, _ in AGREE_COLUMNS]
    print("| variant | held | depth error: median abs / median signed % | " +
          " | ".join(label for _, label in AGREE_COLUMNS) + " |")
    print("|---" * (len(cols) + 3) + "|")
    for v in variants:
        for hold in HOLDS:
            csv = Path(f"{prefix}_{hold}") / v / "results.csv"
            e = depth_errors(csv, pairs_root / hold)
            cells = [""] * len(cols)
            if hold != "portrait":
                agree = agreement(Path(f"{prefix}_portrait") / v / "results.csv", csv)
                cells = [f"{m:.1f} / {b:+.1f} / {k} of {n}" for m, b, k, n in (agree[c] for c in cols)]
            print(f"| {v} | {hold} | {np.median(np.abs(e)):.2f} / {np.median(e):+.2f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1], Path(sys.argv[2]))
