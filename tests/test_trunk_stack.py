"""Trunk stack re-tiling: evenly spaced sections from the graft-pinned box, scored boxes kept for recall."""

from __future__ import annotations

import numpy as np

from applepheno.device.detect.trunk_stack import TrunkStackSettings, retile_trunks, stacks
from applepheno.train.metrics import box_iou_np, compute_metrics

TRUNK = 2
H = 30.0  # section box height (px)
PITCH = 0.8 * H  # the labels' section spacing over their box height


def _sections(x0: float, bottom: float, n: int, w: float = 14.0) -> np.ndarray:
    y2 = bottom - PITCH * np.arange(n)
    return np.stack([np.full(n, x0), y2 - H, np.full(n, x0 + w), y2], 1)


def _grid_detections(sections: np.ndarray, step: float = 13.0) -> tuple[np.ndarray, np.ndarray]:
    """What the detector does: one box per grid cell up the stem, similar scores; the lowest one, pinned by the
    graft, sits right and scores best."""
    bottom, top = sections[:, 3].max(), sections[:, 1].min()
    y2 = bottom - step * np.arange(int((bottom - top - H) / step) + 1)
    boxes = np.stack([np.full(len(y2), sections[0, 0]), y2 - H, np.full(len(y2), sections[0, 2]), y2], 1)
    rng = np.random.default_rng(0)
    scores = rng.uniform(0.5, 0.7, len(y2))
    scores[0] = 0.9
    return boxes, scores


def test_stacks_separate_two_trunks_and_a_stray_box():
    a = _sections(100, 500, 5)
    b = _sections(300, 480, 4)
    stray = np.array([[100.0, 100.0, 114.0, 130.0]])  # far above the first trunk
    groups = stacks(np.concatenate([a, b, stray]))
    assert sorted(len(g) for g in groups) == [1, 4, 5]
    assert {tuple(g) for g in groups} >= {tuple(range(5)), tuple(range(5, 9))}


def test_retiled_sections_land_on_the_labels_and_rank_first():
    labels = _sections(100, 500, 7)
    boxes, scores = _grid_detections(labels)
    classes = np.full(len(boxes), TRUNK)
    assert len(boxes) > 1.5 * len(labels)  # about two boxes per section: the case re-tiling is for

    out_b, out_s, out_c = retile_trunks(boxes, scores, classes, TRUNK, TrunkStackSettings(alternate=0.0))
    new = out_b[len(boxes):]
    assert len(new) == len(labels)
    assert box_iou_np(labels, new).max(1).min() > 0.9
    # the detector's own boxes stay, below the sections that replace them
    assert np.allclose(out_b[:len(boxes)], boxes) and out_s[len(boxes):].min() > out_s[:len(boxes)].max()
    gt = np.c_[np.full(len(labels), TRUNK), labels]
    raw_ap = compute_metrics([(np.c_[boxes, scores, classes], gt)], ["f", "g", "trunk", "w"]).ap[TRUNK, 0]
    new_ap = compute_metrics([(np.c_[out_b, out_s, out_c], gt)], ["f", "g", "trunk", "w"]).ap[TRUNK, 0]
    assert new_ap > 0.99 > raw_ap


def test_other_classes_weak_and_lone_boxes_pass_unchanged():
    boxes = np.array([[0.0, 0, 10, 10], [100, 470, 114, 500], [200, 400, 214, 430], [200, 377, 214, 407]])
    scores = np.array([0.9, 0.8, 0.3, 0.35])  # fruit; a lone trunk box; two trunk boxes under min_score
    classes = np.array([0, TRUNK, TRUNK, TRUNK])
    out_b, out_s, out_c = retile_trunks(boxes, scores, classes, TRUNK, TrunkStackSettings(min_score=0.4))
    assert np.array_equal(out_b, boxes) and np.array_equal(out_s, scores) and np.array_equal(out_c, classes)
    empty = np.zeros((0, 4))
    assert len(retile_trunks(empty, np.zeros(0), np.zeros(0, int), TRUNK)[0]) == 0


def test_leaning_stack_follows_its_boxes_across():
    labels = _sections(100, 500, 6)
    lean_px = 6.0 * np.arange(6)  # each section 6 px further right
    labels[:, [0, 2]] += lean_px[:, None]
    boxes, scores = _grid_detections(labels)  # upright grid boxes at the bottom section's x, then leant
    frac = (labels[:, 3].max() - boxes[:, 3]) / PITCH
    boxes[:, [0, 2]] += 6.0 * frac[:, None]
    out_b, _, _ = retile_trunks(boxes, scores, np.full(len(boxes), TRUNK), TRUNK)
    new = out_b[len(boxes):]
    centre = (new[:, 0] + new[:, 2]) / 2
    assert np.all(np.diff(centre[np.argsort(-new[:, 3])]) > 0)  # higher sections sit further right
    assert box_iou_np(labels, new).max(1).min() > 0.6


