"""Relative rotation from features on real stereo photographs, against independent ground truth.

- Middlebury (rectified): once each camera keeps its own principal point (calib.txt's cam0/cam1, which
  differ by doffs) the relative rotation is the identity and the baseline horizontal.
- OpenCV's stereo samples: a real rig seeing a chessboard; cv2.stereoCalibrate on the corners gives the
  rotation that features (on the same photos, undistorted with each camera's calibrateCamera intrinsics)
  must find again.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from applepheno.device.geometry import Intrinsics
from applepheno.device.stereo import calibration as cal
from applepheno.device.stereo import rotation as relrot
from applepheno.device.stereo.middlebury import read_calib

STEREO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "stereo"
SCENES = ("Adirondack", "Motorcycle", "Piano", "Teddy")
PAIRS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)  # stereo_calib.xml (there is no 10)


@pytest.mark.parametrize("scene", SCENES)
def test_middlebury_rectified_pair_is_unrotated(scene):
    folder = STEREO / "middlebury" / scene
    calib = read_calib(folder / "calib.txt")
    im0, im1 = cv2.imread(str(folder / "im0.png")), cv2.imread(str(folder / "im1.png"))
    h, w = im0.shape[:2]
    k0, k1 = calib["cam0"], calib["cam1"]
    left = Intrinsics(k0[0, 0], k0[0, 2], k0[1, 2], w, h)
    right = Intrinsics(k1[0, 0], k1[0, 2], k1[1, 2], w, h)
    # im0 plays the main camera: the right camera's centre is at +baseline along x.
    est = relrot.estimate_rotation(im0, left, im1, right, (calib["baseline"], 0.0, 0.0))
    assert est.ok, est.reason
    assert est.weak_axis == "y"  # horizontal baseline: yaw moves points along the epipolar lines
    pitch, _, roll = est.angles_deg
    assert abs(pitch) < 0.05 and abs(roll) < 0.05, est.summary()
    assert est.sigma_deg[0] < 0.01 and est.sigma_deg[2] < 0.05
    assert est.n_inliers >= 200 and est.rms_px < 0.5
    # The inliers' parallax is the scene's: calib.txt's disparity range vmin..vmax plus the doffs the two
    # principal points differ by (depth = f * baseline / (d + doffs)).
    assert calib["vmin"] - 2 < est.disparity_px[1] - calib["doffs"] < calib["vmax"] + 2


@pytest.fixture(scope="module")
def chessboard_rig():
    """Per-camera calibrateCamera, then stereoCalibrate with the intrinsics fixed, on the 9x6 corners."""
    folder = STEREO / "opencv-samples"
    board = np.zeros((54, 3), np.float32)
    board[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 25.0  # mm
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    obj, left_pts, right_pts, photos = [], [], [], []
    for i in PAIRS:
        left, right = cv2.imread(str(folder / f"left{i:02d}.jpg")), cv2.imread(str(folder / f"right{i:02d}.jpg"))
        found_l, cl = cv2.findChessboardCorners(cv2.cvtColor(left, cv2.COLOR_BGR2GRAY), (9, 6))
        found_r, cr = cv2.findChessboardCorners(cv2.cvtColor(right, cv2.COLOR_BGR2GRAY), (9, 6))
        assert found_l and found_r, i
        cl = cv2.cornerSubPix(cv2.cvtColor(left, cv2.COLOR_BGR2GRAY), cl, (11, 11), (-1, -1), crit)
        cr = cv2.cornerSubPix(cv2.cvtColor(right, cv2.COLOR_BGR2GRAY), cr, (11, 11), (-1, -1), crit)
        obj.append(board)
        left_pts.append(cl)
        right_pts.append(cr)
        photos.append((i, left, right))
    size = (640, 480)
    _, k1, d1, _, _ = cv2.calibrateCamera(obj, left_pts, size, None, None)
    _, k2, d2, _, _ = cv2.calibrateCamera(obj, right_pts, size, None, None)
    rms, *_, r, t, _, _ = cv2.stereoCalibrate(obj, left_pts, right_pts, k1, d1, k2, d2, size,
                                              flags=cv2.CALIB_FIX_INTRINSIC)
    assert rms < 1.0
    # OpenCV: x_right = R x_left + T. Ours (left = main): v_main = R_main_from_uw v_uw + b.
    r_main_from_uw = r.T
    baseline_mm = tuple(float(v) for v in (-r.T @ t).ravel())

    def undistorted(img, k, d):
        cam = Intrinsics(0.5 * (k[0, 0] + k[1, 1]), k[0, 2], k[1, 2], 640, 480)
        mx, my = cv2.initUndistortRectifyMap(k, d, None, cam.matrix(), size, cv2.CV_32FC1)
        return cv2.remap(img, mx, my, cv2.INTER_LINEAR), cam

    captures = []
    for i, left, right in photos:
        lu, cam_l = undistorted(left, k1, d1)
        ru, cam_r = undistorted(right, k2, d2)
        captures.append(cal.CalibrationCapture(lu, cam_l, ru, cam_r, baseline_mm, name=f"pair{i:02d}"))
    return r_main_from_uw, baseline_mm, captures


def test_chessboard_rig_rotation_from_features(chessboard_rig):
    r_chess, baseline_mm, captures = chessboard_rig
    assert abs(baseline_mm[0]) > 80  # the rig's ~84 mm horizontal baseline
    # The rig is one unit: all pairs in one calibration (near scenes: the chessboard and a room). The photos
    # are undistorted already, so no distortion is estimated.
    calib = cal.calibrate(captures, phone="opencv-rig", fit_distortion=False)
    assert calib.weak_axis == "y" and not calib.offset_estimated
    assert calib.n_captures >= 11
    disagreement = relrot.rotation_angle_deg(calib.rotation_main_from_uw.T @ r_chess)
    assert disagreement < 0.2, (calib.angles_deg, disagreement)
    # Per pair, the weak angle kept from the calibration and the two others refined on the pair alone.
    per_pair = []
    for cap in captures:
        est = cal.refine_per_pair(cap.main_img, cap.main_intr, cap.uw_img, cap.uw_intr, baseline_mm, calib,
                                  fit_distortion=False)
        if est.ok:
            per_pair.append(relrot.rotation_angle_deg(est.R_main_from_uw.T @ r_chess))
    assert len(per_pair) >= 11
    assert max(per_pair) < 0.2, per_pair


def test_orb_fallback_also_finds_the_identity():
    """Builds without SIFT fall back to ORB (OpenCV 5 has no AKAZE in its main module): coarser, still right."""
    folder = STEREO / "middlebury" / "Motorcycle"
    calib = read_calib(folder / "calib.txt")
    im0, im1 = cv2.imread(str(folder / "im0.png")), cv2.imread(str(folder / "im1.png"))
    h, w = im0.shape[:2]
    k0, k1 = calib["cam0"], calib["cam1"]
    est = relrot.estimate_rotation(im0, Intrinsics(k0[0, 0], k0[0, 2], k0[1, 2], w, h), im1,
                                Intrinsics(k1[0, 0], k1[0, 2], k1[1, 2], w, h), (calib["baseline"], 0.0, 0.0),
                                opts=relrot.EstimateOptions(detector="orb"))
    assert est.ok and est.detector == "orb"
    assert abs(est.angles_deg[0]) < 0.05 and abs(est.angles_deg[2]) < 0.05, est.summary()
