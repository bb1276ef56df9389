"""The target tree by its depth: every part must lie at the depth of the tree the phone was pointed at.

The target is the confident whole-tree box nearest the centre (phenotypes.select_target), and its parts
are the detections inside that box. But a box is a rectangle in the image, and through the gaps of a
young canopy it holds the next row too: a graft or trunk of a tree 3.5 m behind sits inside the target's
box, and when the target's own stem was missed it became the stem, three metres too far.

The dense disparity of the pair (stereo/dense.py) says how far the target is without the detector: the
canopy inside the box is its nearest well-supported disparity. A part whose own matched depth is not
within AGREE_RANGE of that depth is not the target's and is dropped, with the reason kept for the
per-tree JSON. A part nearer than the canopy is no other tree's (nothing stands between the phone and the
target): its depth is a mismatch and is rejected, the part kept for the fallbacks.

The range was chosen on 13 tuning trees (sim pairs --seed 9001, shipped detector;
`python -m applepheno.bench.depth_agreement`): the canopy depth is its front, and the target's true stem
lies at 1.10-1.29 x it; the matched depths of the target's own parts at 1.02 (p5) to 1.59 (p99) x; those
of other trees' parts inside the box at a median of 2.57 x (p5 1.38: neighbours in the same row, which
depth cannot tell apart). On those trees the check left every phenotype's MAPE within 0.02 points.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from applepheno.device.measure.phenotypes import ObjectDepth
from applepheno.device.stereo.dense import DenseDisparity, near_mode_disparity

AGREE_RANGE = (0.7, 1.7)  # a part's depth / the target canopy's depth
MIN_CONFIRMING = 3  # matched parts at the canopy's depth it takes to trust the canopy depth
NEAREST_CANOPY_MM = 800.0  # nearer than this no tree fits the frame (docs/plausibility.md, depth)
CANOPY_FRACTION = 0.75  # the box's upper part: its bottom holds the ground at the tree's foot, which is nearer


@dataclass
class TargetDepth:
    depth_mm: float | None  # the canopy's depth from the dense map; None when it could not be read
    share: float  # the cells of the canopy region at that depth
    box_main_px: tuple[float, float, float, float] | None
    dropped: list[dict] = field(default_factory=list)
    depth_rejected: list[dict] = field(default_factory=list)
    unconfirmed: str | None = None
    agree_range: tuple[float, float] = AGREE_RANGE

    def as_dict(self) -> dict:
        return {"box_main_px": None if self.box_main_px is None else [round(v, 1) for v in self.box_main_px],
                "canopy_depth_mm": None if self.depth_mm is None else round(self.depth_mm, 1),
                "canopy_share": round(self.share, 3), "agree_range": list(self.agree_range),
                "dropped": self.dropped, "depth_rejected": self.depth_rejected, "unconfirmed": self.unconfirmed}


def canopy_depth_mm(dense: DenseDisparity, tree_box_virtual: tuple[float, float, float, float]
                    ) -> tuple[float | None, float]:
    x1, y1, x2, y2 = tree_box_virtual
    d, share = near_mode_disparity(dense.window((x1, y1, x2, y1 + CANOPY_FRACTION * (y2 - y1))))
    if d is None or d <= 0:
        return None, share
    return float(dense.depth_mm(d)), share


def parts_at_target_depth(objects: list[ObjectDepth], tree: ObjectDepth | None, dense: DenseDisparity | None,
                          main_scale: float, agree_range: tuple[float, float] = AGREE_RANGE
                          ) -> tuple[list[ObjectDepth], TargetDepth]:
    """The objects less the target's parts whose depth disagrees with its canopy; and what was decided."""
    if tree is None or dense is None:
        return objects, TargetDepth(None, 0.0, None if tree is None else tree.box)
    box_v = tuple(v * main_scale for v in tree.box)
    depth, share = canopy_depth_mm(dense, box_v)
    target = TargetDepth(depth, share, tree.box, agree_range=agree_range)
    if depth is None:
        return objects, target
    x1, y1, x2, y2 = tree.box
    lo, hi = agree_range

    def part(o: ObjectDepth) -> bool:  # a matched part of the target: inside its box
        return o is not tree and o.depth_mm is not None and x1 <= o.center[0] <= x2 and y1 <= o.center[1] <= y2

    inside = [o for o in objects if part(o)]
    confirming = sum(lo <= o.depth_mm / depth <= hi for o in inside)
    # A canopy no part of the tree agrees with is a misread map (sky clamped at the search range's end, say):
    # then nothing is dropped on its word.
    if depth < NEAREST_CANOPY_MM or confirming < min(MIN_CONFIRMING, len(inside)):
        target.unconfirmed = (f"canopy depth {depth / 1000:.2f} m not trusted ({confirming} of {len(inside)} "
                              "matched parts at it)")
        return objects, target
    kept = []
    for o in objects:
        ratio = o.depth_mm / depth if part(o) else None
        if ratio is not None and ratio > hi:
            # behind the target: a tree of the next row seen through the canopy
            target.dropped.append({"index": o.index, "class": o.cls_name, "depth_mm": round(o.depth_mm, 1),
                                   "why": f"at {o.depth_mm / 1000:.2f} m, {ratio:.2f} x the target canopy's "
                                          f"{depth / 1000:.2f} m (allowed {lo:g}-{hi:g} x): behind the target"})
            continue
        if ratio is not None and ratio < lo:
            # nothing stands between the phone and the target: a depth this near is a mismatch of the part
            target.depth_rejected.append({"index": o.index, "class": o.cls_name, "depth_mm": round(o.depth_mm, 1),
                                          "why": f"{ratio:.2f} x the target canopy's depth: a mismatch"})
            o = replace(o, depth_mm=None, match_reason="nearer than the target canopy (dense map)")
        kept.append(o)
    return kept, target
