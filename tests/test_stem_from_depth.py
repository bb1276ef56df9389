"""The stem without the detector, found in the pair's dense disparity (device/measure/stem_from_depth.py).

Each test names the mutation of the rule that makes it fail.
"""

import numpy as np
import pytest

from applepheno.device.geometry import Intrinsics
from applepheno.device.measure.phenotypes import MAP_DEPTH, STEM_FROM_DEPTH, ObjectDepth, measure_tree
from applepheno.device.measure.stem_from_depth import (
    READ_FROM_MM,
    READ_TO_MM,
    UNCONFIRMED,
    add_stem_from_depth,
    check_stem_depth,
    depth_for_unmatched_stem,
    find_stem_in_map,
    flag_unconfirmed,
    stand_in_trunk_box,
    stem_depth_unconfirmed,
)
from applepheno.device.stereo.dense import DenseDisparity

F, B, STEP = 1500.0, 12.0, 4
BOX = (200.0, 100.0, 1000.0, 1500.0)  # the whole-tree box, virtual px
CANOPY_MM, STEM_MM, BASE_Y = 3000.0, 3500.0, 1450.0
SLOPE = 0.01  # the ground's disparity grows by 0.01 px per row towards the phone


def disp(depth_mm: float) -> float:
    return F * B / depth_mm


def orchard_map(stems_x: tuple[float, ...] = (640.0,), stem_px: float = 16.0, seed: int = 0) -> DenseDisparity:
    """A crown above row 900, the ground plane below it, and stems standing on the ground up to the crown."""
    rng = np.random.default_rng(seed)
    ys = np.arange(0, 1700, STEP, dtype=float)[:, None]
    xs = np.arange(0, 1200, STEP, dtype=float)[None, :]
    d = disp(STEM_MM) + SLOPE * (ys - BASE_Y) + 0.0 * xs  # the ground, passing the stem's disparity at its foot
    d = d + rng.normal(0.0, 0.05, d.shape)
    crown = (ys < 900) & (xs > 250) & (xs < 950)
    d = np.where(crown, disp(CANOPY_MM) + rng.normal(0.0, 0.15, d.shape), d)
    for x in stems_x:
        stem = (np.abs(xs - x) <= stem_px / 2) & (ys >= 880) & (ys <= BASE_Y)
        d = np.where(stem, disp(STEM_MM) + rng.normal(0.0, 0.05, d.shape), d)
    return DenseDisparity(d.astype(np.float32), STEP, (0, 0), F, B)


def test_the_stem_is_the_upright_band_at_the_trees_depth():
    stem, why = find_stem_in_map(orchard_map(), BOX, CANOPY_MM)
    assert why is None
    assert stem.x_px == pytest.approx(640.0, abs=STEP)
    assert stem.depth_mm == pytest.approx(STEM_MM, rel=0.02)
    assert stem.base_y_px == pytest.approx(BASE_Y, abs=3 * STEP)


def test_the_ground_in_front_of_the_stem_is_not_a_stem():
    # Below the foot the ground comes nearer and crosses the near row's depths in every column.
    # Mutation caught: leaving out the above-the-ground-plane test (the whole width becomes one band).
    stem, _ = find_stem_in_map(orchard_map(), BOX, CANOPY_MM)
    assert stem is not None and stem.width_px < 40


def test_of_three_stems_in_the_box_the_middle_one_is_the_targets():
    # Mutation caught: taking the first band (or the longest) instead of the one nearest the box's middle.
    stem, _ = find_stem_in_map(orchard_map((300.0, 640.0, 900.0)), BOX, CANOPY_MM)
    assert stem.x_px == pytest.approx(640.0, abs=STEP)


def test_a_stem_of_the_row_behind_is_not_taken():
    # Only a stem at twice the canopy's depth stands there: no stem of the target's row.
    # Mutation caught: widening the depth window to the row behind.
    m = orchard_map(())
    ys = np.arange(0, 1700, STEP, dtype=float)[:, None]
    xs = np.arange(0, 1200, STEP, dtype=float)[None, :]
    back = (np.abs(xs - 640) <= 6) & (ys >= 880) & (ys <= 1300)
    m = DenseDisparity(np.where(back, disp(2 * CANOPY_MM), m.disparity_px).astype(np.float32), STEP, (0, 0), F, B)
    stem, why = find_stem_in_map(m, BOX, CANOPY_MM)
    assert stem is None and "no upright band" in why


