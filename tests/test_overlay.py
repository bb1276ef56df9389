"""The overlay's text: drawn once, on a backing box, at a size that follows the image."""

from __future__ import annotations

import numpy as np

from applepheno.device.measure.overlay import draw_label


def test_label_is_drawn_once_on_a_backing_box():
    img = np.full((200, 400, 3), 180, np.uint8)
    h = draw_label(img, "trunk: 30 mm (measured)", 20, 60, 0.8, (255, 255, 255))
    changed = np.argwhere(np.any(img != 180, axis=2))
    y0, x0 = changed.min(0)
    y1, x1 = changed.max(0)
    assert y1 - y0 + 1 == h  # once: a second copy a little apart would spill out of the one box
    box = img[y0:y1 + 1, x0:x1 + 1]
    assert np.median(box) < 100  # the backing darkens the background behind the text
    white = np.all(box > 230, axis=2)
    assert white.sum() > 50  # the text itself, in its colour


def test_label_size_follows_the_scale():
    small, large = (np.full((300, 1200, 3), 90, np.uint8) for _ in range(2))
    h_small = draw_label(small, "height: 2141 mm", 10, 100, 0.5, (255, 255, 255))
    h_large = draw_label(large, "height: 2141 mm", 10, 200, 1.5, (255, 255, 255))
    assert 2.3 < h_large / h_small < 3.7


def test_the_moved_target_box_and_the_found_stem_are_drawn():
    from applepheno.device.measure.overlay import COLOURS, draw_overlay

    value = {"value_mm": None, "flag": "missing"}
    result = {"detections": [], "phenotypes": {"fruits": [], "trunk_diameter": value, "ground_diameter": value,
                                               "tree_height": value, "tree_depth_mm": None},
              "centre_stem": {"box_px": [500.0, 100.0, 900.0, 700.0]},
              "stem_from_depth": {"trunk_box_main_px": [680.0, 500.0, 720.0, 600.0]}}
    img = draw_overlay(np.zeros((800, 1200, 3), np.uint8), result, 1.0)
    for (x, y), colour in (((500, 400), COLOURS["whole_tree"]), ((680, 550), COLOURS["trunk"])):
        assert tuple(int(v) for v in img[y, x]) == colour  # a box edge in its class's colour
    plain = draw_overlay(np.zeros((800, 1200, 3), np.uint8), {**result, "centre_stem": None,
                                                              "stem_from_depth": None}, 1.0)
    assert not plain[400, 500].any()


def test_a_fruit_is_drawn_with_the_rim_its_size_came_from():
    from applepheno.device.measure.overlay import draw_overlay

    value = {"value_mm": None, "flag": "missing"}
    rim = {"value_mm": 80.0, "flag": "measured", "size_from": "outline", "outline_px": [600.0, 400.0, 200.0, 160.0]}
    fruit = {"index": 0, "box": [480.0, 300.0, 720.0, 500.0], "horizontal": rim, "vertical": {**rim, "value_mm": 64.0}}
    result = {"detections": [{"class": "fruit", "box_main_px": fruit["box"], "match": None, "depth_mm": None}],
              "phenotypes": {"fruits": [fruit], "trunk_diameter": value, "ground_diameter": value,
                             "tree_height": value, "tree_depth_mm": None}}
    img = draw_overlay(np.zeros((800, 1200, 3), np.uint8), result, 1.0)
    assert (img[400, 697:704] > 200).all(axis=1).any()  # the rim's right end, in white, inside the box
    boxed = {**fruit, "horizontal": {**rim, "outline_px": None}, "vertical": {**rim, "outline_px": None}}
    plain = draw_overlay(np.zeros((800, 1200, 3), np.uint8), {**result, "phenotypes": {
        **result["phenotypes"], "fruits": [boxed]}}, 1.0)
    assert not (plain[400, 697:704] > 200).all(axis=1).any()
