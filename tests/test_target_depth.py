"""The target tree by its depth: the dense map of the pair, its canopy's depth, and parts that disagree."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from applepheno.device.measure.phenotypes import ObjectDepth
from applepheno.device.measure.target import AGREE_RANGE, parts_at_target_depth
from applepheno.device.stereo.dense import DenseDisparity, dense_disparity, near_mode_disparity


def _texture(h: int, w: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (0, 0), 1.2)
    return cv2.cvtColor(cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX), cv2.COLOR_GRAY2BGR)


@pytest.mark.parametrize("baseline_dir", [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0)])
def test_dense_disparity_reads_a_known_shift_along_any_baseline(baseline_dir):
    """The ultra-wide sees a point at p - d * baseline_dir; the map must say d wherever the baseline points."""
    d_true = 24  # virtual px: 6 map cells at step 4
    main = _texture(480, 400, 1)
    dx, dy = (-d_true * baseline_dir[0], -d_true * baseline_dir[1])
    uw = cv2.warpAffine(main, np.float32([[1, 0, dx], [0, 1, dy]]), (400, 480), borderMode=cv2.BORDER_REFLECT)
    dd = dense_disparity(main, uw, baseline_dir, 1000.0, 12.0, 4.0, 60.0)
    d = dd.window((100, 100, 300, 380))
    assert d.size > 1000
    assert np.median(d) == pytest.approx(d_true, abs=0.5)


def test_near_mode_is_the_canopy_not_the_rows_behind():
    rng = np.random.default_rng(0)
    canopy = rng.normal(14.0, 0.3, 3000)  # a sparse young canopy: 30 % of its box
    rows_behind = rng.normal(6.0, 0.4, 7000)
    d, share = near_mode_disparity(np.concatenate([canopy, rows_behind]))
    assert d == pytest.approx(14.0, abs=0.2) and 0.2 < share < 0.4
    stray = np.concatenate([rows_behind, rng.normal(30.0, 0.2, 40)])  # a few mismatches nearer than anything
    assert near_mode_disparity(stray)[0] == pytest.approx(6.0, abs=0.3)
    assert near_mode_disparity(np.array([5.0] * 10))[0] is None  # too few cells to say


def _dense_with_canopy(canopy_disp: float) -> DenseDisparity:
    disp = np.full((100, 100), 1.5, np.float32)  # the row behind, 8 m away
    disp[10:60, 30:70] = canopy_disp  # the canopy, in the box's upper part
    return DenseDisparity(disp, 4, (0, 0), 1000.0, 12.0)


def test_parts_of_another_row_are_dropped_with_the_reason():
    dense = _dense_with_canopy(4.0)  # 1000 * 12 / 4 = 3 m
    tree = ObjectDepth(0, "whole_tree", (100, 20, 300, 380), 0.9, None)
    own = ObjectDepth(1, "graft", (180, 330, 220, 360), 0.8, 3400.0)  # the stem, behind the canopy's front
    behind = ObjectDepth(2, "graft", (140, 300, 170, 330), 0.4, 7100.0)  # the next row's, inside the box
    unmatched = ObjectDepth(3, "trunk", (190, 250, 210, 300), 0.7, None)
    outside = ObjectDepth(4, "fruit", (320, 40, 340, 60), 0.9, 9000.0)  # not the target's: left to measure
    fruit = [ObjectDepth(5 + k, "fruit", (150 + 30 * k, 100, 170 + 30 * k, 120), 0.9, 3100.0) for k in range(2)]
    kept, target = parts_at_target_depth([tree, own, behind, unmatched, outside, *fruit], tree, dense, 1.0)
    assert target.depth_mm == pytest.approx(3000.0) and target.unconfirmed is None
    assert [o.index for o in kept] == [0, 1, 3, 4, 5, 6]
    assert [d["index"] for d in target.dropped] == [2] and "2.37 x the target canopy's 3.00 m" in \
        target.dropped[0]["why"]
    assert AGREE_RANGE[0] < 3400 / 3000 < AGREE_RANGE[1] < 7100 / 3000


def test_without_a_whole_tree_or_a_map_nothing_is_dropped():
    parts = [ObjectDepth(0, "graft", (0, 0, 10, 10), 0.5, 9000.0)]
    assert parts_at_target_depth(parts, None, _dense_with_canopy(4.0), 1.0)[0] == parts
    tree = ObjectDepth(1, "whole_tree", (0, 0, 400, 400), 0.9, None)
    assert parts_at_target_depth(parts + [tree], tree, None, 1.0)[0] == parts + [tree]


def test_a_canopy_no_part_agrees_with_drops_nothing():
    """A misread map (the P30 bench pair's put the 'canopy' at 0.42 m) must not take the tree's stem away."""
    dense = _dense_with_canopy(4.0)  # 3 m
    tree = ObjectDepth(0, "whole_tree", (100, 20, 300, 380), 0.9, None)
    stem = [ObjectDepth(1 + k, "trunk", (190, 250 + 20 * k, 210, 270 + 20 * k), 0.7, 6500.0) for k in range(4)]
    kept, target = parts_at_target_depth([tree, *stem], tree, dense, 1.0)
    assert kept == [tree, *stem] and not target.dropped
    assert "not trusted (0 of 4 matched parts at it)" in target.unconfirmed
