"""Where the edge and bark readings of the stem's foot agree (foot_scan.py), how near the truth is their mean?

    python docs/experiments/stem_foot/agree.py TOL_MM OUT/variant PAIRS [...]"""
import json
import re
import sys
from pathlib import Path

import cv2
import numpy as np
from foot_scan import foot_core, foot_edges

tol = float(sys.argv[1])
n, agree = 0, []
for out, pairs in zip(sys.argv[2::2], sys.argv[3::2]):
    for f in sorted(Path(out, "results_trees").glob("*.json")):
        j = json.loads(f.read_text())
        truth = json.loads(Path(pairs, f.stem, "truth.json").read_text())
        tree, cam = truth["tree"], truth["camera"]["main"]
        trunk = (j.get("phenotypes") or {}).get("trunk_diameter") or {}
        ids = [int(i) for i in re.findall(r"#(\d+)", trunk.get("depth_source") or "")]
        if not ids or trunk.get("depth_mm") is None:
            continue
        vc = j["virtual_camera"]
        scale = (eval(vc) if isinstance(vc, str) else vc)["main_scale"]  # noqa: S307 - our own JSON
        img = cv2.resize(cv2.imread(str(Path(pairs, f.stem, "main.jpg"))), None, fx=scale, fy=scale,
                         interpolation=cv2.INTER_AREA)
        parts = np.array([j["detections"][i]["box_main_px"] for i in ids], float) * scale
        px_per_mm = cam["focal_px"] * scale / trunk["depth_mm"]
        feet = [fn(img, parts, px_per_mm) for fn in (foot_edges, foot_core)]
        n += 1
        if None in feet:
            continue
        _, y_mm, z_mm = tree["trunk_base_mm"]
        true_row = cam["cy_px"] + cam["focal_px"] * y_mm / z_mm
        errs = [(ft / scale - true_row) * z_mm / cam["focal_px"] for ft in feet]
        if abs(errs[0] - errs[1]) < tol:
            agree.append(np.mean(errs))
e = np.array(agree)
print(f"{n} trees, the two readings within {tol:.0f} mm on {len(e)}; their mean within 50 mm of the true base on "
      f"{100 * np.mean(np.abs(e) < 50):.0f} %")
