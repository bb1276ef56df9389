"""Virtual focal (section 2.4): the two profile cameras become one standard stereo pair, in both modes.

Point level: 3D points projected through the real profile cameras and mapped by the same transforms as
the images give their depth back. Image level: a textured plane rendered at a known depth into both
cameras, run through virtual_focal_paper / _fast, gives the depth back from the measured shift.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from applepheno.device.capture.camera2 import rotation_from_euler_deg
from applepheno.device.capture.profiles import CameraSpec, load_profile
from applepheno.device.geometry import Intrinsics, depth_from_disparity_mm, project_px
from applepheno.device.stereo.virtual_focal import (
    _ultrawide_to_virtual_affine,
    choose_jpeg_reduction,
    virtual_focal_fast,
    virtual_focal_paper,
    warp_ultrawide,
    working_focal_px,
)

PHONES = ["realme-gt-neo2", "huawei-p30", "xiaomi-10"]


def intrinsics(spec: CameraSpec, scale: float = 1.0) -> Intrinsics:
    return Intrinsics(spec.focal_px, spec.cx_px, spec.cy_px, spec.width_px, spec.height_px).scaled(scale)


def scene_points(k_main: Intrinsics, n: int = 300, seed: int = 0) -> np.ndarray:
    """Points at 0.4 - 6 m spread over the main camera's whole field of view."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(400.0, 6000.0, n)
    u = rng.uniform(0, k_main.width_px - 1, n)
    v = rng.uniform(0, k_main.height_px - 1, n)
    return np.column_stack([(u - k_main.cx_px) * z / k_main.focal_px, (v - k_main.cy_px) * z / k_main.focal_px, z])


