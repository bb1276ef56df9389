"""Where the stem meets the ground: the ground plane of the dense map reaching the stem's disparity."""

from __future__ import annotations

import numpy as np
import pytest

from applepheno.device.measure.ground_contact import find_ground_contact
from applepheno.device.stereo.dense import DenseDisparity

STEP = 4


def _scene(base_row: float, stem_disp: float, slope: float = 0.02, noise: float = 0.3, seed: int = 0):
    """A dense map of 400 x 300 virtual px cells: a ground plane d = slope * (y - horizon) that reaches the
    stem's disparity at base_row, a stem band at x 560-640 above it, and far background above the horizon."""
    rng = np.random.default_rng(seed)
    h, w = 400, 300
    ys = (np.arange(h) * STEP)[:, None] + np.zeros((1, w))
    xs = (np.arange(w) * STEP)[None, :] + np.zeros((h, 1))
    horizon = base_row - stem_disp / slope
    d = slope * (ys - horizon) + 0.001 * (xs - 600)  # a slight side slope: the phone is not level
    d[ys < horizon] = np.nan  # sky and hedge: no ground there
    stem = (np.abs(xs - 600) < 40) & (ys < base_row)
    d[stem] = stem_disp
    d = d + rng.normal(0.0, noise, d.shape)
    return DenseDisparity(d.astype(np.float32), STEP, (0, 0), 3000.0, 12.0)


def test_the_base_is_where_the_ground_reaches_the_stem():
    dense = _scene(base_row=1200.0, stem_disp=12.0)
    gc = find_ground_contact(dense, (450.0, 200.0, 750.0, 1280.0), 600.0, 12.0)  # the box ends 80 px low
    assert gc.reason is None
    assert gc.y_px == pytest.approx(1200.0, abs=8.0)
    assert gc.plane[1] == pytest.approx(0.02, rel=0.05)


def test_a_nearer_stem_stands_lower_on_the_ground():
    """The mutation 'base at the box bottom' or 'at a fixed fraction of the box' fails this: only the
    disparities move, the box stays."""
    far = find_ground_contact(_scene(1150.0, 12.0), (450.0, 200.0, 750.0, 1280.0), 600.0, 12.0)
    near = find_ground_contact(_scene(1250.0, 14.0), (450.0, 200.0, 750.0, 1280.0), 600.0, 14.0)
    assert near.y_px - far.y_px == pytest.approx(100.0, abs=12.0)


def test_no_ground_is_no_base():
    dense = _scene(1200.0, 12.0)
    flipped = DenseDisparity(dense.disparity_px[::-1].copy(), STEP, (0, 0), 3000.0, 12.0)  # nearer upwards
    assert find_ground_contact(flipped, (450.0, 200.0, 750.0, 1280.0), 600.0, 12.0).y_px is None
    noisy = _scene(1200.0, 12.0, noise=4.0)
    gc = find_ground_contact(noisy, (450.0, 200.0, 750.0, 1280.0), 600.0, 12.0)
    assert gc.y_px is None and "loose" in gc.reason
    empty = DenseDisparity(np.full((400, 300), np.nan, np.float32), STEP, (0, 0), 3000.0, 12.0)
    assert "too little ground" in find_ground_contact(empty, (450.0, 200.0, 750.0, 1280.0), 600.0, 12.0).reason


def test_a_ground_that_grows_too_slowly_to_place_the_base_is_refused():
    """A phone 2 m up (slope 0.006) places the base well enough; at 4 m (0.003) a quarter pixel of disparity
    moves the base by 83 rows, 8 % of the box. Mutations caught: the precision rule removed (the slow ground
    accepted) or back at 3 % of the box (the 2 m ground refused, as it was on landscape tuning trees)."""
    box = (450.0, 200.0, 750.0, 1280.0)
    ok = find_ground_contact(_scene(1200.0, 12.0, slope=0.006, noise=0.1), box, 600.0, 12.0)
    assert ok.reason is None and ok.y_px == pytest.approx(1200.0, abs=25.0)
    slow = find_ground_contact(_scene(1200.0, 12.0, slope=0.003, noise=0.1), box, 600.0, 12.0)
    assert slow.y_px is None and "grows too slowly" in slow.reason


