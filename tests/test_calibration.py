"""Calibration from features on synthetic views of real photos, calib.yaml, `applepheno calibrate`, posture.

Synthetic pairs are made from real orchard photographs (shared/data/apples): a far scene is a texture at
infinity, so the ultra-wide view is the main view turned by a known rotation (the homography K R K^-1) and
every angle, including the weakly observed one, must come back.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from applepheno.cli import main as cli_main
from applepheno.device.capture.camera2 import android_undistort_points, rotation_from_euler_deg
from applepheno.device.capture.profiles import load_profile
from applepheno.device.geometry import Intrinsics
from applepheno.device.measure import posture
from applepheno.device.stereo import calibration as cal
from applepheno.device.stereo import rotation as relrot
from applepheno.errors import UserError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
APPLES = sorted((SHARED / "data" / "apples" / "images").glob("*.jpg"))
MISALIGN_DEG = (0.3, -0.2, 0.15)  # R_main_from_uw as camera2 Euler angles (x pitch, y yaw, z roll)


def per_axis_error_deg(r_est: np.ndarray, r_true: np.ndarray) -> np.ndarray:
    """Rotation vector of R_est R_true^T, degrees: the error about each main-camera axis."""
    w, _ = cv2.Rodrigues(np.asarray(r_est) @ np.asarray(r_true).T)
    return np.degrees(w.ravel())


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    tiles = [cv2.imread(str(p)) for p in APPLES[:4]]
    return np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])  # 1280 x 1280 px of orchard


def view_at_infinity(texture: np.ndarray, cam: Intrinsics, r_main_from_cam: np.ndarray,
                     tex_focal_px: float = 800.0, kappa: tuple | None = None) -> np.ndarray:
    """What a camera sees of a texture on the sky at infinity (the plane z = 1 of the main camera).

    kappa: the camera's lens distortion (Android model: a distorted pixel's ray is undistort(xd, kappa)).
    """
    xs, ys = np.meshgrid(np.arange(cam.width_px, dtype=np.float64), np.arange(cam.height_px, dtype=np.float64))
    xy = np.stack([(xs - cam.cx_px) / cam.focal_px, (ys - cam.cy_px) / cam.focal_px], -1)
    if kappa is not None:
        xy = android_undistort_points(xy, kappa)
    rays = np.concatenate([xy, np.ones_like(xs)[..., None]], -1)
    world = rays @ np.asarray(r_main_from_cam).T
    th, tw = texture.shape[:2]
    mx = (tex_focal_px * world[..., 0] / world[..., 2] + (tw - 1) / 2).astype(np.float32)
    my = (tex_focal_px * world[..., 1] / world[..., 2] + (th - 1) / 2).astype(np.float32)
    return cv2.remap(texture, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT101)


def far_pair(texture: np.ndarray, r_main_from_uw: np.ndarray, kappa: tuple | None = None) -> tuple:
    main = Intrinsics(700.0, 299.5, 399.5, 600, 800)
    uw = Intrinsics(520.0, 309.5, 419.5, 620, 840)
    return (view_at_infinity(texture, main, np.eye(3)), main,
            view_at_infinity(texture, uw, r_main_from_uw, kappa=kappa), uw)


# --- relative rotation ---------------------------------------------------------------------------------

@pytest.mark.parametrize("baseline", [(0.0, 12.0, 0.0), (12.0, 0.0, 0.0)])
def test_known_rotation_homography_recovered(texture, baseline):
    r_true = rotation_from_euler_deg(*MISALIGN_DEG)
    main_img, main, uw_img, uw = far_pair(texture, r_true)
    est = relrot.estimate_rotation(main_img, main, uw_img, uw, baseline)
    assert est.ok, est.reason
    err = per_axis_error_deg(est.R_main_from_uw, r_true)
    weak = relrot.AXES.index(est.weak_axis)
    assert est.weak_axis == ("x" if baseline[1] else "y")
    strong = [e for i, e in enumerate(err) if i != weak]
    assert max(abs(e) for e in strong) < 0.01, err
    # The weak angle is reported with an uncertainty that is honestly larger than the others'.
    assert est.sigma_deg[weak] > 3 * max(s for i, s in enumerate(est.sigma_deg) if i != weak)
    assert est.n_inliers > 300 and est.rms_px < 0.5
    # Nothing is nearer than infinity: the inliers' parallax is ~0 (up to the weak angle's shift).
    assert abs(est.disparity_px[1]) < 1.0 + est.focal_px * math.radians(abs(err[weak]))


def test_far_scene_calibration_pins_all_three_angles(texture):
    r_true = rotation_from_euler_deg(*MISALIGN_DEG)
    main_img, main, uw_img, uw = far_pair(texture, r_true)
    capture = cal.CalibrationCapture(main_img, main, uw_img, uw, (0.0, 12.0, 0.0), name="sky")
    calib = cal.calibrate([capture], phone="test", estimate_offset=False)
    assert calib.captures[0]["far"] is True  # detected from the parallax, not told
    err = per_axis_error_deg(calib.rotation_main_from_uw, r_true)
    assert np.all(np.abs(err) < 0.01), err
    # With the offset (and the distortion) free as well, the weak angle, the offset and the distortion trade
    # off a little, but the disparity they leave a point at infinity (what depth sees) stays ~0 over the image.
    free = cal.calibrate([capture], phone="test")
    assert free.offset_estimated and free.uw_distortion_android is not None
    err_free = per_axis_error_deg(free.rotation_main_from_uw, r_true)
    assert np.all(np.abs(err_free[1:]) < 0.01), err_free
    xs, ys = np.meshgrid(np.linspace(0.1, 0.9, 9) * main.width_px, np.linspace(0.1, 0.9, 9) * main.height_px)
    m = np.stack([(xs.ravel() - main.cx_px) / main.focal_px, (ys.ravel() - main.cy_px) / main.focal_px,
                  np.ones(xs.size)], 1)
    q = m @ r_true  # the ultra-wide's view of each direction (R^T m), as the photo shows it: no distortion
    q = android_undistort_points(q[:, :2] / q[:, 2:], free.uw_distortion_android)
    v = np.column_stack([q, np.ones(len(q))]) @ free.rotation_main_from_uw.T
    disparity_px = (m[:, 1] - v[:, 1] / v[:, 2]) * free.focal_px - free.disparity_offset_px
    assert np.max(np.abs(disparity_px)) < 0.1, disparity_px


def test_unknown_ultrawide_distortion_is_estimated_with_the_rotation(texture):
    # Barrel distortion of the size the simulator draws: ~10 px at the corners of the main camera's view.
    kappa = (0.045, 0.007, 0.0, 0.0, 0.0)
    r_true = rotation_from_euler_deg(*MISALIGN_DEG)
    main_img, main, uw_img, uw = far_pair(texture, r_true, kappa)
    plain = relrot.estimate_rotation(main_img, main, uw_img, uw, (0.0, 12.0, 0.0))
    est = cal.refine_per_pair(main_img, main, uw_img, uw, (0.0, 12.0, 0.0), None)  # fits it: none is known
    assert est.ok and est.uw_distortion_android is not None
    assert est.uw_distortion_android[0] == pytest.approx(kappa[0], abs=0.005)
    err = per_axis_error_deg(est.R_main_from_uw, r_true)
    assert max(abs(err[1]), abs(err[2])) < 0.01, err
    # Ignoring it, the refinement turns the weak angle to absorb it and loses its inliers: refused, and said so.
    assert not plain.ok and "distortion" in plain.reason
    assert est.rms_px < 0.2
    # A far capture pins it in 2D: with the distortion given as the estimate says, the warp undoes it.
    calib = cal.calibrate([cal.CalibrationCapture(main_img, main, uw_img, uw, (0.0, 12.0, 0.0), name="sky")],
                          estimate_offset=False)
    assert calib.uw_distortion_opencv is not None
    assert np.all(np.abs(per_axis_error_deg(calib.rotation_main_from_uw, r_true)) < 0.01)
    again = relrot.estimate_rotation(main_img, main, uw_img, uw, (0.0, 12.0, 0.0), calib.rotation_main_from_uw,
                                  uw_distortion=calib.uw_distortion_opencv, fix_weak=True)
    assert again.ok and again.rms_px < 0.3 and np.all(np.abs(per_axis_error_deg(again.R_main_from_uw, r_true)) < 0.01)


def test_refine_per_pair_keeps_the_weak_angle_of_the_calibration(texture):
    r_true = rotation_from_euler_deg(*MISALIGN_DEG)
    main_img, main, uw_img, uw = far_pair(texture, r_true)
    # A calibration whose weak angle (x, pitch) is right but whose two others are off by 0.2 degree.
    r_calib = rotation_from_euler_deg(MISALIGN_DEG[0], MISALIGN_DEG[1] + 0.2, MISALIGN_DEG[2] - 0.2)
    calib = cal.Calibration("test", r_calib, (0.0, 0.0, 0.0), (0.004, 0.002, 0.002), "x", 0.0, math.nan, False,
                            520.0, (0.0, 12.0, 0.0), 1, 0.1)
    est = cal.refine_per_pair(main_img, main, uw_img, uw, (0.0, 12.0, 0.0), calib)
    assert est.ok and est.weak_fixed
    err = per_axis_error_deg(est.R_main_from_uw, r_true)
    assert np.all(np.abs(err) < 0.01), err
    assert est.sigma_deg[0] == 0.004  # the weak angle's uncertainty is the calibration's
    # The refinement turned about the well-observed axes only.
    w = per_axis_error_deg(est.R_main_from_uw, r_calib)
    assert abs(w @ relrot.weak_axis_vector((0.0, 12.0, 0.0))) < 1e-4  # second order of two 0.2 degree turns


def test_featureless_pairs_are_refused():
    cam = Intrinsics(600.0, 319.5, 239.5, 640, 480)
    grey = np.full((480, 640, 3), 128, np.uint8)
    est = relrot.estimate_rotation(grey, cam, grey, cam, (0.0, 12.0, 0.0))
    assert not est.ok and "too little texture" in est.reason
    # Blurred noise: a smooth surface (sky, a wall) with a little grain, the same in both photos.
    rng = np.random.default_rng(0)
    noise = cv2.GaussianBlur(rng.normal(128, 40, (480, 640)).astype(np.float32), (0, 0), 6)
    smooth = np.clip(noise, 0, 255).astype(np.uint8)
    est = relrot.estimate_rotation(smooth, cam, smooth, cam, (0.0, 12.0, 0.0))
    assert not est.ok and "too little texture" in est.reason
    assert est.n_inliers == 0


def test_mismatched_pairs_are_refused():
    cam = Intrinsics(600.0, 319.5, 319.5, 640, 640)
    refused = 0
    for a, b in zip(APPLES[10:16:2], APPLES[11:16:2]):
        est = relrot.estimate_rotation(cv2.imread(str(a)), cam, cv2.imread(str(b)), cam, (0.0, 12.0, 0.0))
        assert not est.ok
        assert est.reason.startswith(("mismatched pair", "too few feature matches")), est.reason
        assert "same scene" in est.reason
        refused += 1
    assert refused == 3


# --- calib.yaml ----------------------------------------------------------------------------------------

def _calibration() -> cal.Calibration:
    r = rotation_from_euler_deg(0.21, -0.13, 0.05)
    return cal.Calibration("xiaomi-10", r, (0.21, -0.13, 0.05), (0.01, 0.002, 0.003), "x", 0.35, 0.05, True,
                           1901.8, (0.0, 13.5, 0.0), 2, 0.31, ({"name": "a", "used": True},), "2026-12-14T00:00:00Z")


def test_calibration_round_trip(tmp_path):
    calib = _calibration()
    path = cal.save_calibration(calib, tmp_path / "calib.yaml")
    back = cal.load_calibration(path)
    assert back.phone == "xiaomi-10" and back.source == str(path)
    assert relrot.rotation_angle_deg(back.rotation_main_from_uw.T @ calib.rotation_main_from_uw) < 1e-6
    assert back.disparity_offset_px == pytest.approx(0.35) and back.focal_px == pytest.approx(1901.8)
    assert back.disparity_offset_at(950.9) == pytest.approx(0.175, rel=1e-4)
    assert back.weak_axis == "x" and back.offset_estimated and back.n_captures == 2
    raw = yaml.safe_load(path.read_text())
    assert raw["rotation_main_from_ultrawide"]["angles_deg"] == {"x": 0.21, "y": -0.13, "z": 0.05}


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.pop("format"), "not a calibration file"),
    (lambda d: d.pop("focal_px"), "missing field 'focal_px'"),
    (lambda d: d["rotation_main_from_ultrawide"]["angles_deg"].update(y="a lot"), "must be a number"),
    (lambda d: d["rotation_main_from_ultrawide"].update(matrix=[[1, 0], [0, 1]]), "3x3 rotation"),
    (lambda d: d["rotation_main_from_ultrawide"]["angles_deg"].update(z=2.0), "disagree"),
])
def test_bad_calibration_files_name_the_problem(tmp_path, edit, message):
    d = _calibration().as_dict()
    edit(d)
    path = tmp_path / "calib.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(UserError, match=message) as exc:
        cal.load_calibration(path)
    assert str(path) in str(exc.value)


# --- applepheno calibrate ------------------------------------------------------------------------------

def write_far_capture(folder: Path, texture: np.ndarray, r_main_from_uw: np.ndarray) -> None:
    """A recorded pair of the xiaomi-10 (a quarter of its resolution) looking at a far scene."""
    prof = load_profile("xiaomi-10")
    main_spec, uw_spec = prof.main.scaled_to(2256, 3008), prof.ultrawide.scaled_to(780, 1052)
    main = Intrinsics(main_spec.focal_px, main_spec.cx_px, main_spec.cy_px, 2256, 3008)
    uw = Intrinsics(uw_spec.focal_px, uw_spec.cx_px, uw_spec.cy_px, 780, 1052)
    folder.mkdir(parents=True)
    tex_f = 700.0 * main.focal_px / 1800.0
    cv2.imwrite(str(folder / "main.jpg"), view_at_infinity(texture, main, np.eye(3), tex_f),
                [cv2.IMWRITE_JPEG_QUALITY, 95])
    cv2.imwrite(str(folder / "ultrawide.jpg"), view_at_infinity(texture, uw, r_main_from_uw, tex_f),
                [cv2.IMWRITE_JPEG_QUALITY, 95])


def test_cli_calibrate_writes_a_calibration(tmp_path, texture, capsys):
    r_true = rotation_from_euler_deg(*MISALIGN_DEG)
    write_far_capture(tmp_path / "sky", texture, r_true)
    out = tmp_path / "calib.yaml"
    rc = cli_main(["calibrate", str(tmp_path / "sky"), "--phone", "xiaomi-10", "--out", str(out), "--no-offset"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "far scene" in text and "weak axis: x" in text
    calib = cal.load_calibration(out)
    assert calib.phone == "xiaomi-10" and calib.n_captures == 1
    err = per_axis_error_deg(calib.rotation_main_from_uw, r_true)
    assert np.all(np.abs(err) < 0.02), err


def test_cli_calibrate_refuses_featureless_and_missing(tmp_path, capsys):
    folder = tmp_path / "fog"
    folder.mkdir()
    cv2.imwrite(str(folder / "main.jpg"), np.full((3008, 2256, 3), 200, np.uint8))
    cv2.imwrite(str(folder / "ultrawide.jpg"), np.full((1052, 780, 3), 200, np.uint8))
    rc = cli_main(["calibrate", str(folder), "--phone", "xiaomi-10", "--out", str(tmp_path / "c.yaml")])
    err = capsys.readouterr().err
    assert rc == 2 and "too little texture" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c.yaml").exists()
    rc = cli_main(["calibrate", str(tmp_path / "nowhere"), "--phone", "xiaomi-10", "--out", str(tmp_path / "c.yaml")])
    assert rc == 2 and "nowhere" in capsys.readouterr().err


# --- posture -------------------------------------------------------------------------------------------

def camera_from_world(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """R_cam_from_world for a camera turned up by pitch (about x), then rolled about its optical axis."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    up_turn = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    roll = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    # Camera axes in the world (y down): pitching up turns z toward -y; rolling turns x toward y.
    r_world_from_cam = up_turn @ roll
    return r_world_from_cam.T


