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