def test_validation_and_bench_apply_it_by_class_name():
    from applepheno.bench.trunk_stack import trunk_ap
    from applepheno.train.val import apply_trunk_stack

    labels = _sections(100, 500, 7)
    boxes, scores = _grid_detections(labels)
    det = np.c_[boxes, scores, np.full(len(boxes), TRUNK)]
    names = ["fruit", "graft", "trunk", "whole_tree"]
    assert np.array_equal(apply_trunk_stack(det, ["a", "b", "c", "d"], TrunkStackSettings()), det)  # no trunk
    assert np.array_equal(apply_trunk_stack(det, names, None), det)
    assert len(apply_trunk_stack(det, names, TrunkStackSettings(alternate=0.0))) == len(det) + len(labels)
    pairs = [(det, np.c_[np.full(len(labels), TRUNK), labels])]
    assert trunk_ap(pairs, names, TrunkStackSettings())[0] > 0.99 > trunk_ap(pairs, names, None)[0]


def test_alternative_lattices_rank_under_the_first_and_catch_a_pitch_it_misjudged():
    labels = _sections(100, 500, 9)
    boxes, scores = _grid_detections(labels)
    boxes[1:, 1] -= 3.0  # boxes 10 % taller than the labels: the first lattice's pitch is 10 % long
    classes = np.full(len(boxes), TRUNK)
    first = retile_trunks(boxes, scores, classes, TRUNK, TrunkStackSettings(alternate=0.0))
    out_b, out_s, _ = retile_trunks(boxes, scores, classes, TRUNK)
    n_first = len(first[0]) - len(boxes)
    assert np.allclose(out_b[:len(first[0])], first[0])  # the first lattice comes first, unchanged
    alt_b, alt_s = out_b[len(first[0]):], out_s[len(first[0]):]
    assert len(alt_b) > 0 and alt_s.max() < first[1][len(boxes):].max()
    assert box_iou_np(alt_b, out_b[len(boxes):len(first[0])]).max() < TrunkStackSettings().alternate_iou
    # with the pitch off by 10 %, the top sections drift off the labels; the shorter-pitch lattice finds them
    hit = lambda b: int((box_iou_np(labels, b).max(1) >= 0.5).sum())  # noqa: E731
    assert hit(out_b[len(boxes):]) > hit(out_b[len(boxes):len(boxes) + n_first])
    gt = np.c_[np.full(len(labels), TRUNK), labels]
    ap = lambda o: compute_metrics([(np.c_[o[0], o[1], o[2]], gt)], ["f", "g", "trunk", "w"]).ap[TRUNK, 0]  # noqa: E731
    assert ap(retile_trunks(boxes, scores, classes, TRUNK)) > ap(first)


def test_a_graft_box_can_start_the_lattice_when_the_lowest_trunk_box_is_off():
    labels = _sections(100, 500, 6)
    boxes, scores = _grid_detections(labels)
    boxes[0, [1, 3]] -= 0.3 * PITCH  # the graft-pinned box sits a third of a pitch high
    offset = 0.29
    graft = np.array([[96.0, 500 - offset * PITCH, 118.0, 500 - offset * PITCH + 25.0]])
    allb = np.concatenate([boxes, graft])
    cls = np.r_[np.full(len(boxes), TRUNK), 1]
    sc = np.r_[scores, 0.9]
    s = TrunkStackSettings(graft_offset=offset, alternate=0.0)
    own = retile_trunks(allb, sc, cls, TRUNK, TrunkStackSettings(alternate=0.0), graft_cls=1)[0][len(allb):]
    anchored = retile_trunks(allb, sc, cls, TRUNK, s, graft_cls=1)[0][len(allb):]
    unpaired = retile_trunks(allb, sc, cls, TRUNK, s)[0][len(allb):]  # no graft class given: trunk start
    assert box_iou_np(labels, anchored).max(1).min() > 0.9
    assert box_iou_np(labels, own).max(1).min() < 0.7
    assert np.allclose(unpaired, own)
    far = graft.copy()
    far[:, [0, 2]] += 200.0  # a graft box of another tree does not anchor this stack
    moved = retile_trunks(np.concatenate([boxes, far]), sc, cls, TRUNK, s, graft_cls=1)[0][len(allb):]
    assert np.allclose(moved, own)
