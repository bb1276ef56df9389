"""The stem without the detector: the near, upright band below the canopy in the pair's dense disparity.

When no trunk or graft box of the target survives (missed, or dropped as another tree's), the pair still
shows the stem: below the crown, in front of the ground, at the tree's depth. In the dense map's lower part
of the tree's box a cell is "standing" when its disparity is that of the near row (0.95-1.6 x the canopy's
depth: the stem stands behind the crown's front, at 1.10-1.29 x it on the tuning trees of target.py) and
clearly above the ground plane's disparity at that cell (the ground seen above the stem's foot lies behind
it). The stem is the column band whose standing cells run furthest upwards, nearest the view's centre.

A stand-in trunk box is put on it, READ_FROM_MM to READ_TO_MM above its ground contact (above the graft
unions of the tuning trees, 110-360 mm high, and below most first scaffolds, 467 mm and up). It gives the
tree's depth (flagged `fallback:stem-from-depth#<i>`) and its base, not a width: the map's band is 0.85-2.7 x
the stem, and silhouette edges sought without a detector's box erred by 25-58 % on the tuning trees
(docs/experiments.md, "The stem without the detector"), so the trunk stays missing, with the reason.

The same band at the detector's stem column checks the detector's stem depth (check_stem_depth); a depth
the map does not confirm flags the tree's values `unconfirmed:stem-depth` (flag_unconfirmed). Where the
detector's stem boxes stand but none of them was matched, the band gives them its depth
(depth_for_unmatched_stem), flagged `fallback:stem-depth-from-map`: their widths are still read.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from applepheno.device.measure.centre_stem import tree_from_stem
from applepheno.device.measure.ground_contact import LOWER_FROM, find_ground_contact, fit_ground_plane
from applepheno.device.measure.phenotypes import (
    MAP_DEPTH,
    MEASURED,
    STEM_FROM_DEPTH,
    ObjectDepth,
    select_target,
)
from applepheno.device.measure.target import canopy_depth_mm
from applepheno.device.stereo.dense import DenseDisparity

DEPTH_WINDOW = (0.95, 1.6)  # a standing cell's depth / the canopy's depth
ABOVE_GROUND_PX = 1.0  # a standing cell's disparity exceeds the ground plane's there by this much
MIN_RUN = 0.08  # the stem's standing cells run upwards at least this share of the box's height
WIDTH_MM = (8.0, 250.0)  # a band narrower or wider than this is no stem (a wire or post; a bush, the hedge)
READ_FROM_MM, READ_TO_MM = 300.0, 450.0


@dataclass(frozen=True)
class StemInMap:
    """A stem found in the dense map; virtual-image px."""

    x_px: float
    width_px: float
    disparity_px: float
    depth_mm: float
    base_y_px: float | None  # where it meets the ground plane, None when that could not be read
    run_cells: int

    def as_dict(self) -> dict:
        return {"x_px": round(self.x_px, 1), "width_px": round(self.width_px, 1),
                "depth_mm": round(self.depth_mm, 1), "run_cells": self.run_cells,
                "base_y_px": None if self.base_y_px is None else round(self.base_y_px, 1)}


def _longest_runs(mask: np.ndarray) -> np.ndarray:
    """Per column, the longest run of True cells down the rows."""
    best = np.zeros(mask.shape[1], int)
    run = np.zeros(mask.shape[1], int)
    for row in mask:
        run = np.where(row, run + 1, 0)
        best = np.maximum(best, run)
    return best


def _row_width_px(band: np.ndarray, step: int) -> float:
    """The band's median width across the rows it fills: a leaning stem and stray cells beside it widen the
    band's column span, not its rows."""
    counts = band.sum(axis=1)
    counts = counts[counts > 0]
    return float(np.median(counts)) * step if counts.size else 0.0


