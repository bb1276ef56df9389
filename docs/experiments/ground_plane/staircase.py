"""The dense map's ground below a tree against the true ground plane, and the pitch from the map and from the pixels.

For each pair, the map, the virtual images and the base row the pipeline used are captured from a normal run.
Printed: the median residual (map - true plane) in 40-row bands below the base (SGBM's staircase), then the
pitch from the map's trimmed plane, from that plane refined on the pixels, and the truth (capture's gravity).

    python docs/experiments/ground_plane/staircase.py runs/exif_tune/pairs tree_0001 tree_0007 tree_0022
"""

import argparse
import json
from pathlib import Path

import numpy as np

from applepheno.device import pipeline as pl
from applepheno.device.detect.detector import load_detector
from applepheno.device.measure import ground_contact as gc
from applepheno.device.measure.posture import pitch_roll_deg
from applepheno.device.stereo.plane_refine import refine_plane

p = argparse.ArgumentParser()
p.add_argument("pairs", type=Path)
p.add_argument("trees", nargs="+")
a = p.parse_args()

seen: dict = {}
set_tree_base, posture_from_ground = pl.set_tree_base, pl.posture_from_ground


def spy_base(objects, dense, vp, main_cam, offset_px=0.0, **kw):
    seen.update(dense=dense, vp=vp, offset=offset_px)
    return set_tree_base(objects, dense, vp, main_cam, offset_px, **kw)


def spy_posture(dense, base_y_px, stem_x_px, stem_band_px, *args, **kw):
    seen.update(base=base_y_px, stem_x=stem_x_px, band=stem_band_px)
    return posture_from_ground(dense, base_y_px, stem_x_px, stem_band_px, *args, **kw)


pl.set_tree_base, pl.posture_from_ground = spy_base, spy_posture
det = load_detector("models/yolov5s-apple.yaml", backend="onnxruntime")


def pitch_of(plane, cam, offset):
    x, y, c = plane
    v = np.array([x, y, (x * cam.cx_px + y * cam.cy_px + c - offset) / cam.focal_px])
    return pitch_roll_deg(v / np.linalg.norm(v))[0]


for tree in a.trees:
    pl.run_pair(a.pairs / tree, det)
    dense, vp, cam = seen["dense"], seen["vp"], seen["vp"].camera.intrinsics
    truth = json.loads((a.pairs / tree / "truth.json").read_text())["camera"]
    down, h_mm = np.array(truth["gravity_down_main"]), truth["height_mm"]
    rows, cols = dense.disparity_px.shape
    ys = dense.origin_px[1] + dense.step * np.arange(rows)[:, None] + np.zeros((1, cols))
    xs = dense.origin_px[0] + dense.step * np.arange(cols)[None, :] + np.zeros((rows, 1))
    true_d = vp.camera.baseline_length_mm / h_mm * (down[0] * (xs - cam.cx_px) + down[1] * (ys - cam.cy_px)
                                                    + down[2] * cam.focal_px) + seen["offset"]
    res = dense.disparity_px - true_d
    ground = np.isfinite(res) & (np.abs(xs - seen["stem_x"]) > seen["band"])
    bands = []
    for lo in range(int(seen["base"]), int(ys.max()) + 1, 40):
        m = ground & (ys >= lo) & (ys < lo + 40)
        if m.sum() > 50:
            bands.append(f"{lo}: {np.median(res[m]):+.2f}")
    print(f"{tree}: map - true plane below the base, 40-row bands (virtual px): " + ", ".join(bands))
    kept: list = []
    plane, _, _ = gc._trimmed_plane(dense, (dense.origin_px[0], seen["base"], 1e9, 1e9),
                                    (seen["stem_x"] - seen["band"], seen["stem_x"] + seen["band"]), kept)
    refined = refine_plane(vp.main, vp.ultrawide, vp.camera.baseline_dir, plane, *kept)
    print(f"    pitch: truth {np.degrees(np.arcsin(-down[2])):.2f}, map {pitch_of(plane, cam, seen['offset']):.2f}, "
          f"pixels {pitch_of(refined.plane, cam, seen['offset']) if refined.plane else float('nan'):.2f} "
          f"(NCC {refined.ncc:.3f})")
