"""The target is the tree whose stem stands nearest the centre of the view (device/measure/centre_stem.py).

Each test names the mutation of the rule that makes it fail.
"""

import pytest

from applepheno.device.geometry import Intrinsics
from applepheno.device.measure.centre_stem import (
    TREE_FROM_STEM,
    centre_stem,
    find_stems,
    one_stem,
    recentre_target,
    tree_from_stem,
)
from applepheno.device.measure.phenotypes import ObjectDepth, lean_of, select_target

CAM = Intrinsics(3000.0, 1736.0, 2312.0, 3472, 4624)


def stem(first: int, x: float, depths: list[float | None], cls: str = "trunk") -> list[ObjectDepth]:
    """A column of trunk boxes, 40 px wide, stacked upwards from row 3000."""
    return [ObjectDepth(first + k, cls, (x - 20, 3000 - 80 * (k + 1), x + 20, 3000 - 80 * k), 0.5, d)
            for k, d in enumerate(depths)]


def tree(index: int, x1: float, x2: float, score: float = 0.03) -> ObjectDepth:
    return ObjectDepth(index, "whole_tree", (x1, 300.0, x2, 3100.0), score, None)


def test_stems_are_columns_of_boxes():
    objs = stem(0, 700, [4000, 4100, 3900]) + stem(10, 1700, [4200, None])
    stems = find_stems(objs)
    assert [round(s.x_px) for s in stems] == [700, 1700]
    assert stems[0].parts == (0, 1, 2) and stems[0].depth_mm == 4000
    assert stems[1].depth_mm is None  # one match is not enough to place a stem


def test_a_box_around_the_neighbour_is_moved_onto_the_centre_stem():
    # The detector's only whole-tree box holds the left neighbour's stem; the target's stands at the centre.
    # Mutation caught: taking the stem inside the box (or the first stem found) instead of the central one.
    objs = stem(0, 700, [4000, 4100, 3900]) + stem(10, 1710, [4200, 4150, 4300]) + [tree(20, 60, 1530)]
    assert select_target(objs, CAM)[-1].index == 20
    kept, detail = recentre_target(objs, CAM)
    box = next(o for o in kept if o.cls_name == "whole_tree").box
    assert box[0] <= 1710 <= box[2]
    assert abs((box[2] - box[0]) - 1470) < 1e-6  # the box keeps its size: neighbours in a row are alike
    assert round(detail["centre_stem"]["x_px"]) == 1710 and detail["detected_box_px"][0] == 60
    target = select_target(kept, CAM)
    assert {o.index for o in target if o.cls_name == "trunk"} == {10, 11, 12}


def test_a_stem_of_the_row_behind_is_not_the_target():
    # The back row's stem stands nearer the centre (seen through a gap), at twice the depth.
    # Mutation caught: leaving out the near-row test.
    objs = stem(0, 1740, [8200, 8000, 8100]) + stem(10, 2150, [4000, 4100, 3900]) + [tree(20, 2300, 3400)]
    assert centre_stem(find_stems(objs), CAM).x_px == 2150
    kept, detail = recentre_target(objs, CAM)
    box = next(o for o in kept if o.cls_name == "whole_tree").box
    assert abs((box[0] + box[2]) / 2 - 2150) < 1e-6  # centred on the near row's stem
    assert detail is not None


def test_one_mismatched_part_does_not_put_the_target_behind():
    # The target's stem has a single matched part, and that match is wrong (9 m).
    # Mutation caught: giving a stem the depth of a single match (MIN_MATCHED = 1).
    objs = stem(0, 700, [4000, 4100, 3900]) + stem(10, 1760, [9100, None, None]) + [tree(20, 60, 1530)]
    assert centre_stem(find_stems(objs), CAM).x_px == 1760


def test_a_box_that_holds_the_centre_stem_is_left_alone():
    # Mutation caught: moving the box whenever its centre is off the stem.
    objs = stem(0, 1700, [4000, 4100]) + [tree(20, 1000, 2500, 0.9)]
    kept, detail = recentre_target(objs, CAM)
    assert detail is None and kept == objs


