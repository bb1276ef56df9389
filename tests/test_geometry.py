"""Measuring geometry against brute force: Eqs. 1, 3-4, off-centre back-projection, inclination, trunk width."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from applepheno.device.geometry import (
    Intrinsics,
    backproject_mm,
    depth_from_disparity_mm,
    disparity_from_depth_px,
    distance_mm,
    inclination_deg,
    project_px,
    ray_plane_point_mm,
    size_from_depth_mm,
    trunk_diameter_from_box,
    trunk_diameter_paper,
)

CAM = Intrinsics(focal_px=3000.0, cx_px=1511.5, cy_px=2020.0, width_px=3024, height_px=4032)


def test_depth_from_disparity_eq1():
    assert depth_from_disparity_mm(36.0, 3000.0, 12.0) == pytest.approx(1000.0)
    for depth in (300.0, 1234.5, 5000.0):
        d = disparity_from_depth_px(depth, 6975.0, 11.0)
        assert depth_from_disparity_mm(d, 6975.0, 11.0) == pytest.approx(depth, rel=1e-12)
    assert depth_from_disparity_mm(0.0, 3000.0, 12.0) == math.inf
    assert depth_from_disparity_mm(-2.0, 3000.0, 12.0) == math.inf


def test_depth_from_projected_points():
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-800, 800, 50), rng.uniform(-1200, 1200, 50), rng.uniform(400, 4000, 50)])
    b = np.array([0.0, 12.0, 0.0])
    d = project_px(pts, CAM)[:, 1] - project_px(pts - b, CAM)[:, 1]
    depth = [depth_from_disparity_mm(di, CAM.focal_px, 12.0) for di in d]
    assert np.allclose(depth, pts[:, 2], rtol=1e-12)


def test_size_from_depth_eq4_and_its_limits():
    # a fronto-parallel segment: Eq. 4 is exact wherever it sits in the image
    for centre in ((0.0, 0.0), (900.0, -1100.0)):
        a = np.array([centre[0] - 40.0, centre[1], 1500.0])
        b = np.array([centre[0] + 40.0, centre[1], 1500.0])
        pa, pb = project_px(a, CAM), project_px(b, CAM)
        assert size_from_depth_mm(float(np.linalg.norm(pa - pb)), 1500.0, CAM.focal_px) == pytest.approx(80.0)
        assert distance_mm(tuple(pa), tuple(pb), 1500.0, CAM) == pytest.approx(80.0)


def test_backprojection_distance_vs_brute_force_3d():
    rng = np.random.default_rng(1)
    for _ in range(200):
        a = np.array([rng.uniform(-900, 900), rng.uniform(-1200, 1200), rng.uniform(500, 3000)])
        b = a + rng.normal(0, 80, 3)
        pa, pb = project_px(a, CAM), project_px(b, CAM)
        truth = float(np.linalg.norm(a - b))
        # each end at its own depth: the exact 3D distance, off-centre or not
        assert distance_mm(tuple(pa), tuple(pb), a[2], CAM, depth2_mm=b[2]) == pytest.approx(truth, rel=1e-9)
        assert np.allclose(backproject_mm(pa[0], pa[1], a[2], CAM), a)
    # a segment tilted in depth: one depth for both ends (Eq. 4) under-reads its length
    a, b = np.array([300.0, 0.0, 1000.0]), np.array([300.0, 0.0, 1300.0]) + np.array([0.0, 200.0, 0.0])
    pa, pb = project_px(a, CAM), project_px(b, CAM)
    eq4 = size_from_depth_mm(float(np.linalg.norm(pa - pb)), 1150.0, CAM.focal_px)
    truth = float(np.linalg.norm(a - b))
    assert abs(eq4 - truth) > 0.2 * truth
    assert distance_mm(tuple(pa), tuple(pb), 1000.0, CAM, depth2_mm=1300.0) == pytest.approx(truth)


def test_ray_plane_point():
    p0, n = np.array([0.0, 0.0, 2000.0]), np.array([0.2, 0.0, 1.0])  # a plane turned 11 degrees
    for u, v in ((10.0, 20.0), (2900.0, 3900.0), (CAM.cx_px, CAM.cy_px)):
        x = ray_plane_point_mm(u, v, CAM, p0, n)
        assert np.dot(n, x - p0) == pytest.approx(0.0, abs=1e-9)
        assert np.allclose(project_px(x, CAM), (u, v))


def test_intrinsics_scaled_pixel_centre_convention():
    pts = np.array([[100.0, -50.0, 900.0], [-700.0, 800.0, 2500.0]])
    for s in (0.5, 0.25, 1 / 8, 2.0):
        k = CAM.scaled(s)
        assert np.allclose(project_px(pts, k), (project_px(pts, CAM) + 0.5) * s - 0.5)
        assert (k.width_px, k.height_px) == (round(CAM.width_px * s), round(CAM.height_px * s))
    assert np.allclose(CAM.matrix() @ np.array([1.0, 2.0, 1.0]), [3000 + 1511.5, 6000 + 2020.0, 1.0])


def test_inclination():
    assert inclination_deg((500.0, 900.0), (500.0, 700.0)) == 0.0
    for angle in (5.0, 17.0, 30.0):
        dx, dy = 200 * math.sin(math.radians(angle)), 200 * math.cos(math.radians(angle))
        lower = (500.0, 900.0)
        assert inclination_deg(lower, (lower[0] + dx, lower[1] - dy)) == pytest.approx(angle)
        assert inclination_deg(lower, (lower[0] - dx, lower[1] - dy)) == pytest.approx(angle)  # leaning left
    assert inclination_deg((1.0, 1.0), (1.0, 1.0)) == 0.0


def _drawn_trunk(d_px: float, length_px: float, lean_deg: float, scale: int = 8):
    """A leaning trunk section drawn as a rotated rectangle; returns the mask, its box and its axis."""
    size = 1000
    centre = np.array([size / 2, size / 2])
    a = math.radians(lean_deg)
    axis = np.array([math.sin(a), -math.cos(a)])  # up the trunk, leaning right
    across = np.array([math.cos(a), math.sin(a)])
    corners = np.array([centre + sa * axis * length_px / 2 + sb * across * d_px / 2
                        for sa, sb in ((1, 1), (1, -1), (-1, -1), (-1, 1))])
    mask = np.zeros((size, size), np.uint8)
    cv2.fillPoly(mask, [np.round(corners * scale).astype(np.int32)], 255, lineType=cv2.LINE_AA, shift=3)
    x, y, w, h = cv2.boundingRect((mask > 127).astype(np.uint8))
    return mask, (w, h), centre, axis


@pytest.mark.parametrize("lean_deg", [0.0, 8.0, 15.0, 25.0])
def test_trunk_diameter_from_a_drawn_leaning_trunk(lean_deg):
    d_true, length = 150.0, 300.0  # a 2:1 label box around a trunk section, as the paper draws them
    mask, (w, h), centre, axis = _drawn_trunk(d_true, length, lean_deg)
    # the lean as the paper measures it: the line joining the centres of two stacked boxes
    lower, upper = centre - axis * length, centre + axis * length
    lean = inclination_deg(tuple(lower), tuple(upper))
    assert lean == pytest.approx(lean_deg, abs=1e-9)

    solved = trunk_diameter_from_box(w, h, lean)
    paper = trunk_diameter_paper(w, lean)
    assert solved == pytest.approx(d_true, rel=0.015)  # rasterising adds about a pixel to W and H
    # the paper's cos correction applied to the box width W = L sin(a) + d cos(a) is biased high by
    # W cos(a) - d = L sin(a) cos(a) - d sin(a)^2
    sa, ca = math.sin(math.radians(lean)), math.cos(math.radians(lean))
    expected_bias = length * sa * ca - d_true * sa * sa
    assert paper - d_true == pytest.approx(expected_bias, abs=3.0)
    if lean_deg >= 8:
        assert paper - d_true > 0.2 * d_true  # 20 % too thick already at 8 degrees
    # applied to the horizontal chord through the trunk (the red line of the paper's Fig. 10) it is unbiased
    row = (mask[int(centre[1])] > 127).sum()
    assert trunk_diameter_paper(float(row), lean) == pytest.approx(d_true, rel=0.015)


def test_trunk_solve_degenerate_leans():
    # near 45 degrees W and H stop telling d from L: fall back to the paper's correction
    assert trunk_diameter_from_box(100.0, 100.0, 44.0) == trunk_diameter_paper(100.0, 44.0)
    assert trunk_diameter_from_box(70.0, 140.0, 0.0) == 70.0
    # a loosely drawn box never gives a negative or larger-than-box diameter
    d = trunk_diameter_from_box(40.0, 300.0, 20.0)
    assert 0 < d <= 40.0
