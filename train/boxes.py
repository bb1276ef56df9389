"""Box geometry in torch: format conversions, pairwise IoU, CIoU. Boxes are px unless said otherwise."""

from __future__ import annotations

import math

import torch


def xywh_to_xyxy(b: torch.Tensor) -> torch.Tensor:
    xy, wh = b[..., :2], b[..., 2:4]
    return torch.cat((xy - wh / 2, xy + wh / 2), -1)


def xyxy_to_xywh(b: torch.Tensor) -> torch.Tensor:
    return torch.cat(((b[..., :2] + b[..., 2:4]) / 2, b[..., 2:4] - b[..., :2]), -1)


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise IoU of xyxy boxes: (N, 4) x (M, 4) -> (N, M)."""
    area_a = (a[:, 2] - a[:, 0]).clamp(0) * (a[:, 3] - a[:, 1]).clamp(0)
    area_b = (b[:, 2] - b[:, 0]).clamp(0) * (b[:, 3] - b[:, 1]).clamp(0)
    lt = torch.max(a[:, None, :2], b[None, :, :2])
    rb = torch.min(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(0).prod(-1)
    return inter / (area_a[:, None] + area_b[None, :] - inter + 1e-9)


def ciou_xywh(p: torch.Tensor, t: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Complete IoU of matching rows of two (N, 4) xywh tensors (Zheng et al. 2020).

    CIoU = IoU - centre distance^2 / enclosing diagonal^2 - alpha * v, with v measuring the aspect-ratio
    mismatch and alpha = v / (1 - IoU + v) treated as a constant (no gradient), as in the paper.
    """
    (px, py, pw, ph), (tx, ty, tw, th) = p.unbind(-1), t.unbind(-1)
    p1x, p2x, p1y, p2y = px - pw / 2, px + pw / 2, py - ph / 2, py + ph / 2
    t1x, t2x, t1y, t2y = tx - tw / 2, tx + tw / 2, ty - th / 2, ty + th / 2
    inter_w = (torch.min(p2x, t2x) - torch.max(p1x, t1x)).clamp(0)
    inter = inter_w * (torch.min(p2y, t2y) - torch.max(p1y, t1y)).clamp(0)
    union = pw * ph + tw * th - inter + eps
    iou = inter / union
    cw = torch.max(p2x, t2x) - torch.min(p1x, t1x)  # enclosing box
    ch = torch.max(p2y, t2y) - torch.min(p1y, t1y)
    diag2 = cw**2 + ch**2 + eps
    centre2 = (px - tx) ** 2 + (py - ty) ** 2
    v = (4 / math.pi**2) * (torch.atan(tw / (th + eps)) - torch.atan(pw / (ph + eps))) ** 2
    with torch.no_grad():
        alpha = v / (v - iou + (1 + eps))
    return iou - (centre2 / diag2 + v * alpha)