def find_stem_in_map(dense: DenseDisparity, tree_box_px: tuple[float, float, float, float],
                     canopy_depth_mm: float, centre_x_px: float | None = None,
                     with_base: bool = True) -> tuple[StemInMap | None, str | None]:
    """The target's stem in the dense map below its canopy, or (None, why): of the upright bands in the box,
    the one nearest `centre_x_px` (the view's centre column: the phone is pointed at the target; default the
    box's middle). All in virtual px."""
    x1, y1, x2, y2 = tree_box_px
    cx = (x1 + x2) / 2 if centre_x_px is None else centre_x_px
    # every other cell is plenty for a plane that only has to tell 'above the ground' by a pixel, and four
    # times cheaper (the full fit is the ground contact's, which needs its precision)
    coarse = replace(dense, disparity_px=dense.disparity_px[::2, ::2], step=2 * dense.step)
    plane, _, n = fit_ground_plane(coarse, tree_box_px, cx)
    if plane is None:
        return None, f"too little ground in the dense map to tell the stem from it ({n} cells)"
    a, b, c = plane
    rows, cols = dense.cells((x1, y1 + LOWER_FROM * (y2 - y1), x2, y2))
    d = dense.disparity_px[rows, cols]
    if d.size == 0:
        return None, "the box's lower part lies outside the dense map"
    ys = dense.origin_px[1] + dense.step * np.arange(rows.start, rows.stop)[:, None]
    xs = dense.origin_px[0] + dense.step * np.arange(cols.start, cols.stop)[None, :]
    near = dense.disparity_from_depth(canopy_depth_mm * DEPTH_WINDOW[0])
    far = dense.disparity_from_depth(canopy_depth_mm * DEPTH_WINDOW[1])
    with np.errstate(invalid="ignore"):
        standing = (d >= far) & (d <= near) & (d >= a * xs + b * ys + c + ABOVE_GROUND_PX)
    runs = _longest_runs(standing)
    ok = runs >= max(3, MIN_RUN * (y2 - y1) / dense.step)
    if not ok.any():
        return None, "no upright band at the tree's depth below its canopy"
    # bands of neighbouring qualifying columns (a one-column gap joins them)
    idx = np.flatnonzero(ok)
    bands, start = [], idx[0]
    for prev, cur in zip(idx[:-1], idx[1:]):
        if cur - prev > 2:
            bands.append((start, prev))
            start = cur
    bands.append((start, idx[-1]))
    found, why = [], "every upright band is too narrow or too wide for a stem"
    for lo, hi in bands:
        sel = standing[:, lo:hi + 1]
        disp = float(np.median(d[:, lo:hi + 1][sel]))
        depth = float(dense.depth_mm(disp))
        width_px = (hi - lo + 1) * dense.step
        if not WIDTH_MM[0] <= width_px * depth / dense.focal_px <= WIDTH_MM[1]:
            continue
        # the stem's core: the columns whose standing run is nearly the band's longest (the band's edges
        # take in weeds, shoots and the map's blur on one side or the other)
        r = runs[lo:hi + 1]
        core = np.flatnonzero(r >= 0.8 * r.max()) + lo
        x = float(np.mean(xs[0, core]))
        found.append(StemInMap(x, _row_width_px(sel, dense.step), disp, depth, None, int(runs[lo:hi + 1].max())))
    if not found:
        return None, why
    stem = min(found, key=lambda s: abs(s.x_px - cx))
    if not with_base:
        return stem, None
    gc = find_ground_contact(dense, tree_box_px, stem.x_px, stem.disparity_px)
    return StemInMap(stem.x_px, stem.width_px, stem.disparity_px, stem.depth_mm, gc.y_px, stem.run_cells), None


def stand_in_trunk_box(stem: StemInMap, tree_box_px: tuple[float, float, float, float], focal_px: float
                       ) -> tuple[float, float, float, float]:
    """A trunk box (virtual px) on the found stem, READ_FROM_MM to READ_TO_MM above its ground contact
    (the box's bottom where the contact was not read)."""
    base = stem.base_y_px if stem.base_y_px is not None else tree_box_px[3]
    px_per_mm = focal_px / stem.depth_mm
    half = stem.width_px / 2
    return (stem.x_px - half, base - READ_TO_MM * px_per_mm, stem.x_px + half, base - READ_FROM_MM * px_per_mm)


def _box_and_canopy(tree: ObjectDepth, dense: DenseDisparity, main_scale: float, canopy_mm: float | None
                    ) -> tuple[tuple[float, float, float, float], float | None]:
    """The tree's box in virtual px, and its canopy depth: the one given, else the dense map's."""
    box_v = tuple(v * main_scale for v in tree.box)
    if canopy_mm is None:
        canopy_mm, _ = canopy_depth_mm(dense, box_v)
    return box_v, canopy_mm


