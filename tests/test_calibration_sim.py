"""Per-pair self-calibration on one simulator pair: misaligned ultra-wide, lens distortion, leaf motion, noise.

No capture.json: the rotation (all three angles) and the ultra-wide's distortion come from the photos alone,
and truth.json says what was rendered. The accuracy over many pairs is measured by
bench/calibration_accuracy.py; this checks one pair end to end, with the simulator's conventions.
"""

from __future__ import annotations

import json

import cv2
import numpy as np

from applepheno.cli import main as cli_main
from applepheno.device.capture.pair import load_images, read_pair
from applepheno.device.stereo import calibration as cal
from applepheno.device.stereo import rotation as relrot
from applepheno.device.stereo.virtual_focal import choose_jpeg_reduction


def test_self_calibration_on_a_misaligned_sim_pair(tmp_path):
    out = tmp_path / "sim"
    rc = cli_main(["sim", "pairs", "--phone", "xiaomi-10", "--trees", "1", "--seed", "11", "--out", str(out),
                   "--scale", "0.25", "--misalign-deg", "0.5", "--no-capture-json", "--workers", "1"])
    assert rc == 0
    folder = out / "tree_0001"
    truth = json.loads((folder / "truth.json").read_text())
    r_true = np.array(truth["camera"]["rotation_main_from_uw"])
    assert not (folder / "capture.json").exists()
    pair = read_pair(folder)
    assert pair.rotation_main_from_ultrawide is None and pair.ultrawide.distortion_opencv is None
    mi, ui = pair.main.intrinsics, pair.ultrawide.intrinsics
    reduce = choose_jpeg_reduction(mi.width_px, mi.width_px * relrot.feature_camera(mi, ui).focal_px / mi.focal_px)
    main_img, uw_img, main_dec, uw_dec = load_images(pair, main_reduce=reduce)

    est = cal.refine_per_pair(main_img, main_dec, uw_img, uw_dec, pair.baseline_mm, None)
    assert est.ok, est.reason
    assert est.weak_axis == "x" and not est.weak_fixed
    w, _ = cv2.Rodrigues(est.R_main_from_uw @ r_true.T)
    err = np.degrees(w.ravel())
    # The two well-observed angles: a few hundredths of a degree at quarter resolution (0.5 degree drawn).
    assert abs(err[1]) < 0.02 and abs(err[2]) < 0.05, err
    assert max(abs(a) for a in truth["camera"]["misalign_deg"]) > 0.1  # there was something to find
    # The weak one is reported as weak: its uncertainty is the largest by far.
    assert est.sigma_deg[0] > 3 * est.sigma_deg[1]
    # The distortion was rendered and is found (Android k1 of the upright ultra-wide).
    k1_true = truth["knobs"]["drawn"]["uw_distortion_android_upright"][0]
    assert est.uw_distortion_android is not None and abs(est.uw_distortion_android[0] - k1_true) < 0.01