def _textured_pair(true_d, h: int, w: int, seed: int = 5):
    """A main image of random texture and the ultra-wide view of it as a surface of disparity true_d(x, y),
    the ultra-wide below the main camera: the point at p in main is at p - d(p) * (0, -1) in it."""
    import cv2

    rng = np.random.default_rng(seed)
    main = cv2.normalize(cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 1.5), None,
                         20, 235, cv2.NORM_MINMAX).astype(np.uint8)
    qy, qx = np.mgrid[0:h, 0:w].astype(np.float64)
    py = qy.copy()
    for _ in range(6):
        py = qy - true_d(qx, py)
    return main, cv2.remap(main, qx.astype(np.float32), py.astype(np.float32), cv2.INTER_CUBIC)


def test_the_base_row_from_the_pixels_where_the_maps_slope_is_off():
    """The map's ground slope 10 % low, right at row 1000: the base it gives is ~20 rows high; refined on the
    pair's pixels, the base comes back to within a few rows."""
    box, slope, base_row, stem_disp = (450.0, 200.0, 750.0, 1280.0), 0.02, 1200.0, 12.0
    horizon = base_row - stem_disp / slope
    main, uw = _textured_pair(lambda x, y: slope * (y - horizon) + 0.001 * (x - 600), 1600, 1200)
    dense = _scene(base_row, stem_disp, slope=slope, noise=0.05)
    ys = (np.arange(400) * STEP)[:, None] + np.zeros((1, 300))
    dense = DenseDisparity((dense.disparity_px - 0.1 * slope * (ys - 1000.0)).astype(np.float32), STEP, (0, 0),
                           3000.0, 12.0)
    from_map = find_ground_contact(dense, box, 600.0, stem_disp)
    refined = find_ground_contact(dense, box, 600.0, stem_disp, images=(main, uw, (0.0, -1.0)))
    assert from_map.plane_from == "dense map" and abs(from_map.y_px - base_row) > 12
    assert refined.plane_from == "pixels" and refined.y_px == pytest.approx(base_row, abs=4)


# --- the posture from the ground plane -----------------------------------------------------------------
F, CX, CY, B = 1500.0, 600.0, 800.0, 12.0


def _ground_seen_by(down: np.ndarray, height_mm: float, wall_disp: float | None = None, noise: float = 0.2,
                    seed: int = 1) -> DenseDisparity:
    """The dense map of a flat ground seen by a camera with this 'down' at this height: d = (B / h) down .
    (x - cx, y - cy, f). With wall_disp, a tree at one disparity stands on it down to row 1100."""
    rng = np.random.default_rng(seed)
    ys = (np.arange(400) * STEP)[:, None] + np.zeros((1, 300))
    xs = (np.arange(300) * STEP)[None, :] + np.zeros((400, 1))
    d = B / height_mm * (down[0] * (xs - CX) + down[1] * (ys - CY) + down[2] * F)
    d[d <= 0.5] = np.nan  # towards the horizon: too far to match
    if wall_disp is not None:
        d[(ys < 1100) & (np.abs(xs - 600) < 300)] = wall_disp
    d = d + rng.normal(0.0, noise, d.shape)
    return DenseDisparity(d.astype(np.float32), STEP, (0, 0), F, B)


@pytest.mark.parametrize("pitch,roll,height", [(0.0, 0.0, 1200.0), (8.0, -3.0, 1000.0), (-12.0, 5.0, 1600.0)])
def test_the_ground_plane_gives_the_phones_pitch_roll_and_height(pitch, roll, height):
    from applepheno.device.measure.ground_contact import posture_from_ground
    from applepheno.device.measure.posture import down_from_pitch_roll

    down = down_from_pitch_roll(pitch, roll)
    g = posture_from_ground(_ground_seen_by(down, height), 1100.0, 600.0, 40.0, F, CX, CY, B)
    assert g.reason is None
    assert g.pitch_deg == pytest.approx(pitch, abs=0.3) and g.roll_deg == pytest.approx(roll, abs=0.3)
    assert g.camera_height_mm == pytest.approx(height, rel=0.02)
    assert float(np.degrees(np.arccos(np.clip(np.dot(g.down, down), -1, 1)))) < 0.4


