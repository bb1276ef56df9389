"""YOLOv5 loss: target assignment on a hand-made case, CIoU, one SGD step lowers the loss."""

import math

import pytest
import torch

from applepheno.errors import UserError
from applepheno.train.boxes import ciou_xywh
from applepheno.train.loss import YoloLoss
from applepheno.train.model import Model
from applepheno.train.train import DEFAULT_HYP, load_hyp, make_optimizer

IMGSZ = 256


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def assigned(level_targets):
    return sorted(zip(level_targets.image.tolist(), level_targets.anchor.tolist(),
                      level_targets.gj.tolist(), level_targets.gi.tolist()))


def test_target_assignment_hand_case():
    """One 20 x 26 px box centred at (101, 58) px in a 256 px image, worked out by hand:

    P3 (stride 8, anchors 10x13, 16x30, 33x23): the worst side ratios are 2.0, 1.25, 1.65, all < 4, so all
    three anchors match. Centre in grid units (12.625, 7.25): own cell (row 7, col 12); x fraction 0.625 >
    0.5 adds the right neighbour (7, 13); y fraction 0.25 < 0.5 adds the upper neighbour (6, 12).
    P4 (stride 16, anchors 30x61, 62x45, 59x119): ratios 2.35, 3.1 match, 119/26 = 4.58 does not. Centre
    (6.3125, 3.625): own (3, 6), left neighbour (3, 5), lower neighbour (4, 6).
    P5 (anchors 116x90 and larger): 116/20 = 5.8 > 4, no match.
    """
    anchors_px = torch.tensor([[10, 13, 16, 30, 33, 23], [30, 61, 62, 45, 59, 119],
                               [116, 90, 156, 198, 373, 326]], dtype=torch.float32).view(3, 3, 2)
    strides = torch.tensor([8.0, 16.0, 32.0]).view(3, 1, 1)
    loss = YoloLoss(anchors_px / strides, nc=4, hyp=load_hyp(DEFAULT_HYP), imgsz=IMGSZ)
    raw = [torch.zeros(1, 27, IMGSZ // s, IMGSZ // s) for s in (8, 16, 32)]
    targets = torch.tensor([[0, 2, 101 / IMGSZ, 58 / IMGSZ, 20 / IMGSZ, 26 / IMGSZ]])
    p3, p4, p5 = loss.build_targets(raw, targets)
    cells3 = [(7, 12), (7, 13), (6, 12)]
    assert assigned(p3) == sorted((0, a, gj, gi) for a in range(3) for gj, gi in cells3)
    cells4 = [(3, 6), (3, 5), (4, 6)]
    assert assigned(p4) == sorted((0, a, gj, gi) for a in range(2) for gj, gi in cells4)
    assert len(p5.image) == 0
    assert set(p3.cls.tolist()) == {2}
    # box targets are the centre relative to the assigned cell's corner (within -0.5..1.5), size in cells
    for gj, gi, bx, by in zip(p3.gj, p3.gi, p3.box[:, 0], p3.box[:, 1]):
        assert math.isclose(bx + gi, 12.625, abs_tol=1e-5) and math.isclose(by + gj, 7.25, abs_tol=1e-5)
        assert -0.5 <= bx <= 1.5 and -0.5 <= by <= 1.5
    assert torch.allclose(p4.box[:, 2:], torch.tensor([20 / 16, 26 / 16]).expand(len(p4.image), 2))
    assert torch.allclose(p4.anchor_wh[p4.anchor == 1], torch.tensor([62 / 16, 45 / 16]))


def test_ciou_values():
    box = torch.tensor([[10.0, 10.0, 4.0, 2.0]])
    assert torch.allclose(ciou_xywh(box, box), torch.ones(1), atol=1e-6)
    # same shape shifted by its width: IoU 0, centre distance 4, enclosing box 8 x 2 -> -16 / 68
    shifted = torch.tensor([[14.0, 10.0, 4.0, 2.0]])
    assert torch.allclose(ciou_xywh(shifted, box), torch.tensor([-16 / 68]), atol=1e-5)
    # same centre, same area, other aspect: IoU 1/3 ... minus the aspect penalty
    tall = torch.tensor([[10.0, 10.0, 2.0, 4.0]])
    v = 4 / math.pi**2 * (math.atan(2) - math.atan(0.5)) ** 2
    iou = 4 / 12
    assert torch.allclose(ciou_xywh(tall, box), torch.tensor([iou - v * v / (1 - iou + v)]), atol=1e-5)


def test_one_training_step_lowers_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    model = Model(nc=4, variant="n", verbose=False)
    hyp = load_hyp(DEFAULT_HYP)
    loss_fn = YoloLoss(model.anchors_grid, 4, hyp, imgsz=128)
    x = torch.rand(2, 3, 128, 128)
    targets = torch.tensor([[0, 0, 0.3, 0.4, 0.2, 0.25], [0, 2, 0.7, 0.6, 0.1, 0.3], [1, 3, 0.5, 0.5, 0.6, 0.7]])
    # a small step, as in the first iterations of the warm-up (lr ramps up from 0)
    opt = make_optimizer(model, {**hyp, "lr0": 2e-5}, hyp["weight_decay"])
    model.train()
    before, parts = loss_fn(model(x), targets)
    assert (parts > 0).all()
    opt.zero_grad()
    before.backward()
    opt.step()
    after, _ = loss_fn(model(x), targets)
    assert after.item() < before.item()


def test_stacked_sections_share_a_cell_unless_unique_cells():
    """Two 12 x 24 px trunk sections stacked 26 px apart at x = 100 px, centres y = 60 and 86 px.

    At P4 (stride 16) only the 30x61 anchor matches (62/12 > 4). Centres in grid units (6.25, 3.75) and
    (6.25, 5.375): the first takes cells (3, 6), left (3, 5) and lower (4, 6); the second (5, 6), left (5, 5)
    and upper (4, 6). Cell (4, 6), centre (6.5, 4.5), is claimed by both; the first is nearer (0.79 cells
    against 0.91), so with unique_cells only it stays there.
    """
    anchors_px = torch.tensor([[10, 13, 16, 30, 33, 23], [30, 61, 62, 45, 59, 119],
                               [116, 90, 156, 198, 373, 326]], dtype=torch.float32).view(3, 3, 2)
    strides = torch.tensor([8.0, 16.0, 32.0]).view(3, 1, 1)
    raw = [torch.zeros(1, 27, IMGSZ // s, IMGSZ // s) for s in (8, 16, 32)]
    targets = torch.tensor([[0, 2, 100 / IMGSZ, 60 / IMGSZ, 12 / IMGSZ, 24 / IMGSZ],
                            [0, 2, 100 / IMGSZ, 86 / IMGSZ, 12 / IMGSZ, 24 / IMGSZ]])
    hyp = load_hyp(DEFAULT_HYP)
    assert hyp["unique_cells"] is False  # YOLOv5's behaviour stays the paper recipe's
    shared = YoloLoss(anchors_px / strides, nc=4, hyp=hyp, imgsz=IMGSZ).build_targets(raw, targets)[1]
    cells = [(0, 0, 3, 6), (0, 0, 3, 5), (0, 0, 4, 6), (0, 0, 5, 6), (0, 0, 5, 5), (0, 0, 4, 6)]
    assert assigned(shared) == sorted(cells)
    unique = YoloLoss(anchors_px / strides, nc=4, hyp={**hyp, "unique_cells": True},
                      imgsz=IMGSZ).build_targets(raw, targets)
    assert assigned(unique[1]) == sorted(set(cells))
    at = (unique[1].gj == 4) & (unique[1].gi == 6)
    assert math.isclose(float(unique[1].box[at, 1] + 4), 3.75, abs_tol=1e-5)  # the first section's centre
    # rows stay aligned: every kept box target is one of the two centres relative to its own cell
    ys = (unique[1].box[:, 1] + unique[1].gj).tolist()
    assert sorted(round(y, 4) for y in ys) == [3.75, 3.75, 3.75, 5.375, 5.375]
    # bench.shared_cells counts the same case: 2 of the 6 P4 assignments share a cell, none once unique
    from applepheno.bench.shared_cells import shared_counts

    total, both = shared_counts(YoloLoss(anchors_px / strides, nc=4, hyp=hyp, imgsz=IMGSZ), raw, targets)
    assert (total[(1, 2)], both[(1, 2)]) == (6, 2) and both[(0, 2)] == 0
    assert shared_counts(YoloLoss(anchors_px / strides, nc=4, hyp={**hyp, "unique_cells": True}, imgsz=IMGSZ),
                         raw, targets)[1][(1, 2)] == 0
    # limited to a class list, unique_cells leaves the other classes' shared cells alone
    only = {**hyp, "unique_cells": True}
    trunk_only = YoloLoss(anchors_px / strides, nc=4, hyp={**only, "unique_cells_classes": "2"},
                          imgsz=IMGSZ).build_targets(raw, targets)[1]
    fruit_only = YoloLoss(anchors_px / strides, nc=4, hyp={**only, "unique_cells_classes": "0,1"},
                          imgsz=IMGSZ).build_targets(raw, targets)[1]
    assert assigned(trunk_only) == sorted(set(cells)) and assigned(fruit_only) == sorted(cells)
    for bad in ("trunk", "4"):
        with pytest.raises(UserError, match="unique_cells_classes"):
            YoloLoss(anchors_px / strides, nc=4, hyp={**only, "unique_cells_classes": bad}, imgsz=IMGSZ)
    # nothing is shared at P3 (sections 3 cells apart), so it is left as it was
    assert assigned(unique[0]) == assigned(YoloLoss(anchors_px / strides, nc=4, hyp=hyp,
                                                    imgsz=IMGSZ).build_targets(raw, targets)[0])