def test_no_stem_near_the_centre_moves_nothing():
    # Only the neighbours' stems were detected, a spacing away: the target's own was missed.
    # Mutation caught: dropping the CENTRE_SPAN limit (the box would move onto a neighbour).
    objs = stem(0, 400, [4000, 4100]) + stem(10, 3100, [4000, 4050]) + [tree(20, 1000, 2500)]
    assert centre_stem(find_stems(objs), CAM) is None
    assert recentre_target(objs, CAM) == (objs, None)


def test_another_detected_box_that_holds_the_stem_is_taken_as_it_is():
    # Two boxes: the more confident one around the neighbour, a weaker one around the target.
    objs = stem(0, 700, [4000, 4100]) + stem(10, 1720, [4100, 4000]) + [tree(20, 60, 1400, 0.3),
                                                                         tree(21, 1200, 2600, 0.05)]
    kept, detail = recentre_target(objs, CAM)
    trees = [o for o in kept if o.cls_name == "whole_tree"]
    assert [o.index for o in trees] == [21] and trees[0].box == (1200, 300.0, 2600, 3100.0)
    assert detail["set_aside"] == [20]


def test_without_any_tree_box_one_is_laid_on_the_centre_stem():
    # Mutation caught: leaving the tree without a box (no height), or spanning it over the neighbours' stems.
    objs = stem(0, 700, [4000, 4100, 3900]) + stem(10, 1710, [4200, 4150, 4300]) + stem(20, 2750, [4100, 4000])
    kept, detail = tree_from_stem(objs, CAM)
    laid = next(o for o in kept if o.cls_name == "whole_tree")
    x1, y1, x2, y2 = laid.box
    assert laid.match_reason == TREE_FROM_STEM and detail["centre_stem"]["x_px"] == 1710
    assert y1 == 0.0 and y2 == 3000.0  # from the image's top to the stem's lowest box
    assert x1 == pytest.approx((700 + 1710) / 2) and x2 == pytest.approx((1710 + 2750) / 2)  # half-way
    assert {o.index for o in select_target(kept, CAM) if o.cls_name == "trunk"} == {10, 11, 12}
    # alone in the row: 750 mm either side at the stem's depth
    alone, _ = tree_from_stem(stem(10, 1710, [4200, 4150, 4300]), CAM)
    box = alone[-1].box
    assert box[2] - box[0] == pytest.approx(2 * 750.0 * CAM.focal_px / 4200.0)
    # a detected box, however poor, is not replaced here
    assert tree_from_stem(objs + [tree(30, 60, 1530)], CAM)[1] is None


def test_a_height_on_a_laid_box_is_flagged():
    from applepheno.device.measure.phenotypes import measure_tree

    objs = stem(0, 1710, [4200, 4150, 4300])
    kept, _ = tree_from_stem(objs, CAM)
    # Mutation caught: the height of a box the detector never drew going out `measured`.
    assert measure_tree(kept, CAM).tree_height.flag == "fallback:tree-from-stem"


def test_a_neighbours_stem_in_a_wide_tree_box_is_dropped():
    # A wide whole-tree box holds the target's stem at the centre and a neighbour's, at the same depth, to
    # its left. Mixed in, the two lowest trunk boxes are side by side and the lean comes out horizontal.
    # Mutation caught: keeping every column of the box, or keeping the column with the most parts.
    objs = (stem(0, 560, [4200, 4250, 4300, 4180]) + stem(10, 1740, [4300, None]) + [tree(20, 300, 3200, 0.6)])
    trunks = [o for o in select_target(objs, CAM) if o.cls_name == "trunk"]
    assert lean_of(trunks)[0] > 80
    kept, detail = one_stem(objs, CAM)
    trunks = [o for o in select_target(kept, CAM) if o.cls_name == "trunk"]
    assert {o.index for o in trunks} == {10, 11}
    assert lean_of(trunks)[0] < 1
    assert {d["index"] for d in detail["dropped"]} == {0, 1, 2, 3} and round(detail["kept"]["x_px"]) == 1740
    assert any(o.index == 20 for o in kept)  # the tree box stays


def test_one_column_drops_nothing():
    objs = stem(0, 1740, [4200, 4250, 4300]) + [tree(20, 300, 3200, 0.6)]
    kept, detail = one_stem(objs, CAM)
    assert detail is None and len(kept) == len(objs)