def test_the_stand_in_box_sits_above_the_stems_foot():
    stem, _ = find_stem_in_map(orchard_map(), BOX, CANOPY_MM)
    x1, y1, x2, y2 = stand_in_trunk_box(stem, BOX, F)
    px_per_mm = F / stem.depth_mm
    assert y2 == pytest.approx(stem.base_y_px - READ_FROM_MM * px_per_mm)
    assert y1 == pytest.approx(stem.base_y_px - READ_TO_MM * px_per_mm)
    assert x1 < 640 < x2


def test_the_found_stem_gives_the_trees_depth_flagged_and_no_width():
    cam = Intrinsics(F, 600.0, 850.0, 1200, 1700)
    tree = ObjectDepth(0, "whole_tree", BOX, 0.2, None)
    fruit = ObjectDepth(1, "fruit", (600.0, 400.0, 630.0, 430.0), 0.9, CANOPY_MM)
    objects, detail = add_stem_from_depth([tree, fruit], orchard_map(), 1.0, F, lambda p: p, cam, CANOPY_MM)
    assert detail["found"] and objects[-1].match_reason == STEM_FROM_DEPTH
    ph = measure_tree(objects, cam)
    # The stand-in gives the tree's depth, flagged, and no width.
    # Mutation caught: the stand-in measured as if the detector had found it (width or a "measured" height).
    assert ph.trunk_diameter.value_mm is None and "not its width" in ph.trunk_diameter.detail["reason"]
    assert ph.tree_depth_mm == pytest.approx(STEM_MM, rel=0.02)
    assert ph.tree_depth_source == f"fallback:{STEM_FROM_DEPTH}#2"
    # with the detector's own trunk box nothing is added
    trunk = ObjectDepth(2, "trunk", (630.0, 1100.0, 650.0, 1140.0), 0.7, STEM_MM)
    same, none = add_stem_from_depth([tree, fruit, trunk], orchard_map(), 1.0, F, lambda p: p, cam, CANOPY_MM)
    assert none is None and same == [tree, fruit, trunk]


def stem_boxes(depths: list[float], x: float = 640.0) -> list[ObjectDepth]:
    return [ObjectDepth(10 + k, "trunk", (x - 8, 1300.0 - 40 * (k + 1), x + 8, 1300.0 - 40 * k), 0.6, d)
            for k, d in enumerate(depths)]


def test_the_detectors_stem_depth_is_checked_against_the_map():
    cam = Intrinsics(F, 600.0, 850.0, 1200, 1700)
    tree = ObjectDepth(0, "whole_tree", BOX, 0.2, None)
    good = check_stem_depth([tree, *stem_boxes([3480, 3520, 3500])], orchard_map(), 1.0, cam, CANOPY_MM)
    assert good["ratio"] == pytest.approx(1.0, abs=0.03) and good["matched_parts"] == 3
    assert stem_depth_unconfirmed(good) is None
    # the matches put the stem 25 % too far (a stem of another row, or mismatches): the map disagrees
    far = check_stem_depth([tree, *stem_boxes([4380, 4400, 4350])], orchard_map(), 1.0, cam, CANOPY_MM)
    assert "x the dense map's depth" in stem_depth_unconfirmed(far)
    # one match the map agrees with is confirmed; one the map cannot check is not
    # (mutation caught: a stem depth resting on one or two matches taken as confirmed without the map)
    few = check_stem_depth([tree, *stem_boxes([3500, None, None])], orchard_map(), 1.0, cam, CANOPY_MM)
    assert few["matched_parts"] == 1 and stem_depth_unconfirmed(few) is None
    unchecked = {"reason": "no upright band at the tree's depth below its canopy", "matched_parts": 1}
    assert "1 matched part" in stem_depth_unconfirmed(unchecked)
    assert stem_depth_unconfirmed({"reason": "no canopy depth in the dense map", "matched_parts": 5}) is None


def test_two_stem_parts_that_disagree_leave_the_stem_depth_unconfirmed():
    cam = Intrinsics(F, 600.0, 850.0, 1200, 1700)
    tree = ObjectDepth(0, "whole_tree", BOX, 0.2, None)
    # two matches 40 % apart: their median is their mean, near the map's stem by chance, right by neither
    split = check_stem_depth([tree, *stem_boxes([2800, 4200])], orchard_map(), 1.0, cam, CANOPY_MM)
    assert split["matched_parts"] == 2 and split["parts_spread"] == pytest.approx(0.4, abs=1e-3)
    assert split["ratio"] == pytest.approx(1.0, abs=0.03)  # the map alone would confirm it
    assert "two matched parts 40 % apart" in stem_depth_unconfirmed(split)
    # two that agree, and three as far apart as the two (a majority the median follows), stay confirmed
    # (mutations caught: the rule on any count of parts; a range over 0.3 of the median let through)
    pair = check_stem_depth([tree, *stem_boxes([3450, 3550])], orchard_map(), 1.0, cam, CANOPY_MM)
    assert pair["parts_spread"] < 0.05 and stem_depth_unconfirmed(pair) is None
    three = check_stem_depth([tree, *stem_boxes([2800, 3500, 3520])], orchard_map(), 1.0, cam, CANOPY_MM)
    assert three["parts_spread"] > 0.2 and stem_depth_unconfirmed(three) is None
    assert stem_depth_unconfirmed({**pair, "parts_spread": 0.25}) is not None
    assert stem_depth_unconfirmed({**pair, "parts_spread": 0.19}) is None


