"""Ground truth of a rendered scene: the paper's phenotypes in mm and the labelled boxes in px.

Phenotypes are defined as the paper measures them (section 2.1): trunk diameter 10 cm above the graft,
ground diameter at the graft union, tree height from the root to the top of the highest branch, and
each fruit's horizontal and vertical diameter. Visibility comes from the id buffer, i.e. from what is
really seen in the main image.

Labels follow section 2.2 (Fig. 3-4): a box per fruit (its visible part), a graft box, the trunk as a
stack of boxes of similar size (section length 2 x trunk diameter, about 2:1 for an upright trunk)
from the graft to the first branches, each the image box of the section it covers (so they hug an
inclined trunk), and one box around the whole tree from root to top.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from applepheno.sim.cameras import ViewCamera
from applepheno.sim.foliage import _leaf_polygons
from applepheno.sim.primitives import _rim_points, _sphere_box, fruit_center_cam
from applepheno.sim.scene import Scene, Tree, Tube, perpendicular_basis
from applepheno.sim.shading import Frame

CLASS_NAMES = ["fruit", "graft", "trunk", "whole_tree"]
MIN_FRUIT_VISIBLE = 0.4  # fruit hidden more than 60 % is not labelled
MIN_TRUNK_VISIBLE = 0.4
MIN_BOX_PX = 2.0
# Nobody labels an apple a few pixels across: fruit boxes shorter than this fraction of the image's long
# side are left out (3.8 px at 640 px, 56 px at 64 MP).
MIN_FRUIT_BOX_FRACTION = 0.006


@dataclass(frozen=True)
class Label:
    cls: int
    box: tuple[float, float, float, float]  # x1 y1 x2 y2, main image px
    tree: int
    fruit: int = -1  # index into the tree's fruits (or -1)

    @property
    def name(self) -> str:
        return CLASS_NAMES[self.cls]


def _clip(box, w: int, h: int) -> tuple[float, float, float, float] | None:
    x1, y1, x2, y2 = (float(v) for v in box)
    x1, x2 = max(0.0, x1), min(float(w), x2)
    y1, y2 = max(0.0, y1), min(float(h), y2)
    if x2 - x1 < MIN_BOX_PX or y2 - y1 < MIN_BOX_PX:
        return None
    return (x1, y1, x2, y2)


def section_box(tube: Tube, s_lo: float, s_hi: float, cam: ViewCamera) -> tuple[float, float, float, float]:
    """Image box of a tube section: the hull of its rim circles along it (unclipped, px).

    Rims in between matter: the graft union bulges between the section's ends, and a box from the two
    end rims alone would cut the bulge off.
    """
    b1, b2 = perpendicular_basis(tube.axis)
    levels = np.linspace(max(0.0, s_lo), s_hi, 9)
    rims = np.concatenate([_rim_points(tube, float(s), b1, b2) for s in levels])
    px = cam.project(cam.to_cam(rims))
    return (float(px[:, 0].min()), float(px[:, 1].min()), float(px[:, 0].max() + 1), float(px[:, 1].max() + 1))


def graft_section(tree: Tree) -> tuple[float, float]:
    """The part of the trunk around the graft union that a labeller boxes as 'graft'."""
    sigma = _bulge_sigma(tree)
    return max(0.0, tree.graft_height_mm - 2.0 * sigma), tree.graft_height_mm + 1.5 * sigma


def _bulge_sigma(tree: Tree) -> float:
    # Half-width of the union bulge: where the radius profile falls to halfway between union and trunk.
    s = tree.trunk.s_knots
    r = tree.trunk.r_knots
    g = tree.graft_height_mm
    r_g = float(tree.trunk.radius_mm(g))
    r_t = float(tree.trunk.radius_mm(g + 100.0))
    above = (s > g) & (r < 0.5 * (r_g + r_t))
    half = float(s[above][0] - g) if above.any() else 30.0
    return half / 1.1774  # gaussian half-width at half maximum -> sigma


def trunk_sections(tree: Tree) -> list[tuple[float, float]]:
    """Equal trunk sections from the top of the graft box to the first branches, each ~2 diameters long."""
    start = graft_section(tree)[1]
    stop = tree.first_branch_s_mm
    length = 2.0 * tree.trunk_diameter_mm
    n = max(1, int(round((stop - start) / length)))
    edges = np.linspace(start, stop, n + 1)
    return [(float(edges[i]), float(edges[i + 1])) for i in range(n)]


def tree_box(tree: Tree, cam: ViewCamera) -> tuple[float, float, float, float] | None:
    """Image box of all of a tree: root, trunk, branches, leaves, fruit (unclipped, px)."""
    pts = []
    b1, b2 = perpendicular_basis(tree.trunk.axis)
    pts.append(cam.project(cam.to_cam(_rim_points(tree.trunk, 0.0, b1, b2))))
    for br in (tree.trunk, *tree.branches):
        ends = cam.to_cam(np.stack([br.point(0.0), br.point(br.length_mm)]))
        if np.all(ends[:, 2] > 0):
            pts.append(cam.project(ends))
    px, _, _, _, ok = _leaf_polygons(tree.leaves, cam)
    if ok.any():
        pts.append(px[ok].reshape(-1, 2))
    for f in tree.fruits:
        b = _sphere_box(fruit_center_cam(f, cam), max(f.r_equator_mm, f.r_polar_mm), cam)
        if b is not None:
            pts.append(np.array([[b[0], b[1]], [b[2], b[3]]]))
    allp = np.concatenate(pts)
    return (float(allp[:, 0].min()), float(allp[:, 1].min()), float(allp[:, 0].max() + 1),
            float(allp[:, 1].max() + 1))


def _visible_box(frame: Frame, obj_id: int, box) -> tuple[tuple[float, float, float, float] | None, int]:
    h, w = frame.ids.shape
    x0, y0 = max(0, int(math.floor(box[0]))), max(0, int(math.floor(box[1])))
    x1, y1 = min(w, int(math.ceil(box[2])) + 1), min(h, int(math.ceil(box[3])) + 1)
    if x1 <= x0 or y1 <= y0:
        return None, 0
    mask = frame.ids[y0:y1, x0:x1] == obj_id
    n = int(np.count_nonzero(mask))
    if not n:
        return None, 0
    rows = np.nonzero(mask.any(axis=1))[0]
    cols = np.nonzero(mask.any(axis=0))[0]
    return (float(x0 + cols[0]), float(y0 + rows[0]), float(x0 + cols[-1] + 1), float(y0 + rows[-1] + 1)), n


def _trunk_visible(frame: Frame, tree: Tree, box) -> float:
    """Fraction of a trunk section box that shows the trunk, relative to what the section would fill."""
    h, w = frame.ids.shape
    x0, y0 = max(0, int(box[0])), max(0, int(box[1]))
    x1, y1 = min(w, int(math.ceil(box[2]))), min(h, int(math.ceil(box[3])))
    if x1 <= x0 or y1 <= y0:
        return 0.0
    seen = np.count_nonzero(frame.ids[y0:y1, x0:x1] == tree.trunk.obj_id)
    return float(seen) / max(1.0, (x1 - x0) * (y1 - y0) * 0.6)


def fruit_truth(scene: Scene, main: ViewCamera, frame_main: Frame, frame_uw: Frame | None) -> list[dict]:
    out = []
    uw_counts = np.bincount(frame_uw.ids.ravel(), minlength=len(scene.objects)) if frame_uw is not None else None
    for f in scene.all_fruits():
        c = main.to_cam(f.center)
        sbox = _sphere_box(c, max(f.r_equator_mm, f.r_polar_mm), main)
        full = frame_main.silhouette_px.get(f.obj_id, 0)
        vis_box, n_vis = _visible_box(frame_main, f.obj_id, sbox) if sbox is not None else (None, 0)
        entry = {
            "id": f.obj_id, "tree": f.tree,
            "horizontal_diameter_mm": f.horizontal_diameter_mm, "vertical_diameter_mm": f.vertical_diameter_mm,
            "center_mm": [float(v) for v in c],
            "axis_main": [float(v) for v in main.dir_to_cam(f.axis)],
            "visible_fraction": (n_vis / full) if full else 0.0,
            "visible_box_px": list(vis_box) if vis_box else None,
            "box": list(vis_box) if vis_box else None,  # what a labeller draws (the visible part), main px
            "projected_box_px": list(sbox) if sbox is not None else None,
            "motion_mm": [float(v) for v in f.motion_mm],
        }
        if frame_uw is not None:
            full_uw = frame_uw.silhouette_px.get(f.obj_id, 0)
            n_uw = int(uw_counts[f.obj_id]) if full_uw else 0
            entry["visible_fraction_ultrawide"] = (n_uw / full_uw) if full_uw else 0.0
        out.append(entry)
    return out


def tree_truth(scene: Scene, tree: Tree, main: ViewCamera) -> dict:
    t = tree.trunk
    graft_c = main.to_cam(t.point(tree.graft_height_mm))
    base = main.to_cam(tree.base_mm)
    axis = main.dir_to_cam(t.axis)
    # Lean as the image shows it: the projected axis against the image vertical.
    p0 = main.project(main.to_cam(t.point(tree.graft_height_mm)))
    p1 = main.project(main.to_cam(t.point(tree.first_branch_s_mm)))
    image_incl = math.degrees(math.atan2(abs(p1[0] - p0[0]), abs(p1[1] - p0[1])))
    box = tree_box(tree, main)
    return {
        "index": tree.index, "row": tree.row, "target": tree.index == scene.target,
        "trunk_diameter_mm": float(2 * t.radius_mm(tree.graft_height_mm + 100.0)),
        "ground_diameter_mm": tree.ground_diameter_mm,
        "tree_height_mm": tree.height_mm,
        "graft_height_mm": tree.graft_height_mm,
        "graft_center_mm": [float(v) for v in graft_c],
        "graft_center_px": [float(v) for v in main.project(graft_c)],
        "trunk_base_mm": [float(v) for v in base],
        "trunk_axis_main": [float(v) for v in axis],
        "lean_deg": tree.lean_deg, "lean_azimuth_deg": tree.lean_azimuth_deg,
        "image_inclination_deg": image_incl,
        "first_branch_height_mm": float((t.point(tree.first_branch_s_mm) - tree.base_mm)[1] * -1.0),
        "distance_mm": float(np.linalg.norm(graft_c)),
        "n_fruit": len(tree.fruits),
        "box_px": list(box) if box else None,
    }


def labels_for(scene: Scene, main: ViewCamera, frame: Frame, fruits: list[dict]) -> list[Label]:
    """Labelled boxes in the main image (clipped), per the paper's strategy."""
    w, h = main.width_px, main.height_px
    labels: list[Label] = []
    index_in_tree = {f.obj_id: j for t in scene.trees for j, f in enumerate(t.fruits)}
    for fr in fruits:
        if fr["visible_fraction"] < MIN_FRUIT_VISIBLE or fr["visible_box_px"] is None:
            continue
        box = _clip(fr["visible_box_px"], w, h)
        if box and max(box[2] - box[0], box[3] - box[1]) >= MIN_FRUIT_BOX_FRACTION * max(w, h):
            labels.append(Label(0, box, fr["tree"], index_in_tree.get(fr["id"], -1)))
    for tree in scene.trees:
        if tree.row != 0:
            continue
        whole = tree_box(tree, main)
        if whole is None:
            continue
        inside = whole[0] >= 0 and whole[2] <= w and whole[1] >= 0 and whole[3] <= h
        is_target = tree.index == scene.target
        # Neighbours cut by the image edge keep only the parts that are wholly in the image.
        gb = section_box(tree.trunk, *graft_section(tree), main)
        g_in = gb[0] >= 0 and gb[2] <= w and gb[1] >= 0 and gb[3] <= h
        if (is_target or g_in) and _trunk_visible(frame, tree, gb) >= MIN_TRUNK_VISIBLE:
            box = _clip(gb, w, h)
            if box:
                labels.append(Label(1, box, tree.index))
        for s_lo, s_hi in trunk_sections(tree):
            tb = section_box(tree.trunk, s_lo, s_hi, main)
            t_in = tb[0] >= 0 and tb[2] <= w and tb[1] >= 0 and tb[3] <= h
            if (is_target or t_in) and _trunk_visible(frame, tree, tb) >= MIN_TRUNK_VISIBLE:
                box = _clip(tb, w, h)
                if box:
                    labels.append(Label(2, box, tree.index))
        if is_target or inside:
            box = _clip(whole, w, h)
            if box:
                labels.append(Label(3, box, tree.index))
    return labels


