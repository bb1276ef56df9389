"""Each trunk box of a run matched again under other templates, and its disparity error against the truth: the
disparity of the trunk's axis at the box's middle row (sim truth.json: trunk_base_mm, trunk_axis_main). The
near surface the match sees is a trunk radius nearer, 0.02-0.04 px at these depths, left in.

    python docs/experiments/part_precision/trunk_parts.py PAIRS OUT/variant

Prints, per template: boxes, the share matched (ok), and the median, median |error| and share over 0.5 px of
the disparity error (virtual px). The templates: the shipped one (the centre half of the box's width, its
whole height), the box stretched to twice its height or to at least 64 / 96 / 128 px, the centre 0.3 / 0.7 /
1.0 of the width, the template blurred like the upsampled ultra-wide, and a 1 px prefilter."""
import json
import sys
from pathlib import Path

import numpy as np

from applepheno.device import pipeline as P
from applepheno.device.stereo.matching import CLASS_OPTIONS, disparity_range_px, match_box


def axis_depth_mm(truth: dict, row_px: float) -> float:
    """Depth of the point on the trunk's axis that the main camera sees at this row."""
    t, cam = truth["tree"], truth["camera"]["main"]
    base, axis = np.array(t["trunk_base_mm"]), np.array(t["trunk_axis_main"])
    k = (row_px - cam["cy_px"]) / cam["focal_px"]
    s = (k * base[2] - base[1]) / (axis[1] - k * axis[2])
    return float((base + s * axis)[2])


def same(b, h):
    return b


def taller(b, h):
    return b[0], b[1] - 0.5 * h, b[2], b[3] + 0.5 * h


def at_least(length_px):
    """The box stretched about its middle to at least this height (the baseline is vertical)."""
    def stretch(b, h):
        grow = max(0.0, length_px - h) / 2
        return b[0], b[1] - grow, b[2], b[3] + grow
    return stretch


TEMPLATES = {
    "shipped": (same, {}),
    "2x height": (taller, {}),
    "at least 64": (at_least(64), {}),
    "at least 96": (at_least(96), {}),
    "at least 128": (at_least(128), {}),
    "width 0.3": (same, {"center_frac": (0.3, 1.0)}),
    "width 0.7": (same, {"center_frac": (0.7, 1.0)}),
    "width 1.0": (same, {"center_frac": (1.0, 1.0)}),
    "blurred": (same, {"upsample": True}),
    "prefilter 1 px": (same, {"smooth_sigma_px": 1.0}),
}

pairs_dir, run_dir = Path(sys.argv[1]), Path(sys.argv[2])
opts = P.PipelineOptions()
errors = {k: [] for k in TEMPLATES}
for f in sorted(run_dir.glob("results_trees/*.json")):
    j = json.loads(f.read_text())
    truth = json.loads((pairs_dir / f.stem / "truth.json").read_text())
    pair = P.read_pair(pairs_dir / f.stem)
    rotation, distortion, _ = P._rectification(pair, opts)
    main_img, uw_img, main_dec, uw_dec, uw_virtual = P.decode_pair(pair, opts, rotation, distortion)
    vp = P._virtual_pair(pair, main_img, uw_img, main_dec, uw_dec, rotation, distortion, opts, uw_virtual)
    cam = vp.camera
    d_min, d_max = disparity_range_px(cam.focal_px, cam.baseline_length_mm, opts.depth_min_mm, opts.depth_max_mm)
    for det in j["detections"]:
        if det["class"] != "trunk":
            continue
        bm = det["box_main_px"]
        (x1, y1), (x2, y2) = cam.from_main_px(np.array([[bm[0], bm[1]], [bm[2], bm[3]]]))
        true_px = cam.focal_px * cam.baseline_length_mm / axis_depth_mm(truth, (bm[1] + bm[3]) / 2)
        for name, (shape, extra) in TEMPLATES.items():
            o = {**CLASS_OPTIONS["trunk"], **extra}
            if o.pop("upsample", False):
                o["target_upsample"] = cam.ultrawide_scale
            m = match_box(vp.main, vp.ultrawide, shape((x1, y1, x2, y2), y2 - y1), baseline_dir=cam.baseline_dir,
                          min_disp_px=d_min, max_disp_px=d_max, **o)
            errors[name].append(m.disparity_px - true_px if m.ok else np.nan)
    print(f.stem, end=" ", flush=True, file=sys.stderr)
print(file=sys.stderr)
print(f"{pairs_dir}: trunk boxes of {run_dir}")
for name, e in errors.items():
    e = np.array(e)
    ok = ~np.isnan(e)
    print(f"  {name:15s} boxes {len(e)}  ok {ok.mean():.2f}  median {np.nanmedian(e):+.3f}  "
          f"median |error| {np.nanmedian(np.abs(e)):.3f}  over 0.5 px {(np.abs(e[ok]) > 0.5).mean():.2f}")