@pytest.mark.parametrize("pitch, roll", [(0, 0), (10, 0), (-7, 0), (0, 5), (12, -4), (30, 20)])
def test_pitch_and_roll_from_gravity(pitch, roll):
    down = camera_from_world(pitch, roll) @ np.array([0.0, 1.0, 0.0])
    p, r = posture.pitch_roll_deg(down)
    assert p == pytest.approx(pitch, abs=1e-9) and r == pytest.approx(roll, abs=1e-9)
    np.testing.assert_allclose(posture.down_from_pitch_roll(pitch, roll), down, atol=1e-12)
    # The accelerometer reading scaled: only the direction matters.
    assert posture.pitch_roll_deg(9.81 * down) == pytest.approx((p, r))


def test_tree_height_along_gravity_for_a_pitched_phone():
    # A 3 m tree standing 2.5 m in front of a phone pitched up 10 degrees and rolled 3.
    rot = camera_from_world(10.0, 3.0)
    base_w, top_w = np.array([100.0, 1200.0, 2500.0]), np.array([100.0, -1800.0, 2500.0])
    base_c, top_c = rot @ base_w, rot @ top_w
    down = rot @ np.array([0.0, 1.0, 0.0])
    assert posture.height_along_gravity_mm(top_c, base_c, down) == pytest.approx(3000.0, abs=1e-6)
    # The camera-frame y extent (what a sensor-plane measurement sees) is not the height.
    assert abs((base_c - top_c)[1] - 3000.0) > 40.0
    v, h = posture.split_along_gravity_mm(top_c, base_c, down)
    assert v == pytest.approx(3000.0) and h == pytest.approx(0.0, abs=1e-6)
    # The tree's vertical plane faces the camera's level viewing direction.
    n = posture.vertical_plane_normal(down)
    assert abs(n @ down) < 1e-12 and n[2] > 0
    lev = posture.level_rotation(down)
    np.testing.assert_allclose(lev @ lev.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(lev @ down, [0.0, 1.0, 0.0], atol=1e-12)
    assert np.linalg.det(lev) == pytest.approx(1.0)
