"""The tree's top from the stereo pair: sky, hills behind and a trellis wire above a tree at the stem's depth."""

from __future__ import annotations

import cv2
import numpy as np

from applepheno.device.measure.tree_top import TopOptions, find_tree_top

H, W = 640, 400
TREE_TOP = 260  # first row of the tree's canopy
D_TREE, D_HILLS = 12, 2  # disparities (px): the tree and its trellis wire; the hills far behind
DOWN = (0.0, 1.0)  # vertically stacked cameras: the second image's content sits d px higher


def _texture(seed: int) -> np.ndarray:
    small = np.random.default_rng(seed).random((H // 6, W // 6)).astype(np.float32)
    return cv2.GaussianBlur(cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC), (0, 0), 1.0) * 200 + 20


def _scene(wire: bool = True, hills: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Main and second image, layer by layer from the back, each layer moved by its own disparity."""
    rows = np.arange(H)[:, None]
    cols = np.arange(W)[None, :]
    layers = [  # (texture, mask, disparity)
        (_texture(1), np.broadcast_to((rows >= 180) & (rows < 330), (H, W)), D_HILLS),
        (_texture(2), (rows >= TREE_TOP) & (cols >= 100) & (cols < 300), D_TREE),
    ][0 if hills else 1:]
    if wire:
        layers.append((np.full((H, W), 30.0, np.float32), np.broadcast_to(np.abs(rows - 120) <= 1, (H, W)), D_TREE))
    out = []
    for shift in (False, True):
        img = np.full((H, W), 200.0, np.float32)  # sky
        for tex, mask, d in layers:
            if shift:
                tex, mask = np.roll(tex, -d, axis=0), np.roll(mask, -d, axis=0)
            img = np.where(mask, tex, img)
        out.append(cv2.cvtColor(img.clip(0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR))
    return out[0], out[1]


BOX = (80.0, 60.0, 320.0, 620.0)  # a loose whole-tree box: 200 px of sky and the wire above the canopy


def test_top_is_the_first_row_at_the_stem_disparity():
    main, second = _scene()
    top = find_tree_top(main, second, BOX, D_TREE, DOWN, 0.5, 40.0)
    assert top.y_px is not None and top.patch_px == 24
    # the row found overlaps the canopy's first rows: within one patch above the canopy, never below it
    assert TREE_TOP - top.patch_px < top.y_px <= TREE_TOP
    assert top.matches_tried > 0


def test_the_wire_is_not_the_top_and_the_line_check_is_why():
    main, second = _scene()
    top = find_tree_top(main, second, BOX, D_TREE, DOWN, 0.5, 40.0, TopOptions(min_corner_ratio=0.0))
    assert top.y_px is not None and abs(top.y_px + top.patch_px / 2 - 120) < top.patch_px  # stopped at the wire


def test_nothing_at_the_stem_disparity_leaves_the_box_alone():
    main, second = _scene(wire=False)
    top = find_tree_top(main, second, BOX, 30.0, DOWN, 0.5, 40.0)  # the stem is said to be much nearer
    assert top.y_px is None and "no row" in top.reason
    flat = np.full((H, W, 3), 200, np.uint8)
    top = find_tree_top(flat, flat, BOX, D_TREE, DOWN, 0.5, 40.0)
    assert top.y_px is None and top.matches_tried == 0  # sky only: nothing worth a match


def test_the_fine_top_finds_the_canopys_first_row_under_sky():
    """The half-step scan stops up to half a patch above the canopy; its "edge" refinement finds the first
    textured row of the patches that matched."""
    main, second = _scene(wire=False, hills=False)
    box = (80.0, 70.0, 320.0, 620.0)  # box height 550: 24 px patches, half steps of 12 from row 70
    coarse = find_tree_top(main, second, box, D_TREE, DOWN, 0.5, 40.0, TopOptions(fine=""))
    scan = find_tree_top(main, second, box, D_TREE, DOWN, 0.5, 40.0, TopOptions(fine="scan"))
    edge = find_tree_top(main, second, box, D_TREE, DOWN, 0.5, 40.0, TopOptions(fine="edge"))
    assert TREE_TOP - coarse.y_px >= 6  # the grid's own offset from the canopy
    assert coarse.y_px <= scan.y_px <= TREE_TOP  # eighths of a patch, never past the canopy
    assert abs(edge.y_px - TREE_TOP) <= 3  # the blur and the Sobel spread the sky-to-leaf step by ~3 rows


def test_the_fine_top_never_rises_above_the_scans_row():
    """Hills behind the crown are texture too: the edge then sits at the patch's first row, not above it."""
    main, second = _scene(wire=False)
    coarse = find_tree_top(main, second, BOX, D_TREE, DOWN, 0.5, 40.0, TopOptions(fine=""))
    edge = find_tree_top(main, second, BOX, D_TREE, DOWN, 0.5, 40.0, TopOptions(fine="edge"))
    assert coarse.y_px <= edge.y_px <= TREE_TOP