def add_stem_from_depth(objects: list[ObjectDepth], dense: DenseDisparity | None, main_scale: float,
                        focal_px: float, to_main_px, main_cam, canopy_mm: float | None = None
                        ) -> tuple[list[ObjectDepth], dict | None]:
    """The objects plus a stand-in trunk box on the stem the pair found, when the target has no trunk or graft
    box left; and what was done (None: the detector's stem stands). `to_main_px` maps virtual to main px.

    The depth is the map's: on 13 tuning trees 0.95-1.07 x the truth, where a template match of the
    stand-in box (background on both sides of a thin stem) was off by up to 1.6 x."""
    target = select_target(objects, main_cam)
    tree = next((o for o in target if o.cls_name == "whole_tree"), None)
    if dense is None or tree is None or any(o.cls_name in ("trunk", "graft") for o in target):
        return objects, None
    box_v, canopy_mm = _box_and_canopy(tree, dense, main_scale, canopy_mm)
    if canopy_mm is None:
        return objects, {"found": False, "reason": "no canopy depth in the dense map"}
    stem, why = find_stem_in_map(dense, box_v, canopy_mm, main_cam.cx_px * main_scale)
    if stem is None:
        return objects, {"found": False, "reason": why}
    bx = stand_in_trunk_box(stem, box_v, focal_px)
    (mx1, my1), (mx2, my2) = to_main_px([[bx[0], bx[1]], [bx[2], bx[3]]])
    trunk = ObjectDepth(max(o.index for o in objects) + 1, "trunk", (float(mx1), float(my1), float(mx2), float(my2)),
                        0.0, stem.depth_mm, None, STEM_FROM_DEPTH)
    return [*objects, trunk], {"found": True, "stem": stem.as_dict(),
                               "trunk_box_main_px": [round(float(v), 1) for v in trunk.box]}


def depth_for_unmatched_stem(objects: list[ObjectDepth], dense: DenseDisparity | None, main_scale: float,
                             main_cam, canopy_mm: float | None = None) -> tuple[list[ObjectDepth], dict | None]:
    """The target's trunk and graft boxes with the dense map's depth of their column, when none of them was
    matched; and what was done (None: nothing to do). Without it the tree fell back to its fruit's median
    depth, 22 % off on the random-look tuning tree where this arises."""
    target = select_target(objects, main_cam)
    tree = next((o for o in target if o.cls_name == "whole_tree"), None)
    parts = [o for o in target if o.cls_name in ("trunk", "graft") and o.match_reason != STEM_FROM_DEPTH]
    if dense is None or tree is None or not parts or any(o.depth_mm is not None for o in parts):
        return objects, None
    box_v, canopy_mm = _box_and_canopy(tree, dense, main_scale, canopy_mm)
    if canopy_mm is None:
        return objects, {"found": False, "reason": "no canopy depth in the dense map"}
    low = max(parts, key=lambda o: o.box[3])
    x_v = low.center[0] * main_scale
    stem, why = find_stem_in_map(dense, box_v, canopy_mm, x_v, with_base=False)
    if stem is None:
        return objects, {"found": False, "reason": why}
    # the band must be the boxes' own stem, not the next upright thing of the row
    if abs(stem.x_px - x_v) > max(low.width * main_scale, stem.width_px):
        return objects, {"found": False, "reason": f"the nearest upright band stands {abs(stem.x_px - x_v):.0f} px "
                                                   "from the stem boxes"}
    ids = {o.index for o in parts}
    given = [replace(o, depth_mm=stem.depth_mm, match_reason=MAP_DEPTH) if o.index in ids else o for o in objects]
    return given, {"found": True, "stem": stem.as_dict(), "parts": sorted(ids)}