def scene_truth(scene: Scene, profile_name: str, main: ViewCamera, uw: ViewCamera, frame_main: Frame,
                frame_uw: Frame | None, scale: float, extra: dict | None = None) -> dict:
    from applepheno.sim.cameras import misalignment

    fruits = fruit_truth(scene, main, frame_main, frame_uw)
    labels = labels_for(scene, main, frame_main, fruits)
    rig = scene.rig
    m = misalignment(rig)
    down = main.dir_to_cam(np.array([0.0, 1.0, 0.0]))
    target = scene.trees[scene.target]
    trees = [tree_truth(scene, t, main) for t in scene.trees if t.row == 0]
    out = {
        "format": "applepheno-sim-truth/1",
        "seed": scene.seed,
        "phone": profile_name,
        "scale": scale,
        "units": "mm; px in the upright main image; 3D points in the main camera frame (X right, Y down, Z fwd)",
        "target_tree": scene.target,
        # The target's phenotypes again at the top level, as device/measure/evaluate.py reads them.
        **{k: v for k, v in tree_truth(scene, target, main).items()
           if k in ("trunk_diameter_mm", "ground_diameter_mm", "tree_height_mm")},
        "tree": tree_truth(scene, target, main),
        "trees": trees,
        "fruits": [f for f in fruits if f["tree"] == scene.target],
        "other_fruits": [f for f in fruits if f["tree"] != scene.target],
        "labels": [{"cls": lb.cls, "name": lb.name, "box_px": list(lb.box), "tree": lb.tree, "fruit": lb.fruit}
                   for lb in labels],
        "label_rules": {"min_fruit_visible_fraction": MIN_FRUIT_VISIBLE,
                        "min_fruit_box_fraction_of_long_side": MIN_FRUIT_BOX_FRACTION,
                        "trunk_section_length": "2 x trunk diameter", "fruit_box": "visible pixels"},
        "camera": {
            "distance_mm": rig.distance_mm, "height_mm": rig.camera_height_mm,
            "pitch_deg": rig.pitch_deg, "aim_pitch_deg": rig.aim_pitch_deg, "roll_deg": rig.roll_deg,
            "gravity_down_main": [float(v) for v in down],
            "main": {"focal_px": main.focal_px, "cx_px": main.cx_px, "cy_px": main.cy_px,
                     "width_px": main.width_px, "height_px": main.height_px},
            "ultrawide": {"focal_px": uw.focal_px, "cx_px": uw.cx_px, "cy_px": uw.cy_px,
                          "width_px": uw.width_px, "height_px": uw.height_px,
                          "center_in_main_mm": [float(v) for v in main.to_cam(uw.center_mm)]},
            "misalign_deg": list(rig.misalign_deg),
            "rotation_uw_from_main": m.tolist(),
            "rotation_main_from_uw": m.T.tolist(),
        },
        "knobs": {**asdict(scene.knobs), "drawn": {
            "uw_gain": rig.uw_gain, "uw_color_gain": list(rig.uw_color_gain),
            "uw_distortion_android_upright": list(rig.uw_distortion_android),
            "noise_sigma_main": rig.noise_sigma, "noise_sigma_ultrawide": rig.noise_sigma * 1.6,
            "jpeg_quality": rig.jpeg_quality, "sunny": scene.light.sunny, "cultivar": scene.cultivar,
            "sun_dir_main": [float(v) for v in main.dir_to_cam(scene.light.sun_dir)],
            "cloud_cover": scene.light.cloud_cover}},
    }
    if scene.style.name != "default":
        # The look (sim/styles.py). Left out for the default look, so its truth.json keeps the bytes it had
        # before looks existed; a truth.json without "style" is the default look.
        out = {"format": out["format"], "style": scene.style.name, **out}
    if extra:
        out.update(extra)
    return out
