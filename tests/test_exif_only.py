"""A phone without a profile: focals from EXIF's 35 mm equivalents, the focal ratio (VFSF) from the features.

The 35 mm equivalent is a whole number of millimetres, so the ultra-wide's pixel focal from it can be a few
per cent off (16 mm for the Realme's 15.7). Self-calibration fits a scale of the ultra-wide's focal with the
rotation: its x part crosses the (vertical) epipolar lines in proportion to x, which no rotation does.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from PIL import Image

from applepheno.bench.exif_only import TAG_EXIF_IFD, TAG_FOCAL_35, exif_only_copy, rewrite_exif
from applepheno.cli import main as cli_main
from applepheno.device.capture.camera2 import rotation_from_euler_deg
from applepheno.device.capture.pair import read_pair
from applepheno.device.detect.oracle import OracleDetector
from applepheno.device.geometry import Intrinsics
from applepheno.device.pipeline import PipelineOptions, run_pair
from applepheno.device.stereo import calibration as cal
from applepheno.device.stereo import rotation as relrot

BASELINE_MM = (0.0, 12.0, 0.0)
R_TRUE = rotation_from_euler_deg(0.2, -0.25, 0.15)


def _rotvec(r: np.ndarray) -> np.ndarray:
    w, _ = cv2.Rodrigues(np.asarray(r, float))
    return w.ravel()


def synthetic_correspondences(uw_focal_scale: float, n: int = 600, noise_px: float = 0.3,
                              seed: int = 0) -> relrot.Correspondences:
    """Matches of an orchard-like scene (2-30 m, a fifth of it far background) between a main camera and an
    ultra-wide whose focal is uw_focal_scale times the one the matches are expressed with."""
    rng = np.random.default_rng(seed)
    cam = Intrinsics(1200.0, 449.5, 599.5, 900, 1200)
    px = rng.uniform([20, 20], [880, 1180], size=(n, 2))
    depth_mm = np.where(rng.random(n) < 0.2, rng.uniform(5e4, 5e5, n), rng.uniform(2000, 30000, n))
    m = np.column_stack([(px - [cam.cx_px, cam.cy_px]) / cam.focal_px, np.ones(n)])
    x_uw = (m * depth_mm[:, None] - np.asarray(BASELINE_MM)) @ R_TRUE  # R^T (X - b), row-wise
    q_true = x_uw[:, :2] / x_uw[:, 2:3]
    # The pixel the ultra-wide saw, read back with the wrong focal: f_true q_true = f_given q_used.
    q_used = q_true * uw_focal_scale + rng.normal(0, noise_px / cam.focal_px, (n, 2))
    m[:, :2] += rng.normal(0, noise_px / cam.focal_px, (n, 2))
    v = np.column_stack([q_used, np.ones(n)])
    return relrot.Correspondences(m, v, m[:, :2] * cam.focal_px, q_used * cam.focal_px, cam, np.eye(3),
                                  np.asarray(BASELINE_MM) / 12.0, (n, n), "synthetic", 12.0, None, q_used)


@pytest.mark.parametrize("scale", [1.02, 0.98, 1.05])
def test_focal_ratio_recovered_with_the_rotation(scale):
    corr = synthetic_correspondences(scale)
    est = relrot.estimate_from_correspondences(corr, fit_focal=True)
    assert est.ok, est.reason
    assert est.focal_estimated
    assert abs(est.uw_focal_scale / scale - 1) < 0.002, est.summary()
    # The sigma it reports is of the right size: the error within 4 sigma, and the sigma itself small.
    assert abs(est.uw_focal_scale - scale) < 4 * est.uw_focal_scale_sigma + 2e-4
    assert est.uw_focal_scale_sigma < 0.002
    # The two well-observed angles come back too (the weak one, x, is weak by construction).
    err = np.degrees(_rotvec(est.R_main_from_uw @ R_TRUE.T))
    assert abs(err[1]) < 0.01 and abs(err[2]) < 0.01, err
    assert est.n_inliers > 0.9 * len(corr)


def test_without_the_focal_parameter_the_ratio_stays_wrong():
    """The mutation: the same matches fitted by rotation alone cannot absorb a 2 % focal error."""
    corr = synthetic_correspondences(1.02)
    fitted = relrot.estimate_from_correspondences(corr, fit_focal=True)
    plain = relrot.estimate_from_correspondences(corr, fit_focal=False)
    assert not plain.focal_estimated and plain.uw_focal_scale == 1.0
    assert abs(plain.uw_focal_scale / 1.02 - 1) > 0.002  # what the test above asserts, failed
    # and it shows: far fewer matches fit, or those that do fit worse
    assert plain.n_inliers < 0.8 * fitted.n_inliers or plain.rms_px > 2 * fitted.rms_px, plain.summary()


# --- end to end on a simulator pair ------------------------------------------------------------------------

UNIT = 9502  # one phone unit: its module rotation and distortion, shared by the pair and the far scene


@pytest.fixture(scope="module")
def sim_pair(tmp_path_factory):
    out = tmp_path_factory.mktemp("exif_only")
    rc = cli_main(["sim", "pairs", "--trees", "1", "--seed", "9502", "--out", str(out / "sim"), "--scale", "0.5",
                   "--unit-seed", str(UNIT), "--workers", "1"])
    assert rc == 0
    return out / "sim" / "tree_0001"


def _vfsf_true(folder) -> float:
    cam = json.loads((folder / "truth.json").read_text())["camera"]
    return cam["main"]["focal_px"] / cam["ultrawide"]["focal_px"]


def test_rewrite_exif_keeps_the_pixels(sim_pair, tmp_path):
    dst = tmp_path / "main.jpg"
    rewrite_exif(sim_pair / "main.jpg", dst, make="Acme", model="Phone X1", focal_35mm=27)
    a, b = Image.open(sim_pair / "main.jpg"), Image.open(dst)
    assert np.array_equal(np.asarray(a), np.asarray(b))
    ea, eb = a.getexif(), b.getexif()
    assert (eb[0x010F], eb[0x0110]) == ("Acme", "Phone X1") and ea[0x010F] == "realme"
    assert eb.get_ifd(TAG_EXIF_IFD)[TAG_FOCAL_35] == 27 != ea.get_ifd(TAG_EXIF_IFD)[TAG_FOCAL_35]
    # the rest of the sub-IFD (FocalLength) is kept
    assert eb.get_ifd(TAG_EXIF_IFD)[0x920A] == ea.get_ifd(TAG_EXIF_IFD)[0x920A]


@pytest.mark.parametrize("uw_35mm_delta", [0, 1])
def test_unknown_phone_is_measured_with_the_focal_ratio_from_features(sim_pair, tmp_path, uw_35mm_delta):
    """Per pair: the focal ratio within 0.2 %, with the 35 mm value as written (16 for 15.7) or 1 mm longer."""
    hidden = tmp_path / "hidden"
    exif_only_copy(sim_pair, hidden, uw_35mm_delta=uw_35mm_delta)
    assert not (hidden / "capture.json").exists()
    vfsf_true = _vfsf_true(sim_pair)
    pair = read_pair(hidden, baseline_mm=12.0)
    assert pair.source == "exif-only" and pair.phone is None
    assert abs(pair.vfsf / vfsf_true - 1) > 0.01  # the 35 mm rounding: 1.9 % off (8 % with +1 mm)

    result = run_pair(hidden, OracleDetector(sim_pair / "truth.json"), PipelineOptions(self_calibrate=True),
                      baseline_mm=12.0)
    assert abs(result.virtual["vfsf"] / vfsf_true - 1) < 0.002, result.virtual
    assert "vfsf estimated from features" in result.virtual["vfsf_source"]
    assert any(f.startswith("vfsf estimated from features") for f in result.flags)
    assert not any("every match rejected" in f for f in result.flags), result.flags
    # (How close the sizes come is up to the per-pair weak angle, as with a profile: bench/exif_only.py.)
    for key in ("trunk_diameter", "ground_diameter", "tree_height"):
        assert getattr(result.phenotypes, key).value_mm is not None, key


def test_one_far_scene_calibrates_an_unknown_phone(sim_pair, tmp_path):
    """The far scene pins the focal ratio (and the weak angle): the unknown phone then measures what the same
    phone measures with its profile and the same kind of calibration."""
    far = tmp_path / "far"
    assert cli_main(["sim", "calibration-scene", "--unit-seed", str(UNIT), "--seed", "9502", "--scale", "0.5",
                     "--out", str(far)]) == 0
    exif_only_copy(far, tmp_path / "far_hidden")
    assert cli_main(["calibrate", str(tmp_path / "far_hidden"), "--baseline-mm", "12",
                     "--out", str(tmp_path / "calib_hidden.yaml")]) == 0
    assert cli_main(["calibrate", str(far), "--out", str(tmp_path / "calib.yaml")]) == 0
    hidden_cal = cal.load_calibration(tmp_path / "calib_hidden.yaml")
    profiled_cal = cal.load_calibration(tmp_path / "calib.yaml")
    assert hidden_cal.focal_estimated and not profiled_cal.focal_estimated
    exif_vfsf = read_pair(tmp_path / "far_hidden", baseline_mm=12.0).vfsf
    assert abs(exif_vfsf / hidden_cal.uw_focal_scale / _vfsf_true(far) - 1) < 0.001
    assert hidden_cal.uw_focal_scale_sigma < 0.001

    exif_only_copy(sim_pair, tmp_path / "hidden")
    detector = OracleDetector(sim_pair / "truth.json")
    hidden = run_pair(tmp_path / "hidden", detector, PipelineOptions(calibration=hidden_cal, self_calibrate=True),
                      baseline_mm=12.0)
    assert abs(hidden.virtual["vfsf"] / _vfsf_true(sim_pair) - 1) < 0.002, hidden.virtual
    assert hidden.virtual["vfsf_source"].startswith("vfsf from the calibration")
    profiled = run_pair(sim_pair, detector, PipelineOptions(use_capture=False, calibration=profiled_cal,
                                                            self_calibrate=True))
    assert profiled.pair.phone == "realme-gt-neo2" and "vfsf_source" not in profiled.virtual
    for key in ("trunk_diameter", "ground_diameter", "tree_height"):
        a, b = getattr(hidden.phenotypes, key).value_mm, getattr(profiled.phenotypes, key).value_mm
        assert a is not None and b is not None, key
        assert abs(a / b - 1) < 0.03, (key, a, b)
