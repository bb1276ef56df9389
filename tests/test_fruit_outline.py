"""The fruit outline fit (device/measure/fruit_outline.py): each test names the mutation of the rule it catches."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from applepheno.device.measure import fruit_outline as fo
from applepheno.device.measure.fruit_outline import FruitOutline, fit_fruit_outline, trace_fruit

SHIFT = 4  # cv2 drawing with sub-pixel coordinates: 1/16 px


def leaves(h: int = 240, w: int = 240, seed: int = 0) -> np.ndarray:
    """A green, mottled background like a canopy's."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 3.0)
    noise /= noise.std()
    img = np.empty((h, w, 3), np.float32)
    img[..., 0], img[..., 1], img[..., 2] = 40 + 8 * noise, 110 + 25 * noise, 50 + 10 * noise  # BGR
    return img


def draw_fruit(img: np.ndarray, centre, axes, angle_deg: float = 0.0) -> np.ndarray:
    """A red fruit with a soft shading towards its rim, drawn anti-aliased."""
    h, w = img.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    c = tuple(int(round(v * 2 ** SHIFT)) for v in centre)
    a = tuple(int(round(v * 2 ** SHIFT)) for v in axes)
    cv2.ellipse(mask, c, a, angle_deg, 0, 360, 255, -1, cv2.LINE_AA, SHIFT)
    m = mask.astype(np.float32)[..., None] / 255
    yy, xx = np.mgrid[:h, :w]
    shade = 1 - 0.25 * np.clip(np.hypot(xx - centre[0], yy - centre[1]) / max(axes), 0, 1) ** 2
    fruit = np.stack([35 * shade, 40 * shade, 190 * shade], axis=-1)
    return img * (1 - m) + fruit * m


def to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(img, 0, 255).astype(np.uint8)


def test_outline_sizes_a_fruit_whose_box_is_loose():
    # Mutation caught: diameters taken from the box (or the rim search confined to the box) - 12 % off.
    img = to_u8(draw_fruit(leaves(), (121.3, 118.6), (40.0, 37.0)))
    box = (121.3 - 40 * 1.12, 118.6 - 37 * 1.12, 121.3 + 40 * 1.12, 118.6 + 37 * 1.12)
    o = fit_fruit_outline(img, box)
    assert o.ok, o.reason
    assert o.width_px == pytest.approx(80.0, rel=0.02)
    assert o.height_px == pytest.approx(74.0, rel=0.02)
    assert o.arc_deg > 300


def test_partly_hidden_fruit_is_sized_from_its_visible_arc():
    # Mutation caught: every ray's strongest edge taken as the rim (no consensus on one ellipse): the leaf's
    # straight edge is then part of the "rim", and the fruit comes out 70 px wide, near its visible box's 67.
    img = draw_fruit(leaves(seed=1), (120.0, 120.0), (40.0, 40.0))
    # a leaf in front covers the fruit's right sixth
    img[:, 147:] = leaves(seed=2)[:, 147:] * 0.8 + np.array([10, 30, 10], np.float32)
    img = to_u8(img)
    visible_box = (80.0, 80.0, 147.0, 160.0)  # what the detector draws: the visible pixels only
    o = fit_fruit_outline(img, visible_box)
    assert o.ok, o.reason
    assert o.width_px == pytest.approx(80.0, rel=0.03)
    assert o.height_px == pytest.approx(80.0, rel=0.03)
    xs, ys, _, _ = fo._edge_candidates(img, visible_box, fo.N_RAYS)
    (_, _), (naive_w, _), _ = cv2.fitEllipse(np.stack([xs[:, 0], ys[:, 0]], axis=-1).astype(np.float32))
    assert abs(naive_w - 80.0) > 0.08 * 80.0  # the scene does tell the two apart


def test_a_tilted_fruit_gives_its_axes_not_its_extents():
    # Mutation caught: the ellipse's horizontal and vertical extents (what a box measures) reported instead of
    # its axes: at 30 degrees an 84 x 70 px outline has extents 80.7 x 74.1.
    img = to_u8(draw_fruit(leaves(seed=3), (120.0, 120.0), (42.0, 35.0), angle_deg=30.0))
    o = fit_fruit_outline(img, (78.0, 83.0, 162.0, 157.0))
    assert o.ok, o.reason
    assert o.width_px == pytest.approx(84.0, rel=0.02)
    assert o.height_px == pytest.approx(70.0, rel=0.02)


def test_a_short_visible_arc_is_refused_not_guessed(monkeypatch):
    # Mutation caught: the arc check removed (MIN_ARC_DEG = 0): a fruit whose rim shows over 150 degrees of a
    # flat, camouflaged surround would be "measured" from a fit the arc does not pin down (123 x 90 px here).
    img = np.full((240, 240, 3), (35, 40, 190), np.float32)
    img = to_u8(img + np.random.default_rng(0).normal(0, 1.5, img.shape))
    cv2.ellipse(img, (120 * 16, 120 * 16), (40 * 16, 40 * 16), 0, 105, 255, (20, 20, 60), 3, cv2.LINE_AA, SHIFT)
    o = fit_fruit_outline(img, (80.0, 80.0, 160.0, 160.0))
    assert not o.ok and o.reason.startswith("visible rim spans")
    monkeypatch.setattr(fo, "MIN_ARC_DEG", 0.0)
    assert fit_fruit_outline(img, (80.0, 80.0, 160.0, 160.0)).ok  # only the arc rule refused it


def test_no_rim_no_outline():
    # Mutation caught: a fit accepted without enough supporting rays (MIN_INLIER_RAYS = 0): leaves alone
    # would yield an "outline".
    img = to_u8(leaves(seed=7))
    o = fit_fruit_outline(img, (80.0, 80.0, 160.0, 160.0))
    assert not o.ok and o.reason


def test_trace_fruit_works_in_a_reduced_decode_and_answers_in_main_px():
    # Mutation caught: the outline left in the decoded image's px (half the main photo's here).
    big = to_u8(draw_fruit(leaves(480, 480, seed=8), (240.0, 236.0), (80.0, 74.0)))
    half = cv2.resize(big, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    out = trace_fruit(half, 0.5, {7: (150.0, 150.0, 330.0, 322.0)})
    o = out[7]
    assert isinstance(o, FruitOutline) and o.ok, o.reason
    assert o.width_px == pytest.approx(160.0, rel=0.03)
    assert o.height_px == pytest.approx(148.0, rel=0.03)
    assert o.centre_px[0] == pytest.approx(240.0, abs=2.0)