def test_an_unconfirmed_stem_depth_flags_the_trees_measured_values_only():
    cam = Intrinsics(F, 600.0, 850.0, 1200, 1700)
    objects = [ObjectDepth(0, "whole_tree", BOX, 0.2, None), *stem_boxes([4380, 4400, 4350]),
               ObjectDepth(20, "graft", (624.0, 1290.0, 656.0, 1340.0), 0.5, 4400.0)]
    ph = measure_tree(objects, cam)
    assert ph.trunk_diameter.flag == "measured" and ph.ground_diameter.flag == "measured"
    why = flag_unconfirmed(ph, {"stem_median_mm": 4380.0, "dense_depth_mm": 3500.0, "ratio": 1.25,
                                "matched_parts": 4})
    assert why and ph.trunk_diameter.flag == UNCONFIRMED and ph.ground_diameter.flag == UNCONFIRMED
    assert ph.trunk_diameter.value_mm is not None  # the number stays for reading
    # Mutation caught: widening the agreement to 0.8-1.25 would confirm this stem.
    assert flag_unconfirmed(measure_tree(objects, cam), {"stem_median_mm": 3850.0, "dense_depth_mm": 3500.0,
                                                         "ratio": 1.1, "matched_parts": 4}) is None
    assert stem_depth_unconfirmed({"ratio": 1.12, "stem_median_mm": 3920.0, "dense_depth_mm": 3500.0,
                                   "matched_parts": 4}) is not None


def test_unmatched_stem_boxes_take_the_maps_depth_flagged():
    # The detector's stem boxes stand, but none of them was matched: without the map the tree's depth is its
    # fruit's median (the crown's front, 3.0 m, against the stem's 3.5 m).
    # Mutation caught: leaving the boxes without a depth, or calling the map's depth "measured".
    cam = Intrinsics(F, 600.0, 850.0, 1200, 1700)
    tree = ObjectDepth(0, "whole_tree", BOX, 0.2, None)
    fruit = ObjectDepth(1, "fruit", (600.0, 400.0, 630.0, 430.0), 0.9, CANOPY_MM)
    objects = [tree, fruit, *stem_boxes([None, None, None])]
    assert measure_tree(objects, cam).tree_depth_source == "fallback:median-of-fruit"
    given, detail = depth_for_unmatched_stem(objects, orchard_map(), 1.0, cam, CANOPY_MM)
    assert detail["found"] and detail["parts"] == [10, 11, 12]
    assert all(o.match_reason == MAP_DEPTH for o in given if o.cls_name == "trunk")
    ph = measure_tree(given, cam)
    assert ph.tree_depth_mm == pytest.approx(STEM_MM, rel=0.02)
    assert ph.trunk_diameter.value_mm is not None  # the boxes' widths are still read
    assert ph.trunk_diameter.flag.startswith(f"fallback:{MAP_DEPTH}")
    assert ph.tree_height.flag != "measured" or ph.tree_height.value_mm is None
    # one matched box is enough to leave the stem as it is; so is a stem the map does not show
    mixed = [tree, fruit, *stem_boxes([3500, None, None])]
    assert depth_for_unmatched_stem(mixed, orchard_map(), 1.0, cam, CANOPY_MM) == (mixed, None)
    away = [tree, fruit, *stem_boxes([None, None], x=300.0)]
    kept, why = depth_for_unmatched_stem(away, orchard_map(), 1.0, cam, CANOPY_MM)
    assert kept == away and not why["found"]


def test_a_stem_without_a_tree_box_is_checked_in_a_box_laid_on_it():
    # No whole-tree box was detected: the stem check reads the map in a box laid on the centre stem.
    # Mutation caught: skipping the check without a tree box (the stem 25 % too far went out "measured").
    cam = Intrinsics(F, 600.0, 850.0, 1200, 1700)
    far = stem_boxes([4380, 4400, 4350])
    check = check_stem_depth(far, orchard_map(), 1.0, cam)
    assert check is not None and "x the dense map's depth" in stem_depth_unconfirmed(check)
    assert check_stem_depth(far, orchard_map(), 1.0, cam, check_without_tree_box=False) is None
