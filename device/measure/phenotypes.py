"""Measuring the five phenotypes from detections and their depths (paper sections 2.6-2.7).

Inputs are detections in full-resolution main-photo pixels, each with a depth (or none when its match
was rejected). Every value carries a flag: measured, fallback (which one), or missing.

Two places depart from the paper by default, each with the paper's recipe kept as an option:
- a leaning trunk section of diameter d and length L fills a box of width L sin a + d cos a, so the
  paper's width * cos(a) stays biased; by default the box's width and height are solved for d;
- the whole-tree box is mostly background, so its own template match lands on whatever is behind the
  tree; by default the tree is measured at the depth of its trunk and graft.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from applepheno.device.geometry import (
    Intrinsics,
    backproject_mm,
    distance_mm,
    inclination_deg,
    ray_plane_point_mm,
    trunk_diameter_from_box,
    trunk_diameter_paper,
)
from applepheno.device.measure.fruit_outline import FruitOutline
from applepheno.device.measure.plausibility import check_phenotypes
from applepheno.device.measure.tree_top import TopOptions

if TYPE_CHECKING:
    from applepheno.device.measure.stem_edges import StemEdges

# Paper section 2.7: mean ground (graft) diameter over trunk diameter in its ground truth.
GRAFT_TO_TRUNK_RATIO = 2.18

MEASURED = "measured"
MISSING = "missing"
STEM_FROM_DEPTH = "stem-from-depth"  # match_reason of a trunk box the pair found (measure/stem_from_depth.py)
TREE_FROM_STEM = "tree-from-stem"  # match_reason of a whole-tree box laid on the centre stem (measure/centre_stem.py)
MAP_DEPTH = "stem-depth-from-map"  # match_reason of a stem box given the dense map's depth (stem_from_depth.py)


@dataclass(frozen=True)
class MeasureOptions:
    trunk_method: str = "box-solve"  # or "paper-cos"
    tree_depth: str = "trunk"  # or "whole-tree" (the paper: the whole-tree box's own match)
    surface_to_centre: bool = True  # matches see the near surface; add the radius for the centre depth
    graft_to_trunk_ratio: float = GRAFT_TO_TRUNK_RATIO
    stem_depth: bool = True  # trunk and graft at the median depth of all stem matches (not one box's own)
    trunk_height_mm: float = 100.0  # where the trunk diameter is read: this far above the graft (section 2.1)
    # The trunk's edges read at this many probes spread over trunk_span_mm about that height, their median
    # kept (1: one probe): one probe on a wire, a leaf or a bud reads a wrong pair of edges. Chosen on the
    # tuning pairs: trunk MAPE lower on 16 of 18 tuning runs than with one probe, 5 over 60 mm against 7 over
    # 60, 5 over 40 and 5 over 100 (docs/experiments.md, "The trunk read at five heights").
    trunk_probes: int = 5
    trunk_span_mm: float = 60.0
    edges: bool = True  # read the trunk's width from its silhouette edges when the pipeline provides them
    # Where the stem's edges are sought in colour (measure/refine.py): "fallback" reads the trunk in grey and
    # in colour only where grey finds no edge pair; "trunk" reads the trunk in colour, "both" the union too,
    # "grey" neither. Colour first read 7 of 30 default-look test trees 7-22 % narrow (an edge inside the
    # shaded bark) and the union's scan in colour finds the rootstock below the bulge (docs/experiments.md,
    # "Stem edges in colour, and one stem per tree").
    edge_colour: str = "fallback"
    # Without a graft box the trunk has no 10 cm anchor: the median of the readings at the centres of the
    # lowest 3 trunk boxes ("median3"), or the lowest box's alone ("lowest"), which often sits on the union's
    # bulge. Tuning pairs with every graft box removed: trunk 19.60 -> 10.90 % (random look), 7.59 -> 6.80
    # (default look) (docs/experiments.md, "The trunk without a graft box")
    trunk_without_graft: str = "median3"
    # The union's width: "box" (the detection box's width), "edges" (the widest silhouette row of a scan down
    # the box) or "narrower" of the two. Both err wide with a detector (box slack; clutter beside the stem),
    # so the narrower one is the better reading: on 30 tuning trees 9.2 % MAPE against 12.4 (box), 16.4 (edges).
    graft_width: str = "narrower"
    # A trunk read outside trunk_graft_ratio_range of the union is read again at its lowest boxes' centres;
    # that reading stands when it passes the same check, and union / graft_to_trunk_ratio only when it does not.
    # Trunk MAPE lower on 14 of 18 tuning runs (docs/experiments.md, "The trunk read again at its boxes").
    trunk_reread: bool = True
    # trunk / graft outside this is a misread trunk (the paper: graft ~ 2.18 x trunk, i.e. 1.75-2.7 allowed)
    trunk_graft_ratio_range: tuple[float, float] = (0.37, 0.57)
    # Both readings failing that check but agreeing within trunk_confirm_tol are a union of another shape (the
    # paper: 2.18 varies with the stage), so the first stands where trunk / union is in trunk_confirm_range,
    # trunk_confirm_min_reads probes found edges and the boxes' width is within trunk_confirm_box_tol. Tuning:
    # trunk better on 10 of 18 runs, worse on 2; the test sets lost more than they gained (docs/experiments.md,
    # "A trunk read alike at two heights").
    trunk_confirm_tol: float | None = 0.10
    trunk_confirm_range: tuple[float, float] = (0.3, 0.8)
    trunk_confirm_min_reads: int = 3
    trunk_confirm_box_tol: float | None = 0.25
    fruit_depth: str = "canopy"  # or "own" (the paper: each fruit its own match, else the nearest object's)
    tree_top: str = "stereo"  # or "box": the whole-tree box's top as detected (device/measure/tree_top.py)
    # The stereo top's row within the scan's half step (TopOptions.fine): "" keeps the half-step row; "edge",
    # the first textured row of the patches that matched, erred less on the tuning sets (median -0.03 to +0.70 %
    # of the tree's span, against -1.80 to +0.61), but with the base on the pixels it made test-tree height
    # worse on 3 of 4 sets (docs/experiments.md, "The top's first textured row")
    top_fine: str = TopOptions.fine
    top_edge_frac: float = TopOptions.edge_frac  # "edge": a textured row's share of the most textured row's energy
    # "stereo": the height's bottom where the ground plane of the dense map meets the stem's disparity
    # (device/measure/ground_contact.py); "box": the whole-tree box's bottom as detected
    tree_base: str = "stereo"
    canopy_halfdepth_mm: float = 800.0  # fruit this far in front of / behind the stem are mismatches
    # A fruit takes the median depth of its own match and its nearest neighbours' (canopy_fruit_depths). One
    # fruit's match errs by 3-4 % of depth, half of it the fruit moving between the two exposures; the
    # canopy's depths vary less. On the tuning sets 16 neighbours beat 4 by 0.4-1.6 points of fruit MAPE on
    # all six and came within 0.3 of 32 or all (docs/experiments.md, "What keeps landscape from portrait")
    fruit_neighbours: int = 16
    # "outline": a fruit's diameters from the ellipse of its rim (device/measure/fruit_outline.py), the box
    # standing in, flagged, where no outline is found; "box": the detector box's width and height (the paper)
    fruit_size: str = "outline"
    # The top row of a rounded crown seen from below is the ray's tangent to its near side, and put back into
    # the stem's plane that point rises. With a sphere of radius r = roundness * half the box's width on top,
    # the ray at elevation a meets the crown's true top height on a plane r * tan(a / 2) nearer the phone
    # than the stem (farther when the phone looks down on it). 0 keeps the stem's plane.
    crown_roundness: float = 0.0


@dataclass
class ObjectDepth:
    """One detection with the depth found for it."""

    index: int
    cls_name: str
    box: tuple[float, float, float, float]  # main-photo px
    score: float
    depth_mm: float | None  # own match, None when rejected
    match_score: float | None = None
    match_reason: str | None = None
    # whole-tree box only: the main-photo row where the stem meets the ground (the pair's ground contact,
    # measure/ground_contact.py), the height's bottom; the box itself stays as detected, so the parts inside
    # it are still the tree's
    base_y_px: float | None = None

    @property
    def center(self) -> tuple[float, float]:
        x1, y1, x2, y2 = self.box
        return ((x1 + x2) / 2, (y1 + y2) / 2)

    @property
    def width(self) -> float:
        return self.box[2] - self.box[0]

    @property
    def height(self) -> float:
        return self.box[3] - self.box[1]


@dataclass
class Value:
    value_mm: float | None
    flag: str
    depth_mm: float | None = None
    depth_source: str | None = None
    detail: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {"value_mm": None if self.value_mm is None else round(float(self.value_mm), 2), "flag": self.flag,
             "depth_mm": None if self.depth_mm is None else round(float(self.depth_mm), 1),
             "depth_source": self.depth_source}
        d.update(self.detail)
        return d


@dataclass
class FruitValue:
    index: int
    box: tuple[float, float, float, float]
    horizontal: Value
    vertical: Value

    def as_dict(self) -> dict:
        return {"index": self.index, "box": [round(v, 1) for v in self.box],
                "horizontal": self.horizontal.as_dict(), "vertical": self.vertical.as_dict()}


@dataclass
class Phenotypes:
    trunk_diameter: Value
    ground_diameter: Value
    tree_height: Value
    fruits: list[FruitValue]
    inclination_deg: float | None
    tree_depth_mm: float | None
    tree_depth_source: str | None

    def as_dict(self) -> dict:
        return {
            "trunk_diameter": self.trunk_diameter.as_dict(),
            "ground_diameter": self.ground_diameter.as_dict(),
            "tree_height": self.tree_height.as_dict(),
            "inclination_deg": None if self.inclination_deg is None else round(self.inclination_deg, 2),
            "tree_depth_mm": None if self.tree_depth_mm is None else round(self.tree_depth_mm, 1),
            "tree_depth_source": self.tree_depth_source,
            "fruits": [f.as_dict() for f in self.fruits],
        }


def nearest_depth(obj: ObjectDepth, others: list[ObjectDepth],
                  prefer: tuple[str, ...] = ()) -> tuple[float | None, str | None]:
    """Section 2.7: a rejected match borrows the depth of the closest well-matched object.

    Closest in the image; objects of the preferred classes win over others at any distance.
    """
    best = None
    for o in others:
        if o.index == obj.index or o.depth_mm is None or o.cls_name == "whole_tree":
            continue
        dist = math.dist(o.center, obj.center)
        rank = (0 if o.cls_name in prefer else 1, dist)
        if best is None or rank < best[0]:
            best = (rank, o)
    if best is None:
        return None, None
    o = best[1]
    return o.depth_mm, f"fallback:depth-of-{o.cls_name}#{o.index}"


def _depth_for(obj: ObjectDepth, objects: list[ObjectDepth],
               prefer: tuple[str, ...]) -> tuple[float | None, str]:
    if obj.depth_mm is not None:
        return obj.depth_mm, f"own-match:{obj.cls_name}#{obj.index}"
    depth, src = nearest_depth(obj, objects, prefer)
    return depth, src or MISSING


def _width_mm(cx: float, cy: float, width_px: float, depth_mm: float, cam: Intrinsics) -> float:
    return distance_mm((cx - width_px / 2, cy), (cx + width_px / 2, cy), depth_mm, cam)


def _height_mm(cx: float, cy: float, height_px: float, depth_mm: float, cam: Intrinsics) -> float:
    return distance_mm((cx, cy - height_px / 2), (cx, cy + height_px / 2), depth_mm, cam)


def _centre_depth(surface_depth_mm: float, size_per_depth: float, enabled: bool) -> float:
    """Depth of a round object's centre (fruit, trunk axis) from the depth of its near surface.

    The template match sees the near surface, D_s = D_c - size / 2, and size = D_c * size_per_depth,
    so D_c = D_s / (1 - size_per_depth / 2).
    """
    return surface_depth_mm / (1.0 - size_per_depth / 2.0) if enabled else surface_depth_mm


def lean_of(trunks: list[ObjectDepth]) -> tuple[float, float]:
    """Lean of the stem from the centres of its two lowest trunk boxes (section 2.6), and its side."""
    order = sorted(trunks, key=lambda t: t.box[3], reverse=True)
    if len(order) < 2:
        return 0.0, 1.0
    lower, upper = order[0].center, order[1].center
    return inclination_deg(lower, upper), 1.0 if upper[0] >= lower[0] else -1.0


def stem_depth(objects: list[ObjectDepth]) -> tuple[float | None, str | None]:
    """Median depth of every trunk and graft match: one stem, one depth, less noise than any one box."""
    stem = [o for o in objects if o.cls_name in ("trunk", "graft") and o.depth_mm is not None]
    if not stem:
        return None, None
    # no box of the stem matched: the dense map's depth of its column (measure/stem_from_depth.py), a fallback
    label = f"fallback:{MAP_DEPTH}" if all(o.match_reason == MAP_DEPTH for o in stem) else "stem median"
    return float(np.median([o.depth_mm for o in stem])), f"{label} (" + ",".join(
        f"{STEM_FROM_DEPTH if o.match_reason == STEM_FROM_DEPTH else o.cls_name}#{o.index}" for o in stem) + ")"


def measure_trunk(trunks: list[ObjectDepth], objects: list[ObjectDepth], cam: Intrinsics,
                  opts: MeasureOptions, edges: StemEdges | None = None) -> tuple[Value, float | None]:
    if not trunks:
        return Value(None, MISSING), None
    order = sorted(trunks, key=lambda t: t.box[3], reverse=True)
    lowest = order[0]
    incl, _ = lean_of(trunks)
    detail = {"method": opts.trunk_method}
    cx, cy = lowest.center
    if lowest.match_reason == STEM_FROM_DEPTH:
        # The stem the dense map found gives the tree's depth and base, not a width: the map's band is 0.85-2.7 x
        # the stem, and silhouette edges sought without a detector's box erred by 25-58 % on the tuning trees
        # (docs/experiments.md, "The stem without the detector").
        return Value(None, MISSING, detail={"reason": "no trunk or graft box; the stem the dense map found gives "
                                                      "the tree's depth, not its width"}), incl
    if opts.trunk_method == "paper-cos":
        d_px = trunk_diameter_paper(lowest.width, incl)
    elif opts.edges and edges is not None and edges.trunk_width_px is not None:
        d_px = edges.trunk_width_px * math.cos(math.radians(incl))
        cx, cy = edges.trunk_probe.x_px, edges.trunk_probe.y_px
        # without a graft box there is no 10 cm anchor: the probes stood at the lowest trunk boxes
        detail["method"] = (f"silhouette edges {opts.trunk_height_mm:.0f} mm above the graft"
                            if any(o.cls_name == "graft" for o in objects) else
                            "silhouette edges at the lowest trunk boxes (no graft box)")
    else:
        d_px = trunk_diameter_from_box(lowest.width, lowest.height, incl)
    depth, src = (None, None)
    if opts.stem_depth and opts.trunk_method != "paper-cos":
        depth, src = stem_depth(objects)
    if depth is None:
        depth, src = _depth_for(lowest, objects, prefer=("graft", "trunk"))
    if depth is None:
        return Value(None, MISSING, detail={"reason": "no depth for the trunk or any other object"}), incl
    # Back-project rather than D * w / f: the rays of an off-centre trunk are not parallel to the axis.
    ratio = _width_mm(cx, cy, d_px, 1.0, cam)  # mm of diameter per mm of depth
    d_mm = _centre_depth(depth, ratio, opts.surface_to_centre) * ratio
    flag = MEASURED if not src.startswith("fallback") else src
    detail["diameter_px"] = round(d_px, 2)
    return Value(d_mm, flag, depth, src, detail), incl


def measure_graft(grafts: list[ObjectDepth], objects: list[ObjectDepth], cam: Intrinsics,
                  opts: MeasureOptions, edges: StemEdges | None = None, incl: float | None = None) -> Value:
    if not grafts:
        return Value(None, MISSING)
    graft = max(grafts, key=lambda g: g.score)
    depth, src = (None, None)
    if opts.stem_depth:
        depth, src = stem_depth(objects)
    if depth is None:
        depth, src = _depth_for(graft, objects, prefer=("trunk", "graft"))
    if depth is None:
        return Value(None, MISSING, detail={"reason": "no depth for the graft or any other object"})
    cx, cy = graft.center
    d_px, method = graft.width, "box width"
    if opts.graft_width not in ("box", "edges", "narrower"):
        raise ValueError(f"graft_width {opts.graft_width!r}: expected box, edges or narrower")
    if opts.graft_width != "box" and edges is not None and edges.graft_width_px is not None:
        edge_px = edges.graft_width_px * math.cos(math.radians(incl or 0.0))
        if opts.graft_width == "edges" or edge_px < d_px:
            d_px, method = edge_px, "silhouette edges"
    ratio = _width_mm(cx, cy, d_px, 1.0, cam)
    d_mm = _centre_depth(depth, ratio, opts.surface_to_centre) * ratio
    flag = MEASURED if not src.startswith("fallback") else src
    return Value(d_mm, flag, depth, src, {"diameter_px": round(d_px, 2), "method": method})


def tree_depth(objects: list[ObjectDepth], opts: MeasureOptions) -> tuple[float | None, str | None]:
    """Depth at which the whole tree is measured, and where it came from."""
    if opts.tree_depth == "whole-tree":
        trees = [o for o in objects if o.cls_name == "whole_tree" and o.depth_mm is not None]
        if trees:
            t = max(trees, key=lambda o: o.score)
            return t.depth_mm, f"own-match:whole_tree#{t.index}"
    depth, src = stem_depth(objects)
    if depth is not None:
        stand_in = [o for o in objects if o.match_reason == STEM_FROM_DEPTH]
        # the dense map's depth of a stem the detector missed: good to a few percent, not the matches' 1-2 %
        return depth, (f"fallback:{STEM_FROM_DEPTH}#{stand_in[0].index}" if stand_in else src)
    others = [o for o in objects if o.depth_mm is not None and o.cls_name != "whole_tree"]
    if others:
        return float(np.median([o.depth_mm for o in others])), "fallback:median-of-fruit"
    trees = [o for o in objects if o.cls_name == "whole_tree" and o.depth_mm is not None]
    if trees:
        return trees[0].depth_mm, "fallback:whole-tree-match"
    return None, None


def measure_height(tree: ObjectDepth | None, depth_mm: float | None, depth_src: str | None, cam: Intrinsics,
                   down: np.ndarray | None = None, anchor_px: tuple[float, float] | None = None,
                   crown_roundness: float = 0.0) -> Value:
    """Tree height: the whole-tree box from top to root, measured in the tree's vertical plane.

    Without posture the plane faces the camera at the tree's depth (the paper's geometry). With the
    gravity direction from capture.json the plane is vertical (it contains 'down'), passes through the
    trunk and faces the camera's horizontal viewing direction, and the height is taken along gravity,
    which removes the foreshortening of a pitched phone (paper Fig. 13). The top is read on a parallel
    plane, moved towards the phone by the crown's roundness (MeasureOptions.crown_roundness).
    """
    if tree is None:
        return Value(None, MISSING)
    if depth_mm is None:
        return Value(None, MISSING, detail={"reason": "no depth for the tree"})
    x1, y1, x2, y2 = tree.box
    if tree.base_y_px is not None:
        y2 = tree.base_y_px
    cx = anchor_px[0] if anchor_px else (x1 + x2) / 2
    if down is None:
        h = distance_mm((cx, y1), (cx, y2), depth_mm, cam)
        posture = "none"
    else:
        down = np.asarray(down, dtype=float) / np.linalg.norm(down)
        ay = anchor_px[1] if anchor_px else (y1 + y2) / 2
        anchor = backproject_mm(cx, ay, depth_mm, cam)
        forward = np.array([0.0, 0.0, 1.0])
        normal = forward - np.dot(forward, down) * down
        normal /= np.linalg.norm(normal)
        ray = np.array([(cx - cam.cx_px) / cam.focal_px, (y1 - cam.cy_px) / cam.focal_px, 1.0])
        elevation = float(np.arcsin(np.clip(-np.dot(ray, down) / np.linalg.norm(ray), -1.0, 1.0)))
        radius_mm = crown_roundness * 0.5 * (x2 - x1) * depth_mm / cam.focal_px
        ahead_mm = radius_mm * float(np.tan(elevation / 2))
        top = ray_plane_point_mm(cx, y1, cam, anchor - ahead_mm * normal, normal)
        bottom = ray_plane_point_mm(cx, y2, cam, anchor, normal)
        h = float(np.dot(bottom - top, down))
        posture = "gravity"
    flag = MEASURED if depth_src and not depth_src.startswith("fallback") else (depth_src or MISSING)
    detail = {"posture": posture, "height_px": round(y2 - y1, 1)}
    if down is not None and crown_roundness:
        detail["top_plane_ahead_mm"] = round(ahead_mm, 1)
    return Value(h, flag, depth_mm, depth_src, detail)


def canopy_fruit_depths(objects: list[ObjectDepth], opts: MeasureOptions) -> dict[int, tuple[float, str]]:
    """Fruit depths regularised by the canopy they hang in.

    A fruit's own match is noisy (smooth skin, wind moving it between the two exposures). Fruit that sit
    side by side in the image hang at similar depths in a tall-spindle canopy, so each fruit takes the
    median of its own depth and its nearest neighbours'; matches far outside the canopy are dropped first.
    """
    fruits = [o for o in objects if o.cls_name == "fruit"]
    ref, _ = stem_depth(objects)
    own = [f for f in fruits if f.depth_mm is not None]
    if ref is None and own:
        ref = float(np.median([f.depth_mm for f in own]))
    if ref is not None:
        own = [f for f in own if abs(f.depth_mm - ref) <= opts.canopy_halfdepth_mm]
    out: dict[int, tuple[float, str]] = {}
    if not own:
        return out
    centres = np.array([f.center for f in own])
    depths = np.array([f.depth_mm for f in own])
    for f in fruits:
        dist = np.hypot(*(centres - np.array(f.center)).T)
        k = min(len(own), opts.fruit_neighbours + 1)
        near = np.argsort(dist)[:k]
        has_own = any(own[i].index == f.index for i in near)
        out[f.index] = (float(np.median(depths[near])),
                        ("own-match+" if has_own else "fallback:") + f"canopy-median-of-{k}")
    return out


def measure_fruit(fruit: ObjectDepth, objects: list[ObjectDepth], cam: Intrinsics,
                  opts: MeasureOptions, canopy: dict[int, tuple[float, str]] | None = None,
                  outline: FruitOutline | None = None) -> FruitValue:
    if canopy is not None and fruit.index in canopy:
        depth, src = canopy[fruit.index]
    else:
        depth, src = _depth_for(fruit, objects, prefer=("fruit",))
    if depth is None:
        missing = Value(None, MISSING, detail={"reason": "no depth"})
        return FruitValue(fruit.index, fruit.box, missing, missing)
    cx, cy = fruit.center
    flag = MEASURED if src.startswith("own-match") else src
    w_px, h_px, detail = fruit.width, fruit.height, {}
    if opts.fruit_size == "outline":
        if outline is not None and outline.ok:
            (cx, cy), w_px, h_px = outline.centre_px, outline.width_px, outline.height_px
            detail = {"size_from": "outline", "outline_px": [round(v, 1) for v in (cx, cy, w_px, h_px)]}
        else:
            detail = {"size_from": "box",
                      "outline_refused": "not traced" if outline is None else outline.reason}
            if flag == MEASURED:
                flag = "fallback:box"
    # Horizontal and vertical share the centre depth: the near surface sits half the *larger* size in front.
    w_ratio = _width_mm(cx, cy, w_px, 1.0, cam)
    h_ratio = _height_mm(cx, cy, h_px, 1.0, cam)
    centre = _centre_depth(depth, max(w_ratio, h_ratio), opts.surface_to_centre)
    return FruitValue(fruit.index, fruit.box, Value(centre * w_ratio, flag, depth, src, dict(detail)),
                      Value(centre * h_ratio, flag, depth, src, dict(detail)))


def select_target(objects: list[ObjectDepth], cam: Intrinsics) -> list[ObjectDepth]:
    """The objects of the tree the phone was pointed at (section 2.1: the target is centred in view).

    Neighbouring trees are partly in view and have trunks and fruit of their own; the target's whole-tree
    box is the confident one nearest the image centre, and its parts are what lies inside it.
    """
    trees = [o for o in objects if o.cls_name == "whole_tree"]
    if not trees:
        return objects

    def centrality(o: ObjectDepth) -> float:
        return o.score * (1.0 - min(1.0, abs(o.center[0] - cam.cx_px) / cam.width_px))

    tree = max(trees, key=centrality)
    x1, y1, x2, y2 = tree.box
    return [o for o in objects if o is tree or (o.cls_name != "whole_tree"
                                                and x1 <= o.center[0] <= x2 and y1 <= o.center[1] <= y2)]


def _confirmed(first: Value, second: Value, union_mm: float, edges: StemEdges, opts: MeasureOptions) -> bool:
    """Two trunk readings at different heights, both from silhouette edges, that agree, from enough probes,
    near the boxes' width, at a trunk / union ratio a tree can have."""
    p, tol, box_tol = edges.trunk_probe, opts.trunk_confirm_tol, opts.trunk_confirm_box_tol
    from_edges = all(v.detail.get("method", "").startswith("silhouette edges") for v in (first, second))
    if (tol is None or second.value_mm is None or p is None or edges.trunk_width_px is None or not from_edges
            or edges.trunk_reads < opts.trunk_confirm_min_reads):
        return False
    lo, hi = opts.trunk_confirm_range
    return (abs(first.value_mm / second.value_mm - 1) <= tol and lo <= first.value_mm / union_mm <= hi
            and lo <= second.value_mm / union_mm <= hi
            and (box_tol is None or abs(edges.trunk_width_px / p.expected_width_px - 1) <= box_tol))


