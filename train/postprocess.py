"""Decode raw head maps (docs/INTERFACES.md) and class-wise NMS, in torch, for validation.

The device runtime reimplements exactly this in numpy; keep the two in step with INTERFACES.md.
"""

from __future__ import annotations

import numpy as np
import torch

from applepheno.train.boxes import box_iou, xywh_to_xyxy


def decode(raw: list[torch.Tensor], anchors_px: torch.Tensor, strides: torch.Tensor) -> torch.Tensor:
    """Raw maps -> (B, N, 5+nc): x, y, w, h in input px, obj, class probabilities (all sigmoided).

    Per anchor a and cell (i, j): s = sigmoid(logits); x = (2*s0 - 0.5 + j)*stride,
    y = (2*s1 - 0.5 + i)*stride, w = (2*s2)^2 * anchor_w, h = (2*s3)^2 * anchor_h.
    """
    out = []
    for level, r in enumerate(raw):
        b, _, ny, nx = r.shape
        na = anchors_px.shape[1]
        s = r.float().sigmoid().view(b, na, -1, ny, nx).permute(0, 1, 3, 4, 2)  # (b, na, ny, nx, no)
        yv, xv = torch.meshgrid(torch.arange(ny, device=r.device), torch.arange(nx, device=r.device),
                                indexing="ij")
        grid = torch.stack((xv, yv), -1).float()  # (ny, nx, 2) = (j, i)
        xy = (s[..., :2] * 2 - 0.5 + grid) * strides[level]
        wh = (s[..., 2:4] * 2) ** 2 * anchors_px[level].view(1, na, 1, 1, 2)
        out.append(torch.cat((xy, wh, s[..., 4:]), -1).reshape(b, -1, s.shape[-1]))
    return torch.cat(out, 1)


def nms(boxes: torch.Tensor, scores: torch.Tensor, iou_thres: float) -> torch.Tensor:
    """Greedy NMS of xyxy boxes; returns the kept indices, highest score first."""
    order = scores.argsort(descending=True)
    boxes = boxes[order]
    iou = box_iou(boxes, boxes).cpu().numpy()
    keep = np.ones(len(order), dtype=bool)
    for i in range(len(order)):
        if keep[i]:
            keep[i + 1:] &= iou[i, i + 1:] <= iou_thres
    return order[torch.from_numpy(np.flatnonzero(keep)).to(order.device)]


def non_max_suppression(pred: torch.Tensor, conf_thres: float = 0.25, iou_thres: float = 0.45,
                        multi_label: bool = False, max_det: int = 300, max_nms: int = 3000,
                        max_wh: float = 7680.0) -> list[torch.Tensor]:
    """Decoded predictions (B, N, 5+nc) -> per image (n, 6) tensors of x1, y1, x2, y2, score, class.

    score = obj * cls. With multi_label every class above conf_thres becomes a candidate (validation);
    otherwise only the best class (deployment). NMS is class-wise: boxes are offset by class * max_wh.
    Only the max_nms highest-scoring candidates enter NMS.
    """
    out = []
    for x in pred:
        x = x[x[:, 4] > conf_thres]
        if not len(x):
            out.append(torch.zeros((0, 6), device=pred.device))
            continue
        scores = x[:, 5:] * x[:, 4:5]
        box = xywh_to_xyxy(x[:, :4])
        if multi_label:
            i, j = (scores > conf_thres).nonzero(as_tuple=True)
            det = torch.cat((box[i], scores[i, j, None], j[:, None].float()), 1)
        else:
            conf, j = scores.max(1, keepdim=True)
            det = torch.cat((box, conf, j.float()), 1)[conf.view(-1) > conf_thres]
        if len(det) > max_nms:
            det = det[det[:, 4].argsort(descending=True)[:max_nms]]
        keep = nms(det[:, :4] + det[:, 5:6] * max_wh, det[:, 4], iou_thres)[:max_det]
        out.append(det[keep])
    return out
