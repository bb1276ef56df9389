"""Per run and variant of a tune.sh OUT: the stem depth's median / mean |error| %, stems over 10 % off, and the
mean |error| % of the matched parts it rests on.

    python docs/experiments/match_blur/stem_depth.py OUT"""
import json
import re
import sys
from pathlib import Path

import numpy as np

SETS = {"tune_random30": "runs/tune_random30", "tune_r9202": "runs/tune_r9202", "tune_r9203": "runs/tune_r9203",
        "tune_r9211": "runs/tune_r9211", "tune9001_16": "runs/tune9001_16", "tune9001": "runs/tune9001",
        "landscape_tune64_pairs_pairs_portrait": "runs/landscape_tune64/pairs/pairs/portrait",
        "landscape_tune64_pairs_pairs_landscape_left": "runs/landscape_tune64/pairs/pairs/landscape-left",
        "landscape_tune64_pairs_pairs_landscape_right": "runs/landscape_tune64/pairs/pairs/landscape-right"}
for run in sorted(p for p in Path(sys.argv[1]).iterdir() if p.is_dir()):
    names = [k for k in SETS if run.name.startswith(k + "_")]
    if not names:
        continue
    pairs = SETS[max(names, key=len)]
    cells = []
    for var in sorted(p for p in run.iterdir() if p.is_dir()):
        stems, parts = [], []
        for f in sorted((var / "results_trees").glob("*.json")):
            j = json.loads(f.read_text())
            truth_mm = json.loads(Path(pairs, f.stem, "truth.json").read_text())["tree"]["graft_center_mm"][2]
            trunk = (j.get("phenotypes") or {}).get("trunk_diameter") or {}
            if trunk.get("depth_mm") is None:
                continue
            stems.append(abs(trunk["depth_mm"] / truth_mm - 1))
            for i in re.findall(r"#(\d+)", trunk.get("depth_source") or ""):
                d = j["detections"][int(i)]
                if d.get("depth_mm"):
                    parts.append(abs(d["depth_mm"] / truth_mm - 1))
        e = np.array(stems)
        cells.append(f"{var.name}: {100 * np.median(e):.2f}/{100 * e.mean():.2f} >10:{(e > 0.1).sum()} "
                     f"parts {100 * np.mean(parts):.2f}")
    print(run.name[:40].ljust(40), " | ".join(cells))
