"""How precise one stem box's match is: each trunk and graft box's disparity against the truth's (the trunk
axis's depth at the box's row, less the radius: a match sees the near surface), in virtual px, about its
tree's median, and the spread of the trees' medians. A `measure` output folder and the pairs it measured:

    python docs/experiments/tree_top/box_disparity_noise.py runs/s9605/o_portrait/landscape \
        runs/landscape_9605/pairs/portrait
"""

import json
import sys
from pathlib import Path

import numpy as np

BASELINE_MM = 12.0  # Realme GT Neo2


def main(out: Path, pairs: Path) -> None:
    residuals, offsets = [], []
    for f in sorted((out / "results_trees").glob("*.json")):
        d = json.loads(f.read_text())
        t = json.loads((pairs / f.stem / "truth.json").read_text())
        main_cam, focal_v = t["camera"]["main"], d["virtual_camera"]["focal_px"]
        graft, axis = np.array(t["tree"]["graft_center_mm"]), np.array(t["tree"]["trunk_axis_main"])
        s = np.linspace(-3000, 3000, 6001)  # mm along the trunk axis from the graft
        rows = main_cam["cy_px"] + main_cam["focal_px"] * (graft[1] + s * axis[1]) / (graft[2] + s * axis[2])
        got, true = [], []
        for det in d["detections"]:
            if det.get("class") not in ("trunk", "graft") or not det.get("depth_mm"):
                continue
            y = (det["box_main_px"][1] + det["box_main_px"][3]) / 2
            radius = t["trunk_diameter_mm" if det["class"] == "trunk" else "ground_diameter_mm"] / 2
            got.append(det["depth_mm"])
            true.append(graft[2] + s[np.argmin(np.abs(rows - y))] * axis[2] - radius)
        if len(got) < 3:
            continue
        dp = focal_v * BASELINE_MM / np.array(got) - focal_v * BASELINE_MM / np.array(true)
        residuals.extend(dp - np.median(dp))
        offsets.append(np.median(dp))
    r, o = np.array(residuals), np.array(offsets)
    mad = lambda a: 1.4826 * np.median(np.abs(a - np.median(a)))  # noqa: E731
    print(f"one box's disparity about its tree's median: sd {mad(r):.3f} px ({r.size} boxes)")
    print(f"the trees' median disparity against the truth: median {np.median(o):+.3f} px, sd {mad(o):.3f} px "
          f"({o.size} trees)")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
