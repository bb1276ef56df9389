"""The target tree is the one whose stem stands nearest the middle of the view, in the near row.

The photo is taken of one tree, centred (paper section 2.1). The detector's whole-tree box is what
phenotypes.select_target has used to say which tree that is, and on a look it was not trained on that box
is often weak (scores of 0.01-0.05) and drawn around a neighbour: on the held-out look it missed the
target's stem on 12 of 30 trees, and the neighbour's stem, at the same depth, was measured in its place.

The stems are steadier: trunk and graft boxes stack up each stem of the row. Grouped by column, with their
matched depths, they say where the near row's stems stand; the one nearest the image centre is the
target's. When the whole-tree box does not hold that stem, the box is moved sideways onto it (its size
kept: neighbours in a row are alike) and boxes of other trees are set aside, so that everything after
(the dense map, the depth check, the tree's top and base) works on the centred tree.

The constants were chosen on tuning pairs only (the default look, seed 9001, and the random look,
seed 9201), never on the held-out look: docs/experiments.md, "The target by its stem".
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from applepheno.device.geometry import Intrinsics
from applepheno.device.measure.phenotypes import TREE_FROM_STEM, ObjectDepth, select_target

CENTRE_SPAN = 0.25  # the target's stem stands within this share of the image width from its centre
NEAR_ROW = 1.5  # a stem at most this many times the nearest stem's depth is in the near row (tuning: 1.45 max)
MIN_MATCHED = 2  # matched parts it takes to give a stem a depth: one match alone is too often a mismatch
STEM_CLASSES = ("trunk", "graft")
HALF_WIDTH_MM = 750.0  # half a tree's box without neighbours to bound it: a spindle row's 1.5 m spacing


@dataclass(frozen=True)
class Stem:
    """One column of trunk and graft boxes: a stem of the row."""

    x_px: float  # median centre column, main-photo px
    parts: tuple[int, ...]  # object indices
    depth_mm: float | None  # median matched depth of its parts, None with fewer than MIN_MATCHED

    def as_dict(self) -> dict:
        return {"x_px": round(self.x_px, 1), "parts": list(self.parts),
                "depth_mm": None if self.depth_mm is None else round(self.depth_mm, 1)}


def find_stems(objects: list[ObjectDepth]) -> list[Stem]:
    """Trunk and graft boxes grouped into columns: a box joins the column whose last centre is within
    1.5 box widths of its own (a stem's boxes stack on one axis; the next tree is a spacing away)."""
    parts = sorted((o for o in objects if o.cls_name in STEM_CLASSES), key=lambda o: o.center[0])
    groups: list[list[ObjectDepth]] = []
    for o in parts:
        if groups and o.center[0] - groups[-1][-1].center[0] <= 1.5 * max(o.width, groups[-1][-1].width):
            groups[-1].append(o)
        else:
            groups.append([o])
    stems = []
    for g in groups:
        depths = [o.depth_mm for o in g if o.depth_mm is not None]
        stems.append(Stem(float(np.median([o.center[0] for o in g])), tuple(o.index for o in g),
                          float(np.median(depths)) if len(depths) >= MIN_MATCHED else None))
    return stems


def centre_stem(stems: list[Stem], cam: Intrinsics, span: float = CENTRE_SPAN,
                near_row: float = NEAR_ROW) -> Stem | None:
    """The near-row stem nearest the image centre, if one stands within `span` of the width from it.

    A stem without a depth of its own is given the benefit of the doubt: only a depth can put it behind.
    """
    with_depth = [s for s in stems if s.depth_mm is not None]
    if with_depth:
        nearest = min(s.depth_mm for s in with_depth)
        stems = [s for s in stems if s.depth_mm is None or s.depth_mm <= near_row * nearest]
    if not stems:
        return None
    best = min(stems, key=lambda s: abs(s.x_px - cam.cx_px))
    return best if abs(best.x_px - cam.cx_px) <= span * cam.width_px else None


def recentre_target(objects: list[ObjectDepth], cam: Intrinsics, span: float = CENTRE_SPAN,
                    near_row: float = NEAR_ROW) -> tuple[list[ObjectDepth], dict | None]:
    """The objects with the target's whole-tree box on the centre stem; and what was done (None: nothing).

    `cam` are the full-resolution main-photo intrinsics.
    """
    trees = [o for o in objects if o.cls_name == "whole_tree"]
    stem = centre_stem(find_stems(objects), cam, span, near_row)
    if not trees or stem is None:
        return objects, None
    tree = next(o for o in select_target(objects, cam) if o.cls_name == "whole_tree")
    if tree.box[0] <= stem.x_px <= tree.box[2]:
        return objects, None
    holding = [o for o in trees if o.box[0] <= stem.x_px <= o.box[2]]
    detail = {"centre_stem": stem.as_dict(), "detected_box_px": [round(v, 1) for v in tree.box]}
    if holding:
        chosen = max(holding, key=lambda o: o.score)
        detail["how"] = f"whole_tree#{chosen.index}, the box that holds the centre stem"
    else:
        x1, y1, x2, y2 = tree.box
        half = (x2 - x1) / 2
        cx = float(np.clip(stem.x_px, half, cam.width_px - half)) if 2 * half < cam.width_px else cam.cx_px
        chosen = replace(tree, box=(max(0.0, cx - half), y1, min(float(cam.width_px), cx + half), y2))
        detail["how"] = "the detected box moved sideways onto the centre stem"
    detail["box_px"] = [round(v, 1) for v in chosen.box]
    detail["set_aside"] = [o.index for o in trees if o.index != chosen.index]
    kept = [chosen if o.index == chosen.index else o for o in objects
            if o.cls_name != "whole_tree" or o.index == chosen.index]
    return kept, detail


def one_stem(objects: list[ObjectDepth], cam: Intrinsics, span: float = CENTRE_SPAN,
             near_row: float = NEAR_ROW) -> tuple[list[ObjectDepth], dict | None]:
    """A tree has one stem: trunk and graft boxes of the target that stand in another column are dropped.

    A whole-tree box drawn wide holds the neighbours' stems of the same row, at the same depth, which the
    depth check cannot tell apart. Mixed in, they turn the lean (fitted through the two lowest trunk boxes)
    towards the horizontal and pull the stem's median depth: on two random-look tuning trees the lean came
    out 88-90 degrees and every stem width followed it. The column kept is the centre stem's (the photo is
    centred on its tree). Returns the objects without the others' parts, and what was dropped (None:
    nothing was).
    """
    target = select_target(objects, cam)
    stems = find_stems(target)
    if len(stems) < 2:
        return objects, None
    keep = centre_stem(stems, cam, span, near_row)
    if keep is None:
        return objects, None
    by_index = {o.index: o for o in target}
    dropped = [{"index": i, "class": by_index[i].cls_name, "x_px": round(s.x_px, 1)}
               for s in stems if s is not keep for i in s.parts]
    gone = {d["index"] for d in dropped}
    return [o for o in objects if o.index not in gone], {"kept": keep.as_dict(), "dropped": dropped}


def tree_from_stem(objects: list[ObjectDepth], cam: Intrinsics, span: float = CENTRE_SPAN,
                   near_row: float = NEAR_ROW) -> tuple[list[ObjectDepth], dict | None]:
    """No whole-tree box at all: one laid on the centre stem, so the tree still gets a top and a base.

    It spans the image from its top row (the stereo top scan lowers it to the tree's) to the stem's lowest
    box (the ground contact moves it to the stem's foot), and sideways half-way to the near row's
    neighbouring stems, else HALF_WIDTH_MM either side at the stem's depth. Its height is flagged
    `fallback:tree-from-stem`.
    """
    if any(o.cls_name == "whole_tree" for o in objects):
        return objects, None
    stems = find_stems(objects)
    stem = centre_stem(stems, cam, span, near_row)
    if stem is None or stem.depth_mm is None:
        return objects, None
    default = HALF_WIDTH_MM * cam.focal_px / stem.depth_mm
    near = [s for s in stems if s is not stem and s.depth_mm is not None and s.depth_mm <= near_row * stem.depth_mm]
    left = min((stem.x_px - s.x_px for s in near if s.x_px < stem.x_px), default=2 * default) / 2
    right = min((s.x_px - stem.x_px for s in near if s.x_px > stem.x_px), default=2 * default) / 2
    bottom = max(o.box[3] for o in objects if o.index in stem.parts)
    box = (max(0.0, stem.x_px - left), 0.0, min(float(cam.width_px), stem.x_px + right), bottom)
    tree = ObjectDepth(max(o.index for o in objects) + 1, "whole_tree", box, 0.0, None, None, TREE_FROM_STEM)
    return [*objects, tree], {"centre_stem": stem.as_dict(), "box_px": [round(v, 1) for v in box],
                              "how": "no whole-tree box: one laid on the centre stem"}
