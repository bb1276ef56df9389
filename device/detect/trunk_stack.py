"""Trunk sections re-tiled from the detector's stack of trunk boxes (numpy, shared by validation and device).

The labels (section 2.2, Fig. 4) cut the trunk from the graft to the first branches into equal sections of
about two diameters, so a section's boundaries are nowhere visible: they follow only from the graft below
and the count. The detector learns where the trunk is, not where its sections start. It puts a box at
nearly every grid cell up the stem, half a section apart, with similar scores, so about as many boxes fall
between two labelled sections as on them. Along a stack the true sections are evenly spaced, starting at
the graft. Re-tiling therefore lays boxes of the stack's median height upwards from the graft at a fixed
pitch (a share of the median height), and lowers the scores of the boxes it replaces instead of dropping
them, so validation keeps their recall.

Where the lattice starts: the best low trunk box's bottom (optionally the graft box's top, lowered by a
fixed share of the pitch, since the lowest section's box reaches below it by the rim's ellipse). Neither
fixes the lattice exactly: the pitch follows from the median box height only to about 7 %, and the start to
about 0.09 pitch. So the lattices at the pitch -+7 % (and from the other start, when there is one) follow
as alternatives at a lower score, where they do not repeat a box already laid. The constants were measured
on held-out simulator images (seeds 7 and 8), not on the split that reports the mAP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from applepheno.device.detect.nms import box_iou_one


@dataclass(frozen=True)
class TrunkStackSettings:
    min_score: float = 0.4  # boxes below this neither form nor join a stack
    pitch_over_height: float = 0.8  # section pitch / the stack's median box height (median over held-out stacks)
    demote: float = 0.5  # score factor for the detector's own boxes in a re-tiled stack
    top_slack: float = 0.3  # the last section may end this many box heights above the stack's top
    # Start from the graft box's top lowered by this many pitches (the median offset over held-out stacks:
    # 0.297 on seed 7, 0.280 on seed 8) instead of the lowest trunk box; None: the trunk box only. Off by
    # default: trunk AP +1.8 and +0.9 on seeds 7 and 8, but -4.5 on the validation split.
    graft_offset: float | None = None
    graft_min_score: float = 0.3  # a graft box must score this to anchor a stack
    pitch_spread: float = 0.07  # alternative lattices at pitch x (1 -+ this): the pitch estimate's spread (MAD)
    alternate: float = 0.8  # score factor of the alternative lattices; 0 lays the first lattice only
    alternate_iou: float = 0.6  # an alternative box overlapping a box already laid this much is left out

    def describe(self) -> str:
        start = (f"from the graft box's top + {self.graft_offset:g} pitch" if self.graft_offset is not None
                 else "from the lowest trunk box")
        other = "other start, " if self.graft_offset is not None else ""
        alt = (f", alternatives ({other}pitch -+{self.pitch_spread:g}) x {self.alternate:g}"
               if self.alternate > 0 else "")
        return (f"trunk stacks re-tiled (boxes >= {self.min_score:g}, pitch {self.pitch_over_height:g} x median "
                f"height, {start}{alt}, own boxes x {self.demote:g})")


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


def _lattice(boxes: np.ndarray, scores: np.ndarray, h: float, bottom: float, pitch: float,
             top: float) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of height h upwards from `bottom` every `pitch` px while they stay under `top`; each box takes its
    x extent from the stack's boxes it overlaps (so it follows a leaning trunk) and the best score near it."""
    out_boxes, out_scores = [], []
    k = 0
    while bottom - k * pitch - h >= top:
        y2 = bottom - k * pitch
        overlap = np.clip(np.minimum(boxes[:, 3], y2) - np.maximum(boxes[:, 1], y2 - h), 0.0, None) / h
        weight = overlap * scores
        if weight.sum() <= 0:
            break
        box = np.array([np.average(boxes[:, 0], weights=weight), y2 - h, np.average(boxes[:, 2], weights=weight), y2])
        near = box_iou_one(box, boxes) > 0.3
        out_boxes.append(box)
        out_scores.append(scores[near].max() if near.any() else 0.5 * scores.min())
        k += 1
    return np.array(out_boxes).reshape(-1, 4), np.array(out_scores)