def test_the_tree_above_its_base_does_not_tilt_the_ground():
    """Cells of the tree itself, at one disparity, lie above the base row and are not fitted: a fit that
    took them (the lower part of the tree's box) would tilt the phone back by degrees."""
    from applepheno.device.measure.ground_contact import posture_from_ground
    from applepheno.device.measure.posture import down_from_pitch_roll

    down = down_from_pitch_roll(4.0, 1.0)
    dense = _ground_seen_by(down, 1200.0, wall_disp=7.0)
    g = posture_from_ground(dense, 1100.0, 600.0, 40.0, F, CX, CY, B)
    assert g.pitch_deg == pytest.approx(4.0, abs=0.3)
    walled = posture_from_ground(dense, 700.0, 600.0, 40.0, F, CX, CY, B)  # the tree's cells taken in
    assert walled.down is None or abs(walled.pitch_deg - 4.0) > 1.0


def test_a_ground_no_hand_held_phone_sees_is_refused():
    from applepheno.device.measure.ground_contact import posture_from_ground
    from applepheno.device.measure.posture import down_from_pitch_roll

    high = posture_from_ground(_ground_seen_by(down_from_pitch_roll(0.0, 0.0), 6000.0, noise=0.02), 1100.0, 600.0,
                               40.0, F, CX, CY, B)
    assert high.down is None and "above the ground" in high.reason
    flat = _ground_seen_by(down_from_pitch_roll(0.0, 0.0), 1200.0)
    flipped = DenseDisparity(flat.disparity_px[::-1].copy(), STEP, (0, 0), F, B)
    assert posture_from_ground(flipped, 1100.0, 600.0, 40.0, F, CX, CY, B).down is None
    empty = DenseDisparity(np.full((400, 300), np.nan, np.float32), STEP, (0, 0), F, B)
    assert "too little ground" in posture_from_ground(empty, 1100.0, 600.0, 40.0, F, CX, CY, B).reason


def test_the_photos_pixels_undo_a_map_whose_row_slope_is_wrong():
    """SGBM's staircase of disparities gets the plane's row slope wrong over the few hundred rows below a
    tree, and the slope is the pitch. The map here has the slope 30 % low, pivoted at the rows' middle;
    refined on a textured pair of the true ground, the pitch comes back."""
    from applepheno.device.measure.ground_contact import posture_from_ground
    from applepheno.device.measure.posture import down_from_pitch_roll

    down, height = down_from_pitch_roll(6.0, -2.0), 1200.0
    main, uw = _textured_pair(lambda x, y: B / height * (down[0] * (x - CX) + down[1] * (y - CY) + down[2] * F),
                              1600, 1200)
    truth = _ground_seen_by(down, height, noise=0.05)
    ys = (np.arange(400) * STEP)[:, None] + np.zeros((1, 300))
    pivot = 1350.0
    wrong = truth.disparity_px - 0.3 * B / height * down[1] * (ys - pivot)
    dense = DenseDisparity(wrong.astype(np.float32), STEP, (0, 0), F, B)
    base = 1100.0
    from_map = posture_from_ground(dense, base, 600.0, 40.0, F, CX, CY, B)
    refined = posture_from_ground(dense, base, 600.0, 40.0, F, CX, CY, B, images=(main, uw, (0.0, -1.0)))
    assert from_map.pitch_deg is None or abs(from_map.pitch_deg - 6.0) > 3.0  # what the map alone says
    assert refined.reason is None
    assert refined.pitch_deg == pytest.approx(6.0, abs=0.5) and refined.roll_deg == pytest.approx(-2.0, abs=0.5)
    assert refined.camera_height_mm == pytest.approx(height, rel=0.03)


def test_the_plane_fit_is_least_squares():
    # Mutations caught: an intercept left at the centred cells' mean, or sums taken in float32 (2.6e-4 px off
    # here): the 3x3 solve stands in for lstsq and must give its plane to far below a px.
    from applepheno.device.measure.ground_contact import _plane_lsq

    rng = np.random.default_rng(5)
    n = 20000
    x, y = rng.uniform(0, 4000, n), rng.uniform(3000, 5000, n)
    v = 0.0013 * x + 0.0107 * y - 21.0 + rng.normal(0, 0.6, n)
    ref, *_ = np.linalg.lstsq(np.column_stack([x, y, np.ones(n)]), v, rcond=None)
    assert np.allclose(_plane_lsq(x, y, v), ref, rtol=0, atol=1e-9)
    # cells on one row give no row slope to solve for: the minimum-norm plane, not an exception
    a, b, c = _plane_lsq(np.arange(300.0), np.full(300, 7.0), 0.1 * np.arange(300.0))
    assert abs(a - 0.1) < 1e-9 and abs(b * 7.0 + c) < 1e-9
