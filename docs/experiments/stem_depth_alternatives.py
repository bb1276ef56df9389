"""Other stem depths than the median of all matched stem parts, scored offline from ab_options outputs:
the median of the lowest k parts, the dense map's stem depth (stem_check), and their mean with the median.

    python docs/experiments/stem_depth_alternatives.py runs/profile/base

RUNS: a folder of ab_options outputs named as docs/experiments/trunk_confirm/tune.sh names them, each with a
`def` variant; the pairs are found under runs/ from those names. Error: against the truth's graft depth."""
import json
import re
import sys
from pathlib import Path

import numpy as np


def pairs_of(run: str) -> Path:
    name = run.replace("__backend_ncnn_", "").replace("__true_boxes_", "")
    name = name.replace("landscape_tune64_pairs_pairs_", "landscape_tune64/pairs/pairs/")
    return Path("runs") / name.replace("landscape_left", "landscape-left").replace("landscape_right", "landscape-right")


def look(run: str) -> str:
    return "random" if ("r92" in run or "random" in run) else ("landscape" if "landscape" in run else "default")


errors: dict[tuple[str, str], list[float]] = {}
for run_dir in sorted(Path(sys.argv[1]).iterdir()):
    trees = run_dir / "def" / "results_trees"
    if not trees.is_dir():
        continue
    for f in sorted(trees.glob("*.json")):
        j = json.loads(f.read_text())
        truth = json.loads((pairs_of(run_dir.name) / f.stem / "truth.json").read_text())["tree"]["graft_center_mm"][2]
        src = (j["phenotypes"]["trunk_diameter"].get("depth_source") or "")
        check = j.get("stem_check") or {}
        if not src.startswith("stem median") or "dense_depth_mm" not in check:
            continue  # compare on the trees that have all the readings
        parts = [j["detections"][int(i)] for i in re.findall(r"#(\d+)", src)]
        parts = sorted((p for p in parts if p["depth_mm"]), key=lambda p: -p["box_main_px"][3])
        median = float(np.median([p["depth_mm"] for p in parts]))
        dense = check["dense_depth_mm"]
        candidates = {"median of all (shipped)": median, "dense map": dense, "mean of the two": (median + dense) / 2}
        for k in (1, 2, 3, 5):
            candidates[f"median of the lowest {k}"] = float(np.median([p["depth_mm"] for p in parts[:k]]))
        for name, value in candidates.items():
            errors.setdefault((look(run_dir.name), name), []).append(abs(value / truth - 1))
for (lk, name), v in sorted(errors.items()):
    v = np.array(v)
    over = int((v > 0.10).sum())
    print(f"{lk:9s} {name:24s} n {len(v):3d}: median |error| {100 * np.median(v):5.2f} %, over 10 %: {over}")
