"""The YOLOv5 loss: shape-ratio anchor matching with neighbouring cells, CIoU box, BCE objectness and class.

Constants follow Ultralytics YOLOv5 (utils/loss.py, data/hyps/hyp.scratch-low.yaml, train.py):
  * a target matches an anchor when max(w/aw, aw/w, h/ah, ah/h) < anchor_t (4.0);
  * besides its own cell a target is assigned to the two neighbouring cells nearest its centre (offset 0.5
    on each axis, so each target lands on 3 cells), which the (2*sigmoid - 0.5) xy decode can reach;
  * box loss 1 - CIoU; objectness target = CIoU clamped at 0 (gr = 1.0 IoU ratio); BCE with logits;
  * per-level objectness weights balance = [4.0, 1.0, 0.4] for P3, P4, P5;
  * gains box 0.05 * 3/nl, cls 0.5 * nc/80 * 3/nl, obj 1.0 * (imgsz/640)^2 * 3/nl;
  * the total is multiplied by the batch size (the losses are means), like YOLOv5.

One departure, off unless hyp `unique_cells` is set: YOLOv5 lets two targets claim the same prediction (cell
and anchor of a level) and trains it towards both, i.e. towards a box between them. The paper's trunk is a
stack of 2:1 sections about one P4 cell apart, so 41 % of the trunk's P4 assignments on the simulator set are
shared (8 % at P3; fruit 5-10 %; bench/shared_cells.py). With `unique_cells` a shared prediction keeps only
the target whose centre is nearest the cell's centre; hyp `unique_cells_classes` ("2" for the trunk)
limits that to the listed class ids.

Partly labelled images (`labelled`, from data.yaml's `partial_labels`): a real photo labelled for fruit only
may show an unlabelled trunk. Its cells are still trained as positives where a labelled box is assigned,
but elsewhere the "no object here" objectness loss is weighted by the share of the prediction's own class
belief that falls on the labelled classes (detached). A cell that reads as fruit is pushed down as in a fully
labelled image; a cell that reads as trunk costs nothing, so the real photos cannot teach that trunks, grafts
and trees are background. Fully labelled images get weight 1 everywhere, the plain YOLOv5 loss.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn

from applepheno.errors import UserError
from applepheno.train.boxes import ciou_xywh

NEIGHBOUR_OFFSET = 0.5
GR = 1.0  # objectness target = (1 - gr) + gr * IoU


@dataclass
class LevelTargets:
    """Targets assigned to one detection level; all tensors have one row per (target, anchor, cell)."""

    image: torch.Tensor  # image index in the batch
    anchor: torch.Tensor  # anchor index 0..na-1
    gj: torch.Tensor  # cell row
    gi: torch.Tensor  # cell column
    box: torch.Tensor  # (n, 4) x, y offset from the cell corner and w, h, in grid units
    cls: torch.Tensor  # class id
    anchor_wh: torch.Tensor  # (n, 2) the anchor's w, h in grid units


class YoloLoss:
    def __init__(self, anchors_grid: torch.Tensor, nc: int, hyp: dict, imgsz: int):
        """anchors_grid: (nl, na, 2) anchors in grid units of their level (Model.anchors_grid)."""
        self.anchors = anchors_grid
        self.nl, self.na = anchors_grid.shape[:2]
        self.nc = nc
        self.anchor_t = float(hyp.get("anchor_t", 4.0))
        # a hyp dict from before the key existed trains as it did then
        self.unique_cells = bool(hyp.get("unique_cells", False))
        # empty: every class. A class list lets an A/B tell the trunk's effect from the fruit's (ab_unique_cells_trunk)
        ids = _class_ids(str(hyp.get("unique_cells_classes", "") or ""), nc)
        self.unique_classes = None if ids is None else torch.tensor(ids, device=anchors_grid.device)
        self.balance = {3: [4.0, 1.0, 0.4]}.get(self.nl, [4.0, 1.0, 0.25, 0.06, 0.02])
        level_scale = 3 / self.nl
        self.box_gain = float(hyp.get("box", 0.05)) * level_scale
        self.cls_gain = float(hyp.get("cls", 0.5)) * nc / 80 * level_scale
        self.obj_gain = float(hyp.get("obj", 1.0)) * (imgsz / 640) ** 2 * level_scale
        eps = float(hyp.get("label_smoothing", 0.0))
        self.cls_pos, self.cls_neg = 1.0 - 0.5 * eps, 0.5 * eps
        dev = anchors_grid.device
        cls_pw = torch.tensor([float(hyp.get("cls_pw", 1.0))], device=dev)
        obj_pw = torch.tensor([float(hyp.get("obj_pw", 1.0))], device=dev)
        self.bce_cls = nn.BCEWithLogitsLoss(pos_weight=cls_pw)
        self.bce_obj = nn.BCEWithLogitsLoss(pos_weight=obj_pw)
        self.obj_pw = obj_pw

    def __call__(self, raw: list[torch.Tensor], targets: torch.Tensor, labelled: torch.Tensor | None = None,
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """raw: the model's head maps; targets: (n, 6) rows of image, class, x, y, w, h (normalised);
        labelled: optional (batch, nc) bool, the classes each image's labels cover (None: all).

        Returns the loss to backpropagate (scaled by batch size) and the detached (box, obj, cls) parts.
        """
        if labelled is not None and bool(labelled.all()):
            labelled = None
        dev = raw[0].device
        lbox, lobj, lcls = (torch.zeros(1, device=dev) for _ in range(3))
        assigned = self.build_targets(raw, targets)
        bs = raw[0].shape[0]
        for level, (r, t) in enumerate(zip(raw, assigned)):
            _, _, ny, nx = r.shape
            p = r.view(bs, self.na, 5 + self.nc, ny, nx).permute(0, 1, 3, 4, 2)
            tobj = torch.zeros(p.shape[:4], dtype=p.dtype, device=dev)
            n = len(t.image)
            if n:
                ps = p[t.image, t.anchor, t.gj, t.gi].float()
                pxy = ps[:, :2].sigmoid() * 2 - 0.5
                pwh = (ps[:, 2:4].sigmoid() * 2) ** 2 * t.anchor_wh
                iou = ciou_xywh(torch.cat((pxy, pwh), 1), t.box)
                lbox += (1.0 - iou).mean()
                tobj[t.image, t.anchor, t.gj, t.gi] = ((1.0 - GR) + GR * iou.detach().clamp(0)).to(tobj.dtype)
                if self.nc > 1:  # a single class is decided by objectness alone
                    tcls = torch.full_like(ps[:, 5:], self.cls_neg)
                    tcls[torch.arange(n, device=dev), t.cls] = self.cls_pos
                    lcls += self.bce_cls(ps[:, 5:], tcls)
            if labelled is None:
                lobj += self.bce_obj(p[..., 4].float(), tobj.float()) * self.balance[level]
            else:
                weight = self.background_weight(p, labelled.to(dev))
                if n:
                    weight[t.image, t.anchor, t.gj, t.gi] = 1.0
                bce = nn.functional.binary_cross_entropy_with_logits(
                    p[..., 4].float(), tobj.float(), reduction="none", pos_weight=self.obj_pw)
                lobj += (bce * weight).mean() * self.balance[level]
        lbox, lobj, lcls = lbox * self.box_gain, lobj * self.obj_gain, lcls * self.cls_gain
        return (lbox + lobj + lcls) * bs, torch.cat((lbox, lobj, lcls)).detach()

    def background_weight(self, p: torch.Tensor, labelled: torch.Tensor) -> torch.Tensor:
        """(bs, na, ny, nx) weight of each cell's background objectness loss: the share of its class belief on
        the image's labelled classes (1 for a fully labelled image)."""
        with torch.no_grad():
            if self.nc == 1:
                return labelled[:, 0].float().view(-1, 1, 1, 1).expand(p.shape[:4]).clone()
            belief = p[..., 5:].float().sigmoid()
            mask = labelled.float().view(labelled.shape[0], 1, 1, 1, -1)
            return (belief * mask).sum(-1) / belief.sum(-1).clamp_min(1e-9)

    def build_targets(self, raw: list[torch.Tensor], targets: torch.Tensor) -> list[LevelTargets]:
        dev = targets.device
        nt = targets.shape[0]
        anchor_idx = torch.arange(self.na, device=dev).float().view(self.na, 1).repeat(1, nt)
        # (na, nt, 7): every target once per anchor, with the anchor index appended
        t_all = torch.cat((targets.repeat(self.na, 1, 1), anchor_idx[..., None]), 2)
        g = NEIGHBOUR_OFFSET
        # own cell, then left, up, right, down (in that order the offsets are subtracted from the centre)
        offsets = torch.tensor([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]], device=dev).float() * g
        out = []
        for level, r in enumerate(raw):
            ny, nx = r.shape[-2:]
            anchors = self.anchors[level].to(dev)
            gain = torch.ones(7, device=dev)
            gain[2:6] = torch.tensor([nx, ny, nx, ny], device=dev, dtype=torch.float32)
            t = t_all * gain  # xywh in grid units
            if nt:
                ratio = t[..., 4:6] / anchors[:, None]
                t = t[torch.max(ratio, 1 / ratio).max(2)[0] < self.anchor_t]
                gxy = t[:, 2:4]
                gxy_inv = gain[[2, 3]] - gxy
                # a neighbour is used when the centre lies in the near half of the cell, not on the border
                left, up = ((gxy % 1 < g) & (gxy > 1)).T
                right, down = ((gxy_inv % 1 < g) & (gxy_inv > 1)).T
                pick = torch.stack((torch.ones_like(left), left, up, right, down))
                t = t.repeat((5, 1, 1))[pick]
                off = (torch.zeros_like(gxy)[None] + offsets[:, None])[pick]
            else:
                t = t_all[0]
                off = torch.zeros_like(t[:, 2:4])
            gxy, gwh = t[:, 2:4], t[:, 4:6]
            gij = (gxy - off).long()
            gi, gj = gij[:, 0].clamp(0, nx - 1), gij[:, 1].clamp(0, ny - 1)
            a = t[:, 6].long()
            b = t[:, 0].long()
            if self.unique_cells and len(t):
                key = ((b * self.na + a) * ny + gj) * nx + gi
                if self.unique_classes is not None:  # a row of another class gets a key of its own, so it stays
                    chosen = torch.isin(t[:, 1].long(), self.unique_classes.to(dev))
                    key = torch.where(chosen, key, -1 - torch.arange(len(t), device=dev))
                keep = _nearest_per_cell(key, (gxy - torch.stack((gi, gj), 1) - 0.5).square().sum(1))
                t, gxy, gwh, gi, gj, a, b = t[keep], gxy[keep], gwh[keep], gi[keep], gj[keep], a[keep], b[keep]
            out.append(LevelTargets(
                image=b, anchor=a, gj=gj, gi=gi,
                box=torch.cat((gxy - torch.stack((gi, gj), 1), gwh), 1),
                cls=t[:, 1].long(), anchor_wh=anchors[a],
            ))
        return out


def _class_ids(spec: str, nc: int) -> list[int] | None:
    """'2' or '0,2' -> class ids; '' -> None (every class)."""
    if not spec.strip():
        return None
    try:
        ids = [int(c) for c in spec.split(",") if c.strip()]
    except ValueError:
        raise UserError(f"hyp unique_cells_classes={spec!r}: expected comma-separated class ids") from None
    if any(not 0 <= c < nc for c in ids):
        raise UserError(f"hyp unique_cells_classes={spec!r}: class ids run from 0 to {nc - 1}")
    return ids


def _nearest_per_cell(key: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
    """Indices that keep, for each distinct key, the row of smallest dist (ties: the first row)."""
    order = torch.argsort(dist, stable=True)
    uniq, inverse = torch.unique(key[order], return_inverse=True)
    pos = torch.arange(len(order), device=key.device)
    first = torch.full((len(uniq),), len(order), device=key.device, dtype=pos.dtype)
    first = first.scatter_reduce(0, inverse, pos, reduce="amin")
    return torch.sort(order[first]).values
