"""Stem edge readings against the truth, in px: grey against colour (device/measure/refine.py).

Reads the pickles of capture.py. A tree counts when its stem depth is within 10 % of the truth (the width
reading is judged, not the depth). The truth's px width is its diameter at the graft union's depth.

    python docs/experiments/stem_edges/px_study.py runs/edgesc_tune9001.pkl runs/edgesc_random30.pkl
"""

from __future__ import annotations

import pickle
import sys
from types import SimpleNamespace

import numpy as np

from applepheno.device import pipeline


def main() -> int:
    for path in sys.argv[1:]:
        recs = [r for r in pickle.load(open(path, "rb")) if "colour" in r]
        for name, image in (("grey", "gray"), ("colour", "colour")):
            trunk, graft = [], []
            for r in recs:
                t = r["truth"]
                f, z = r["main_cam"].focal_px, t["tree"]["graft_center_mm"][2]
                ph = r["result"]["phenotypes"]
                d = ph["trunk_diameter"].get("depth_mm") or ph["ground_diameter"].get("depth_mm")
                if d is None or abs(d / z - 1) > 0.1:
                    continue
                vp = SimpleNamespace(main=r[image], camera=r["camera"])
                opts = r["opts"].__class__(**{**r["opts"].__dict__, "edge_colour": "both"})
                e = pipeline.read_stem_edges(vp, r["objects"], r["main_cam"], opts)
                if e.trunk_probe is not None:
                    trunk.append(np.nan if e.trunk_width_px is None
                                 else e.trunk_width_px / (t["trunk_diameter_mm"] * f / z) - 1)
                graft.append(np.nan if e.graft_width_px is None
                             else e.graft_width_px / (t["ground_diameter_mm"] * f / z) - 1)
            tr, gr = np.array(trunk), np.array(graft)
            print(f"{path}  {name:6s}  trunk read {np.isfinite(tr).sum()}/{len(tr)}, "
                  f"mean |error| {100 * np.nanmean(np.abs(tr)):.1f} %, median error {100 * np.nanmedian(tr):+.1f} %"
                  f"  |  union read {np.isfinite(gr).sum()}/{len(gr)}, "
                  f"mean |error| {100 * np.nanmean(np.abs(gr)):.1f} %, median error {100 * np.nanmedian(gr):+.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