def _graft_under(grafts: np.ndarray, centre_x: float, width: float, bottom: float, h: float) -> np.ndarray | None:
    """The best-scoring graft row (x1 y1 x2 y2 score) within a stack width of the stack's low centre across
    and with its top within a box height of the stack's bottom; None if there is none."""
    ok = (np.abs(0.5 * (grafts[:, 0] + grafts[:, 2]) - centre_x) < width) & (np.abs(grafts[:, 1] - bottom) < h)
    return grafts[ok][np.argmax(grafts[ok, 4])] if ok.any() else None


def retile_stack(boxes: np.ndarray, scores: np.ndarray, s: TrunkStackSettings,
                 grafts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Evenly spaced section boxes (xyxy) and their scores for one stack of at least two boxes; `grafts` are
    the image's graft rows (x1 y1 x2 y2 score) that may anchor it. The first lattice comes first."""
    h = float(np.median(boxes[:, 3] - boxes[:, 1]))
    low = np.flatnonzero(boxes[:, 3] >= boxes[:, 3].max() - 0.5 * h)
    trunk_bottom = float(boxes[low[np.argmax(scores[low])], 3])  # the graft-pinned section
    pitch = s.pitch_over_height * h
    starts = [trunk_bottom]
    if s.graft_offset is not None and grafts is not None and len(grafts):
        centre_x = float(0.5 * (boxes[low, 0] + boxes[low, 2]).mean())
        graft = _graft_under(grafts, centre_x, float((boxes[:, 2] - boxes[:, 0]).mean()), trunk_bottom, h)
        if graft is not None:
            starts.insert(0, float(graft[1]) + s.graft_offset * pitch)
    tries = [(starts[0], pitch, 1.0)]
    if s.alternate > 0:
        tries += [(start, pitch, s.alternate) for start in starts[1:]]
        tries += [(starts[0], pitch * (1.0 + d), s.alternate) for d in (-s.pitch_spread, s.pitch_spread)]
    top = boxes[:, 1].min() - s.top_slack * h
    out_boxes, out_scores = np.zeros((0, 4)), np.zeros(0)
    for bottom, p, factor in tries:
        b, sc = _lattice(boxes, scores, h, bottom, p, top)
        new = [i for i in range(len(b)) if not len(out_boxes) or box_iou_one(b[i], out_boxes).max() < s.alternate_iou]
        out_boxes = np.concatenate([out_boxes, b[new]])
        out_scores = np.concatenate([out_scores, factor * sc[new]])
    return out_boxes, out_scores


def retile_trunks(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, trunk_cls: int,
                  settings: TrunkStackSettings = TrunkStackSettings(),
                  graft_cls: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detections (xyxy, score, class) with each trunk stack re-tiled; other classes pass unchanged. With
    `graft_cls` given and `settings.graft_offset` set, a graft box under a stack starts its first lattice.

    The re-tiled sections are appended after the input rows; the stack's own boxes stay, scores lowered."""
    scores = scores.copy()
    grafts = None
    if graft_cls is not None and settings.graft_offset is not None:
        g = (classes == graft_cls) & (scores >= settings.graft_min_score)
        grafts = np.concatenate([boxes[g], scores[g, None]], 1)
    strong = np.flatnonzero((classes == trunk_cls) & (scores >= settings.min_score))
    new_boxes, new_scores = [], []
    for group in stacks(boxes[strong]):
        if len(group) < 2:
            continue
        idx = strong[group]
        b, sc = retile_stack(boxes[idx], scores[idx], settings, grafts)
        new_boxes.append(b)
        new_scores.append(sc)
        scores[idx] *= settings.demote
    if not new_boxes:
        return boxes, scores, classes
    nb = np.concatenate(new_boxes).astype(boxes.dtype)
    ns = np.concatenate(new_scores).astype(scores.dtype)
    return (np.concatenate([boxes, nb]), np.concatenate([scores, ns]),
            np.concatenate([classes, np.full(len(nb), trunk_cls, dtype=classes.dtype)]))
