"""Class-wise greedy non-maximum suppression in numpy (the same rule as train/postprocess.py)."""

from __future__ import annotations

import numpy as np


def box_iou_one(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one xyxy box with each of `boxes` (N x 4)."""
    x1 = np.maximum(box[0], boxes[:, 0])
    y1 = np.maximum(box[1], boxes[:, 1])
    x2 = np.minimum(box[2], boxes[:, 2])
    y2 = np.minimum(box[3], boxes[:, 3])
    inter = (x2 - x1).clip(0) * (y2 - y1).clip(0)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return inter / np.maximum(area + areas - inter, 1e-12)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_thres: float) -> np.ndarray:
    """Indices kept by greedy NMS, highest score first; a box goes if its IoU with a kept one > iou_thres."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while order.size:
        i = order[0]
        keep.append(int(i))
        if order.size == 1:
            break
        iou = box_iou_one(boxes[i], boxes[order[1:]])
        order = order[1:][iou <= iou_thres]
    return np.array(keep, dtype=np.int64)


def batched_nms(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou_thres: float,
                max_wh: float = 7680.0) -> np.ndarray:
    """Class-wise NMS: boxes of different classes never suppress each other (offset by class * max_wh)."""
    if len(boxes) == 0:
        return np.zeros(0, dtype=np.int64)
    return nms(boxes + classes[:, None].astype(boxes.dtype) * max_wh, scores, iou_thres)


def merge_boxes(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, keep: np.ndarray,
                iou_thres: float) -> np.ndarray:
    """Merge-NMS (as YOLOv5's `merge` option): each kept box becomes the mean of the same-class boxes that
    overlap it by more than iou_thres, weighted by IoU x score. One box regression is noisy; the
    neighbouring anchors' regressions of the same object average some of that noise out."""
    out = boxes[keep].copy()
    for j, i in enumerate(keep):
        same = np.flatnonzero(classes == classes[i])
        iou = box_iou_one(boxes[i], boxes[same])
        near = iou > iou_thres
        w = iou[near] * scores[same][near]
        out[j] = (w[:, None] * boxes[same][near]).sum(0) / w.sum()
    return out