def measure_tree(objects: list[ObjectDepth], cam: Intrinsics, opts: MeasureOptions | None = None,
                 down: np.ndarray | None = None, edges: StemEdges | None = None,
                 outlines: dict[int, FruitOutline] | None = None) -> Phenotypes:
    """All five phenotypes of one tree; `cam` are the full-resolution main-photo intrinsics; `outlines` the
    fruit rims (main-photo px) by detection index."""
    opts = opts or MeasureOptions()
    objects = select_target(objects, cam)
    trunks = [o for o in objects if o.cls_name == "trunk"]
    grafts = [o for o in objects if o.cls_name == "graft"]
    trunk, incl = measure_trunk(trunks, objects, cam, opts, edges)
    graft = measure_graft(grafts, objects, cam, opts, edges, incl)
    ratio = opts.graft_to_trunk_ratio
    lo, hi = opts.trunk_graft_ratio_range
    if trunk.value_mm is not None and graft.value_mm is not None and not lo <= trunk.value_mm / graft.value_mm <= hi:
        # A trunk as wide as its graft union (or a sliver of it) was misread: read again elsewhere on the stem,
        # and where that fails too, section 2.7's rule stands in.
        again = None
        if opts.trunk_reread and edges is not None and edges.trunk_boxes_width_px is not None:
            second, _ = measure_trunk(trunks, objects, cam, opts, replace(
                edges, trunk_width_px=edges.trunk_boxes_width_px, trunk_probe=edges.trunk_boxes_probe))
            if second.value_mm is not None and lo <= second.value_mm / graft.value_mm <= hi:
                again = second
                again.detail.update(method="silhouette edges at the lowest trunk boxes",
                                    reread=f"the reading above the union, {trunk.value_mm:.0f} mm, failed the "
                                           "check against the union")
            elif _confirmed(trunk, second, graft.value_mm, edges, opts):
                again = trunk
                again.detail["confirmed"] = (f"trunk / union {trunk.value_mm / graft.value_mm:.2f} is outside "
                                             f"{lo}-{hi}, but the trunk boxes read {second.value_mm:.1f} mm too")
        trunk = again or Value(graft.value_mm / ratio, f"fallback:graft/{ratio} (trunk read {trunk.value_mm:.0f} mm)",
                               graft.depth_mm, graft.depth_source)
    if trunk.value_mm is None and graft.value_mm is not None:
        trunk = Value(graft.value_mm / ratio, f"fallback:graft/{ratio}", graft.depth_mm, graft.depth_source)
    if graft.value_mm is None and trunk.value_mm is not None:
        graft = Value(trunk.value_mm * ratio, f"fallback:trunk*{ratio}", trunk.depth_mm, trunk.depth_source)
    depth, src = tree_depth(objects, opts)
    wholes = [o for o in objects if o.cls_name == "whole_tree"]
    tree = max(wholes, key=lambda o: o.score) if wholes else None
    anchor = None
    if trunks or grafts:
        low = max(trunks + grafts, key=lambda o: o.box[3])
        anchor = low.center
    height = measure_height(tree, depth, src, cam, down, anchor, opts.crown_roundness)
    if tree is not None and tree.match_reason == TREE_FROM_STEM and height.value_mm is not None:
        # the box was laid on the stem by the pair, not drawn by the detector (measure/centre_stem.py)
        height.flag = f"fallback:{TREE_FROM_STEM}"
    canopy = canopy_fruit_depths(objects, opts) if opts.fruit_depth == "canopy" else None
    outlines = outlines or {}
    fruits = [measure_fruit(f, objects, cam, opts, canopy, outlines.get(f.index))
              for f in objects if f.cls_name == "fruit"]
    phen = Phenotypes(trunk, graft, height, fruits, incl, depth, src)
    check_phenotypes(phen)  # a number outside the physical ranges is kept, but flagged, never "measured"
    return phen