def _apply_affine(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ m[:, :2].T + m[:, 2]


def _apply_h(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = np.column_stack([pts, np.ones(len(pts))]) @ h.T
    return q[:, :2] / q[:, 2:]


@pytest.mark.parametrize("phone", PHONES)
def test_point_disparity_gives_depth_in_both_modes(phone):
    prof = load_profile(phone)
    km, ku = intrinsics(prof.main), intrinsics(prof.ultrawide)
    b = np.array(prof.baseline_mm)
    pts = scene_points(km)
    p_main = project_px(pts, km)
    p_uw = project_px(pts - b, ku)  # ultra-wide camera centred at the baseline, same orientation

    # paper mode: the ultra-wide scaled by VFSF about the principal points, into the main camera
    paper = virtual_focal_paper(np.zeros((8, 8), np.uint8), km, np.zeros((8, 8), np.uint8), ku, prof.baseline_mm)
    cam = paper.camera
    assert cam.ultrawide_scale == pytest.approx(prof.vfsf) and cam.main_scale == 1.0
    uw_v = _apply_affine(_ultrawide_to_virtual_affine(ku, cam.intrinsics), p_uw)
    bdir = np.array(cam.baseline_dir)
    d_paper = (p_main - uw_v) @ bdir
    depth_paper = np.array([depth_from_disparity_mm(d, cam.focal_px, cam.baseline_length_mm) for d in d_paper])
    assert np.max(np.abs(depth_paper / pts[:, 2] - 1)) < 1e-3  # the 0.1 % asked for; it is exact in fact
    assert np.max(np.abs(depth_paper / pts[:, 2] - 1)) < 1e-9
    # no disparity across the baseline: the pair is rectified
    across = np.array([-bdir[1], bdir[0]])
    assert np.max(np.abs((p_main - uw_v) @ across)) < 1e-6

    # fast mode at a working focal from a 1/4 decode of the main photo
    km4 = km.scaled(0.25)
    f_work = working_focal_px(km, ku)
    fast = virtual_focal_fast(np.zeros((km4.height_px, km4.width_px), np.uint8), km4,
                              np.zeros((ku.height_px, ku.width_px), np.uint8), ku, prof.baseline_mm, f_work,
                              main_native=km)
    fc = fast.camera
    assert fc.focal_px == pytest.approx(f_work) and f_work < km.focal_px
    main_v = fc.from_main_px(p_main)
    uw_v = _apply_affine(_ultrawide_to_virtual_affine(ku, fc.intrinsics), p_uw)
    d_fast = (main_v - uw_v) @ np.array(fc.baseline_dir)
    depth_fast = np.array([depth_from_disparity_mm(d, fc.focal_px, fc.baseline_length_mm) for d in d_fast])
    assert np.max(np.abs(depth_fast / depth_paper - 1)) < 1e-9  # both modes agree
    assert np.allclose(fc.to_main_px(main_v), p_main)  # and map back to main-photo pixels
    assert np.allclose(project_px(pts, fc.intrinsics), main_v)  # the virtual camera is a pinhole camera


def test_point_level_rotation_is_undone():
    prof = load_profile("realme-gt-neo2")
    km, ku = intrinsics(prof.main), intrinsics(prof.ultrawide)
    b = np.array(prof.baseline_mm)
    r_uw_from_main = rotation_from_euler_deg(0.4, -0.6, 0.8)
    pts = scene_points(km, seed=3)
    p_main = project_px(pts, km)
    p_uw = project_px((pts - b) @ r_uw_from_main.T, ku)
    # warp_ultrawide takes R_main_from_uw: virtual ray = R @ ultra-wide ray
    h = km.matrix() @ r_uw_from_main.T @ np.linalg.inv(ku.matrix())
    d = p_main - _apply_h(h, p_uw)
    assert np.allclose(d[:, 0], 0, atol=1e-6)
    assert np.allclose(km.focal_px * 12.0 / d[:, 1], pts[:, 2], rtol=1e-9)


# --- image level ----------------------------------------------------------------------------------------

MM_PER_TEXEL = 0.5


def plane_texture(width_mm: float, height_mm: float, seed: int = 0) -> np.ndarray:
    """Band-limited random texture (features of a few mm) that even the ultra-wide resolves."""
    rng = np.random.default_rng(seed)
    t = rng.normal(0, 1, (int(height_mm / MM_PER_TEXEL), int(width_mm / MM_PER_TEXEL))).astype(np.float32)
    t = cv2.GaussianBlur(t, (0, 0), 6.0 / MM_PER_TEXEL)
    t = (t - t.mean()) / t.std()
    return np.clip(128 + 50 * t, 0, 255).astype(np.uint8)


def render_plane(tex: np.ndarray, origin_mm: tuple[float, float], depth_mm: float, k: Intrinsics,
                 centre_mm=(0.0, 0.0, 0.0), r_cam_from_main=None) -> np.ndarray:
    """A fronto-parallel textured plane at depth_mm (main frame) seen by a pinhole camera at centre_mm.

    Where a pixel covers several texels it is rendered supersampled and box-filtered down, so the
    ultra-wide image is not aliased (which would bias the measured shift).
    """
    plane = np.array([[MM_PER_TEXEL, 0, origin_mm[0]], [0, MM_PER_TEXEL, origin_mm[1]], [0, 0, depth_mm]])
    plane = plane - np.outer(np.asarray(centre_mm, float), [0.0, 0.0, 1.0])
    r = np.eye(3) if r_cam_from_main is None else r_cam_from_main
    ss = max(1, math.ceil(depth_mm / k.focal_px / MM_PER_TEXEL))
    big = k.scaled(ss)
    img = cv2.warpPerspective(tex, big.matrix() @ r @ plane, (k.width_px * ss, k.height_px * ss),
                              flags=cv2.INTER_LINEAR)
    return img if ss == 1 else cv2.resize(img, (k.width_px, k.height_px), interpolation=cv2.INTER_AREA)


def measure_shift(a: np.ndarray, b: np.ndarray, margin: float = 0.15, iters: int = 4) -> np.ndarray:
    """t such that b(x) = a(x - t): phase correlation, then a few Gauss-Newton steps.

    The centroid sub-pixel step of cv2.phaseCorrelate is biased by up to ~0.1 px; the gradient refinement
    on the same window removes that, which the 0.5 % depth check needs. The refinement resamples
    bilinearly: OpenCV's cubic kernel (a = -0.75) shifts smooth images by a few hundredths of a pixel.
    """
    h, w = a.shape
    y0, y1, x0, x1 = int(h * margin), int(h * (1 - margin)), int(w * margin), int(w * (1 - margin))
    a = a.astype(np.float32)
    b = b.astype(np.float32)
    win = cv2.createHanningWindow((x1 - x0, y1 - y0), cv2.CV_32F)
    (tx, ty), _ = cv2.phaseCorrelate(a[y0:y1, x0:x1], b[y0:y1, x0:x1], win)
    t = np.array([tx, ty])
    gx = (cv2.Sobel(a, cv2.CV_32F, 1, 0, ksize=3) / 8)[y0:y1, x0:x1].ravel()
    gy = (cv2.Sobel(a, cv2.CV_32F, 0, 1, ksize=3) / 8)[y0:y1, x0:x1].ravel()
    normal = np.array([[gx @ gx, gx @ gy], [gx @ gy, gy @ gy]])
    for _ in range(iters):
        shifted = cv2.warpAffine(b, np.float32([[1, 0, t[0]], [0, 1, t[1]]]), (w, h),
                                 flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)  # b(x + t) ~ a(x)
        r = (shifted - a)[y0:y1, x0:x1].ravel()
        t = t - np.linalg.solve(normal, np.array([gx @ r, gy @ r]))
    return t


def rendered_pair(phone: str, depth_mm: float, scale: float, r_uw_from_main=None):
    prof = load_profile(phone)
    km, ku = intrinsics(prof.main, scale), intrinsics(prof.ultrawide, scale)
    w_mm = 1.3 * km.width_px / km.focal_px * depth_mm
    h_mm = 1.3 * km.height_px / km.focal_px * depth_mm
    tex = plane_texture(w_mm, h_mm)
    origin = (-w_mm / 2, -h_mm / 2)
    main = render_plane(tex, origin, depth_mm, km)
    uw = render_plane(tex, origin, depth_mm, ku, prof.baseline_mm, r_uw_from_main)
    return prof, km, ku, main, uw


@pytest.mark.parametrize("phone,depth_mm", [("realme-gt-neo2", 500.0), ("realme-gt-neo2", 900.0),
                                            ("huawei-p30", 700.0)])
def test_image_level_depth_both_modes(phone, depth_mm):
    prof, km, ku, main, uw = rendered_pair(phone, depth_mm, scale=0.25)
    paper = virtual_focal_paper(main, km, uw, ku, prof.baseline_mm)
    assert paper.ultrawide.shape == main.shape  # cropped to the main image's resolution
    t = measure_shift(paper.main, paper.ultrawide)
    bdir = np.array(paper.camera.baseline_dir)
    d_paper = -t @ bdir  # the ultra-wide image of a point lies at p - d * dir
    depth_paper = depth_from_disparity_mm(d_paper, paper.camera.focal_px, paper.camera.baseline_length_mm)
    assert depth_paper == pytest.approx(depth_mm, rel=5e-3)
    assert abs(t @ np.array([-bdir[1], bdir[0]])) < 0.05  # rectified: nothing across the baseline

    f_work = working_focal_px(km, ku)
    fast = virtual_focal_fast(main, km, uw, ku, prof.baseline_mm, f_work)
    assert fast.main.shape == fast.ultrawide.shape == (fast.camera.intrinsics.height_px,
                                                       fast.camera.intrinsics.width_px)
    assert fast.main.size < 0.5 * main.size  # the working resolution is smaller than the main photo
    t = measure_shift(fast.main, fast.ultrawide)
    d_fast = -t @ np.array(fast.camera.baseline_dir)
    depth_fast = depth_from_disparity_mm(d_fast, fast.camera.focal_px, fast.camera.baseline_length_mm)
    assert depth_fast == pytest.approx(depth_mm, rel=5e-3)
    assert depth_fast == pytest.approx(depth_paper, rel=2e-3)  # the two modes agree


def test_image_level_rotation_is_undone_by_warp_ultrawide():
    r_uw_from_main = rotation_from_euler_deg(0.5, -0.7, 1.0)
    depth_mm = 600.0
    prof, km, ku, main, uw = rendered_pair("realme-gt-neo2", depth_mm, scale=0.125, r_uw_from_main=r_uw_from_main)
    d_true = km.focal_px * prof.baseline_length_mm / depth_mm
    # ignoring the rotation leaves a shift across the baseline and a wrong disparity
    plain = warp_ultrawide(uw, ku, km)
    t_plain = measure_shift(main, plain)
    assert abs(t_plain[0]) > 1.0 or abs(-t_plain[1] - d_true) > 0.02 * d_true
    # passing R_main_from_uw undoes it
    fixed = warp_ultrawide(uw, ku, km, rotation=r_uw_from_main.T)
    t = measure_shift(main, fixed)
    assert abs(t[0]) < 0.05
    assert -t[1] == pytest.approx(d_true, rel=5e-3)
    # and through virtual_focal_paper, which hands the rotation on
    vp = virtual_focal_paper(main, km, uw, ku, prof.baseline_mm, rotation=r_uw_from_main.T)
    assert np.abs(vp.ultrawide.astype(int) - fixed.astype(int)).max() == 0


def test_remap_path_matches_affine_path():
    _, km, ku, _, uw = rendered_pair("xiaomi-10", 800.0, scale=0.125)
    affine = warp_ultrawide(uw, ku, km).astype(np.float32)
    remap = warp_ultrawide(uw, ku, km, rotation=np.eye(3)).astype(np.float32)
    inner = (slice(20, -20), slice(20, -20))
    assert np.abs(affine - remap)[inner].mean() < 1.0


def test_virtual_camera_helpers():
    prof = load_profile("huawei-p30")
    km, ku = intrinsics(prof.main), intrinsics(prof.ultrawide)
    fast = virtual_focal_fast(np.zeros((km.height_px // 4, km.width_px // 4), np.uint8), km.scaled(0.25),
                              np.zeros((8, 8), np.uint8), ku, prof.baseline_mm, 1200.0, main_native=km)
    cam = fast.camera
    assert cam.baseline_dir == (0.0, -1.0)  # the P30's ultra-wide sits above the main camera
    assert cam.main_scale == pytest.approx(1200.0 / km.focal_px)
    assert cam.ultrawide_scale == pytest.approx(1200.0 / ku.focal_px)
    xy = np.array([[0.0, 0.0], [5471.0, 7295.0], [100.25, 3000.5]])
    assert np.allclose(cam.from_main_px(cam.to_main_px(xy)), xy)
    assert math.isclose(cam.baseline_length_mm, 11.0)
    assert choose_jpeg_reduction(9024, 1000) == 8 and choose_jpeg_reduction(9024, 2000) == 4
    assert choose_jpeg_reduction(9024, 4000) == 2 and choose_jpeg_reduction(9024, 9000) == 1
    assert working_focal_px(km, ku) == pytest.approx(min(km.focal_px, 2 * ku.focal_px))
