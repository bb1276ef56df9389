"""Trunk sections re-tiled from the detector's stack of trunk boxes (numpy, shared by validation and device).

The labels (section 2.2, Fig. 4) cut the trunk from the graft to the first branches into equal sections of
about two diameters, so a section's boundaries are nowhere visible: they follow only from the graft below
and the count. The detector learns where the trunk is, not where its sections start. It puts a box at
nearly every grid cell up the stem, half a section apart, with similar scores, so about as many boxes fall
between two labelled sections as on them. Along a stack the true sections are evenly spaced, starting at
the graft; the lowest trunk box, which the graft pins, is the one placed well. Re-tiling therefore lays
boxes of the stack's median height upwards from that box at a fixed pitch (a share of the median height,
measured on held-out simulator images, not on the validation split), and lowers the scores of the boxes
it replaces instead of dropping them, so validation keeps their recall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from applepheno.device.nms import box_iou_one


@dataclass(frozen=True)
class TrunkStackSettings:
    min_score: float = 0.4  # boxes below this neither form nor join a stack
    pitch_over_height: float = 0.8  # section pitch / the stack's median box height (median over held-out stacks)
    demote: float = 0.5  # score factor for the detector's own boxes in a re-tiled stack
    top_slack: float = 0.3  # the last section may end this many box heights above the stack's top

    def describe(self) -> str:
        return (f"trunk stacks re-tiled (boxes >= {self.min_score:g}, pitch {self.pitch_over_height:g} x median "
                f"height, own boxes x {self.demote:g})")


def stacks(boxes: np.ndarray) -> list[np.ndarray]:
    """Groups of box indices that form one trunk: boxes linked when they overlap across by at least half the
    narrower width and their vertical gap is under half the shorter height."""
    n = len(boxes)
    if n == 0:
        return []
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    across = np.minimum(boxes[:, None, 2], boxes[None, :, 2]) - np.maximum(boxes[:, None, 0], boxes[None, :, 0])
    gap = np.maximum(boxes[:, None, 1], boxes[None, :, 1]) - np.minimum(boxes[:, None, 3], boxes[None, :, 3])
    linked = (across >= 0.5 * np.minimum(w[:, None], w[None, :])) & (gap < 0.5 * np.minimum(h[:, None], h[None, :]))
    parent = np.arange(n)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(linked, 1))):
        parent[root(int(i))] = root(int(j))
    roots = np.array([root(i) for i in range(n)])
    return [np.flatnonzero(roots == r) for r in np.unique(roots)]


def retile_stack(boxes: np.ndarray, scores: np.ndarray, s: TrunkStackSettings) -> tuple[np.ndarray, np.ndarray]:
    """Evenly spaced section boxes (xyxy) and their scores for one stack of at least two boxes."""
    h = float(np.median(boxes[:, 3] - boxes[:, 1]))
    low = np.flatnonzero(boxes[:, 3] >= boxes[:, 3].max() - 0.5 * h)
    bottom = boxes[low[np.argmax(scores[low])], 3]  # the graft-pinned section
    pitch = s.pitch_over_height * h
    top = boxes[:, 1].min() - s.top_slack * h
    out_boxes, out_scores = [], []
    k = 0
    while bottom - k * pitch - h >= top:
        y2 = bottom - k * pitch
        overlap = np.clip(np.minimum(boxes[:, 3], y2) - np.maximum(boxes[:, 1], y2 - h), 0.0, None) / h
        weight = overlap * scores
        if weight.sum() <= 0:
            break
        box = np.array([np.average(boxes[:, 0], weights=weight), y2 - h, np.average(boxes[:, 2], weights=weight), y2])
        iou = box_iou_one(box, boxes)
        near = iou > 0.3
        out_boxes.append(box)
        out_scores.append(scores[near].max() if near.any() else 0.5 * scores.min())
        k += 1
    return np.array(out_boxes).reshape(-1, 4), np.array(out_scores)


def retile_trunks(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, trunk_cls: int,
                  settings: TrunkStackSettings = TrunkStackSettings()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detections (xyxy, score, class) with each trunk stack re-tiled; other classes pass unchanged.

    The re-tiled sections are appended after the input rows; the stack's own boxes stay, scores lowered."""
    scores = scores.copy()
    strong = np.flatnonzero((classes == trunk_cls) & (scores >= settings.min_score))
    new_boxes, new_scores = [], []
    for group in stacks(boxes[strong]):
        if len(group) < 2:
            continue
        idx = strong[group]
        b, sc = retile_stack(boxes[idx], scores[idx], settings)
        new_boxes.append(b)
        new_scores.append(sc)
        scores[idx] *= settings.demote
    if not new_boxes:
        return boxes, scores, classes
    nb = np.concatenate(new_boxes).astype(boxes.dtype)
    ns = np.concatenate(new_scores).astype(scores.dtype)
    return (np.concatenate([boxes, nb]), np.concatenate([scores, ns]),
            np.concatenate([classes, np.full(len(nb), trunk_cls, dtype=classes.dtype)]))