def check_stem_depth(objects: list[ObjectDepth], dense: DenseDisparity | None, main_scale: float, main_cam,
                     canopy_mm: float | None = None, check_without_tree_box: bool = True) -> dict | None:
    """The detector's stem depth (the median of its trunk and graft matches) against the dense map's depth of
    the upright band at the lowest stem box's column; None without a detector stem or a map.

    Without a whole-tree box the map is read in one laid on the centre stem (centre_stem.tree_from_stem):
    such a stem's depth was otherwise never checked (a random-look tuning tree went out `measured` with its
    stem 19 % too far)."""
    target = select_target(objects, main_cam)
    tree = next((o for o in target if o.cls_name == "whole_tree"), None)
    if tree is None and check_without_tree_box:
        laid, _ = tree_from_stem(objects, main_cam)
        tree = next((o for o in laid if o.cls_name == "whole_tree"), None)
        target = select_target(laid, main_cam)
    parts = [o for o in target if o.cls_name in ("trunk", "graft") and o.match_reason != STEM_FROM_DEPTH]
    matched = [o for o in parts if o.depth_mm is not None]
    if dense is None or tree is None or not matched:
        return None
    depths = [o.depth_mm for o in matched]
    median = float(np.median(depths))
    # how far the stem's own matches disagree: the range over their median
    spread = round((max(depths) - min(depths)) / median, 4)
    box_v, canopy_mm = _box_and_canopy(tree, dense, main_scale, canopy_mm)
    if canopy_mm is None:
        return {"reason": "no canopy depth in the dense map", "matched_parts": len(matched), "parts_spread": spread}
    x_v = max(parts, key=lambda o: o.box[3]).center[0] * main_scale
    stem, why = find_stem_in_map(dense, box_v, canopy_mm, x_v, with_base=False)
    if stem is None:
        return {"reason": why, "matched_parts": len(matched), "parts_spread": spread}
    return {"stem_median_mm": round(median, 1), "dense_depth_mm": round(stem.depth_mm, 1),
            "ratio": round(median / stem.depth_mm, 4), "matched_parts": len(matched), "parts_spread": spread,
            "x_offset_px": round(stem.x_px - x_v, 1), "band_width_px": round(stem.width_px, 1)}


UNCONFIRMED = "unconfirmed:stem-depth"
MIN_MATCHED_PARTS = 3  # a stem depth from fewer matched parts needs the dense map's to confirm it
DENSE_AGREES = (0.9, 1.1)  # stem median / the dense map's stem depth that confirms it
# Two matched parts of one stem further apart than this (range over median) cannot both be right, and two
# give no majority: their median is their mean. Chosen on the tuning pairs' outputs (random look 9201-9203
# and 9211, default look 9001 at 16 and 64 MP, landscape 9604; detector and true boxes): of 18 trees
# measured with a stem depth more than 10 % off, it flags 4, and 1 of 340 within 10 %
# (docs/experiments.md, "Two stem parts that disagree").
TWO_PARTS_DISAGREE = 0.2


def stem_depth_unconfirmed(check: dict | None) -> str | None:
    """Why the detector's stem depth is not confirmed by the pair, or None when it is (or nothing to check).

    Chosen on the tuning pairs (default look seed 9001, random look seed 9201): on the default look the
    ratio ran 0.94-1.04 and every stem had 8 or more matched parts; on the random look stem depths more than
    10 % off came from one or two matched parts or disagreed with the map by over 10 % on 4 of 6 trees,
    while 3 of 24 good trees were flagged with them (docs/experiments.md, "The target by its stem").
    """
    if not check:
        return None
    ratio = check.get("ratio")
    if ratio is not None and not DENSE_AGREES[0] <= ratio <= DENSE_AGREES[1]:
        return (f"the stem's matches put it at {ratio:.2f} x the dense map's depth of the stem "
                f"({check['stem_median_mm'] / 1000:.2f} against {check['dense_depth_mm'] / 1000:.2f} m)")
    n = check.get("matched_parts")
    spread = check.get("parts_spread")
    if n == 2 and spread is not None and spread > TWO_PARTS_DISAGREE:
        return f"the stem's depth rests on two matched parts {100 * spread:.0f} % apart"
    if ratio is None and n is not None and n < MIN_MATCHED_PARTS:
        # few matches are enough when the map agrees with them; without the map they are not
        return f"the stem's depth rests on {n} matched part(s) and the dense map shows no stem to confirm it"
    return None


def flag_unconfirmed(phen, check: dict | None) -> str | None:
    """Flag the tree's `measured` trunk, ground and height `unconfirmed:stem-depth` when the pair does not
    confirm the stem's depth (the numbers stay); returns why, or None."""
    why = stem_depth_unconfirmed(check)
    if why is None:
        return None
    for v in (phen.trunk_diameter, phen.ground_diameter, phen.tree_height):
        if v.value_mm is not None and v.flag == MEASURED:
            v.flag = UNCONFIRMED
            v.detail["unconfirmed"] = why
    return why
