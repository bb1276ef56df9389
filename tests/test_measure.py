"""Measuring on hand-made detections: geometry, fallbacks and flags."""

import math

import numpy as np
import pytest

from applepheno.device.geometry import Intrinsics, project_px
from applepheno.device.measure.fruit_outline import FruitOutline
from applepheno.device.measure.phenotypes import MeasureOptions, ObjectDepth, measure_tree

CAM = Intrinsics(focal_px=3000.0, cx_px=1499.5, cy_px=1999.5, width_px=3000, height_px=4000)


def sphere_box(centre_mm, diameter_h_mm, diameter_v_mm, cam=CAM):
    """Exact image box of an ellipsoid-ish fruit facing the camera (silhouette of its extremes)."""
    x, y, z = centre_mm
    pts = np.array([[x - diameter_h_mm / 2, y, z], [x + diameter_h_mm / 2, y, z],
                    [x, y - diameter_v_mm / 2, z], [x, y + diameter_v_mm / 2, z]])
    px = project_px(pts, cam)
    return (px[0, 0], px[2, 1], px[1, 0], px[3, 1])


def leaning_section_box(bottom_mm, length_mm, diameter_mm, lean_deg, cam=CAM):
    """Box of a cylinder section of diameter d leaning by `lean_deg` in the image plane, at one depth."""
    a = math.radians(lean_deg)
    axis = np.array([math.sin(a), -math.cos(a), 0.0])
    perp = np.array([math.cos(a), math.sin(a), 0.0])
    b = np.asarray(bottom_mm, float)
    corners = [b + s * perp * diameter_mm / 2 + t * axis * length_mm for s in (-1, 1) for t in (0, 1)]
    px = project_px(np.array(corners), cam)
    return (px[:, 0].min(), px[:, 1].min(), px[:, 0].max(), px[:, 1].max())


def obj(i, name, box, depth, score=0.9):
    return ObjectDepth(i, name, tuple(float(v) for v in box), score, depth)


def test_fruit_size_from_surface_depth():
    centre = (150.0, -300.0, 2500.0)
    box = sphere_box(centre, 80.0, 72.0)
    surface_depth = centre[2] - 40.0  # the match sees the near surface
    # the fruit's rim traced as the box's own extents: measured, and the diameters are the box's
    rim = FruitOutline(True, box[2] - box[0], box[3] - box[1], ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2))
    ph = measure_tree([obj(0, "fruit", box, surface_depth)], CAM, outlines={0: rim})
    f = ph.fruits[0]
    assert f.horizontal.flag == "measured" and f.horizontal.detail["size_from"] == "outline"
    assert f.horizontal.value_mm == pytest.approx(80.0, rel=0.01)
    assert f.vertical.value_mm == pytest.approx(72.0, rel=0.01)
    # with no outline, the box gives the same numbers, but flagged as the fallback it is
    boxed = measure_tree([obj(0, "fruit", box, surface_depth)], CAM).fruits[0]
    assert boxed.horizontal.flag == "fallback:box" and boxed.horizontal.detail["outline_refused"] == "not traced"
    assert boxed.horizontal.value_mm == pytest.approx(f.horizontal.value_mm, rel=1e-9)
    # without the surface-to-centre correction the fruit comes out small by about radius / depth
    plain = measure_tree([obj(0, "fruit", box, surface_depth)], CAM, MeasureOptions(surface_to_centre=False))
    assert plain.fruits[0].horizontal.value_mm < 80.0 * (1 - 0.01)


@pytest.mark.parametrize("lean", [0.0, 8.0, 15.0])
def test_leaning_trunk_box_solve_beats_paper_cos(lean):
    d, depth = 30.0, 2500.0
    lower = leaning_section_box((0.0, 900.0, depth), 60.0, d, lean)
    upper = leaning_section_box((60.0 * math.sin(math.radians(lean)), 840.0, depth), 60.0, d, lean)
    # surface depth of the trunk is its axis depth minus the radius
    objects = [obj(0, "trunk", lower, depth - d / 2), obj(1, "trunk", upper, depth - d / 2)]
    solved = measure_tree(objects, CAM).trunk_diameter
    paper = measure_tree(objects, CAM, MeasureOptions(trunk_method="paper-cos")).trunk_diameter
    assert solved.flag == "measured"
    assert solved.value_mm == pytest.approx(d, rel=0.02)
    if lean >= 8:
        # the paper's width*cos(a) keeps the L*sin(a) term of the box width
        assert abs(paper.value_mm - d) > 3 * abs(solved.value_mm - d)


def test_trunk_missing_falls_back_to_graft_ratio():
    graft = sphere_box((0.0, 1000.0, 2500.0), 65.4, 50.0)
    ph = measure_tree([obj(0, "graft", graft, 2500.0 - 32.7)], CAM)
    assert ph.ground_diameter.flag == "measured"
    assert ph.trunk_diameter.flag == "fallback:graft/2.18"
    assert ph.trunk_diameter.value_mm == pytest.approx(ph.ground_diameter.value_mm / 2.18)


def test_graft_missing_falls_back_to_trunk_ratio():
    trunk = leaning_section_box((0.0, 900.0, 2500.0), 60.0, 30.0, 0.0)
    ph = measure_tree([obj(0, "trunk", trunk, 2485.0)], CAM)
    assert ph.ground_diameter.flag == "fallback:trunk*2.18"
    assert ph.ground_diameter.value_mm == pytest.approx(ph.trunk_diameter.value_mm * 2.18)


def test_rejected_match_borrows_nearest_depth_and_says_so():
    trunk = leaning_section_box((0.0, 900.0, 2500.0), 60.0, 30.0, 0.0)
    graft = sphere_box((0.0, 1000.0, 2500.0), 65.0, 50.0)
    far_fruit = sphere_box((600.0, -800.0, 2400.0), 70.0, 70.0)
    objects = [obj(0, "trunk", trunk, None), obj(1, "graft", graft, 2467.5), obj(2, "fruit", far_fruit, 2365.0)]
    ph = measure_tree(objects, CAM, MeasureOptions(stem_depth=False))
    assert ph.trunk_diameter.flag == "fallback:depth-of-graft#1"
    assert ph.trunk_diameter.depth_mm == pytest.approx(2467.5)
    assert ph.trunk_diameter.value_mm == pytest.approx(30.0, rel=0.03)
    # by default the stem is one object: the trunk takes the median of the stem's good matches
    ph = measure_tree(objects, CAM)
    assert ph.trunk_diameter.flag == "measured"
    assert ph.trunk_diameter.depth_source == "stem median (graft#1)"
    # a fruit whose match failed borrows the nearest fruit's depth, and says so
    objects.append(obj(3, "fruit", sphere_box((640.0, -700.0, 2400.0), 70.0, 70.0), None))
    ph = measure_tree(objects, CAM, MeasureOptions(fruit_depth="own"))
    assert ph.fruits[1].horizontal.flag == "fallback:depth-of-fruit#2"
    ph = measure_tree(objects, CAM)
    assert ph.fruits[1].horizontal.flag.startswith("fallback:canopy-median")
    assert ph.fruits[1].horizontal.depth_mm == pytest.approx(2365.0)


def test_canopy_median_overrules_a_mismatched_fruit():
    depth = 2500.0
    trunk = leaning_section_box((0.0, 900.0, depth), 60.0, 30.0, 0.0)
    objects = [obj(0, "trunk", trunk, depth - 15.0)]
    for i, (x, y) in enumerate([(0, -600), (120, -650), (-110, -560), (60, -500), (-40, -700)]):
        z = depth + 40.0 * (i - 2)
        objects.append(obj(i + 1, "fruit", sphere_box((x, y, z), 75.0, 75.0), z - 37.5))
    objects[3] = obj(3, "fruit", objects[3].box, 4100.0)  # its match landed on the back row
    own = measure_tree(objects, CAM, MeasureOptions(fruit_depth="own"))
    ours = measure_tree(objects, CAM)
    assert own.fruits[2].horizontal.value_mm > 1.5 * 75.0
    for f in ours.fruits:
        assert f.horizontal.value_mm == pytest.approx(75.0, rel=0.06)


def test_a_canopy_of_noisy_matches_is_read_at_its_shared_depth():
    # Each fruit's own match errs by ~4 % (smooth skin, the fruit moving between the exposures) while the
    # fruit of a hedge-like canopy hang within +-60 mm of one depth (+-2 %). Where the matches scatter more
    # than the canopy does, more neighbours give better sizes (five canopies of 24 fruit). Mutation caught:
    # the default back to 4 neighbours, or the fruit's own match alone.
    depth = 3000.0
    trunk = leaning_section_box((0.0, 900.0, depth), 60.0, 30.0, 0.0)
    canopies = []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        objects = [obj(0, "trunk", trunk, depth - 15.0)]
        for i in range(24):
            x, y, z = rng.uniform(-700, 700), rng.uniform(-1500, -400), depth + rng.uniform(-60, 60)
            match_mm = (z - 37.5) * (1 + rng.normal(0, 0.04))
            objects.append(obj(i + 1, "fruit", sphere_box((x, y, z), 75.0, 75.0), match_mm))
        canopies.append(objects)

    def size_error_pct(opts):
        return 100 * np.mean([abs(f.horizontal.value_mm / 75.0 - 1)
                              for objects in canopies for f in measure_tree(objects, CAM, opts).fruits])

    own = size_error_pct(MeasureOptions(fruit_depth="own"))
    four = size_error_pct(MeasureOptions(fruit_neighbours=4))
    default = size_error_pct(MeasureOptions())
    assert own > 2.5 and default < 0.85 * four < own, (own, four, default)


def test_no_detections_gives_missing_flags():
    ph = measure_tree([], CAM)
    for v in (ph.trunk_diameter, ph.ground_diameter, ph.tree_height):
        assert v.value_mm is None and v.flag == "missing"
    assert ph.fruits == []


def test_tree_height_uses_trunk_depth_not_whole_tree_match():
    depth = 2500.0
    top, bottom = np.array([0.0, -1800.0, depth]), np.array([0.0, 1100.0, depth])
    (x1, y1), (x2, y2) = project_px(np.array([top - [700, 0, 0], bottom + [700, 0, 0]]), CAM)
    whole = (x1, y1, x2, y2)
    trunk = leaning_section_box((0.0, 900.0, depth), 60.0, 30.0, 0.0)
    # the whole-tree box's own match landed on the back row, 3.5 m further away
    objects = [obj(0, "whole_tree", whole, depth + 3500.0), obj(1, "trunk", trunk, depth - 15.0)]
    ours = measure_tree(objects, CAM).tree_height
    paper = measure_tree(objects, CAM, MeasureOptions(tree_depth="whole-tree")).tree_height
    assert ours.value_mm == pytest.approx(2900.0, rel=0.01)
    assert "trunk" in ours.depth_source
    assert paper.depth_source.startswith("own-match:whole_tree")
    assert paper.value_mm > 1.5 * ours.value_mm


def test_the_pairs_base_sets_the_heights_bottom_but_keeps_the_trees_parts():
    """Mutation caught: the base written into the whole-tree box's bottom. A base read above the graft box's
    centre then took the graft from the tree: the ground came from the trunk x 2.18 and not its own box."""
    depth = 2500.0
    top, root = np.array([0.0, -1800.0, depth]), np.array([0.0, 1300.0, depth])
    (x1, y1), (x2, y2) = project_px(np.array([top - [700, 0, 0], root + [700, 0, 0]]), CAM)
    trunk = leaning_section_box((0.0, 1000.0, depth), 60.0, 30.0, 0.0)
    graft = sphere_box((0.0, 1180.0, depth), 65.4, 60.0)
    base_y = float(project_px(np.array([[0.0, 1100.0, depth]]), CAM)[0, 1])  # above the graft's centre
    tree = ObjectDepth(0, "whole_tree", (x1, y1, x2, y2), 0.9, None, base_y_px=base_y)
    ph = measure_tree([tree, obj(1, "trunk", trunk, depth - 15.0), obj(2, "graft", graft, depth - 32.7)], CAM)
    assert ph.ground_diameter.flag == "measured"
    assert ph.ground_diameter.value_mm == pytest.approx(65.4, rel=0.03)
    assert ph.tree_height.value_mm == pytest.approx(2900.0, rel=0.01)  # top to the base, not to the box's end
    cut = ObjectDepth(0, "whole_tree", (x1, y1, x2, base_y), 0.9, None)  # the mutation: the box cut at the base
    lost = measure_tree([cut, obj(1, "trunk", trunk, depth - 15.0), obj(2, "graft", graft, depth - 32.7)], CAM)
    assert lost.ground_diameter.flag.startswith("fallback:trunk")


def test_tree_height_along_gravity_with_pitched_phone():
    """A phone pitched down by 10 degrees: measuring in the image plane foreshortens, gravity does not."""
    pitch = math.radians(10.0)
    # camera frame rotated about X: world 'down' seen from the pitched camera
    r = np.array([[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]])
    down = r @ np.array([0.0, 1.0, 0.0])
    base_world, top_world = np.array([0.0, 1100.0, 2600.0]), np.array([0.0, -1800.0, 2600.0])
    base, top = r @ base_world, r @ top_world
    (x1, y1), (x2, y2) = project_px(np.array([top, base]), CAM)
    whole = (x1 - 300, y1, x2 + 300, y2)
    trunk_c = r @ np.array([0.0, 1000.0, 2600.0])
    tc = project_px(trunk_c, CAM)
    trunk = (tc[0] - 18, tc[1] - 36, tc[0] + 18, tc[1] + 36)
    objects = [obj(0, "whole_tree", whole, None), obj(1, "trunk", trunk, float(trunk_c[2]))]
    with_gravity = measure_tree(objects, CAM, down=down).tree_height
    assert with_gravity.detail["posture"] == "gravity"
    assert with_gravity.value_mm == pytest.approx(2900.0, rel=0.01)


def test_neighbouring_trees_parts_are_not_measured():
    depth = 2500.0
    target_whole = (1000.0, 300.0, 2000.0, 3500.0)
    neighbour_whole = (0.0, 500.0, 600.0, 3400.0)
    target_trunk = leaning_section_box((0.0, 900.0, depth), 60.0, 30.0, 0.0)
    neighbour_trunk = leaning_section_box((-1200.0, 1000.0, depth + 200), 60.0, 55.0, 0.0)  # lower in the image
    objects = [obj(0, "whole_tree", target_whole, None, 0.9), obj(1, "whole_tree", neighbour_whole, None, 0.95),
               obj(2, "trunk", target_trunk, depth - 15), obj(3, "trunk", neighbour_trunk, depth + 172.5),
               obj(4, "fruit", sphere_box((-1300.0, 0.0, depth), 70, 70), depth - 35)]
    ph = measure_tree(objects, CAM)
    assert ph.trunk_diameter.value_mm == pytest.approx(30.0, rel=0.02)
    assert ph.fruits == []


def test_trunk_as_wide_as_its_graft_falls_back_to_the_ratio():
    depth = 2500.0
    graft = sphere_box((0.0, 1000.0, depth), 66.0, 50.0)
    # a trunk box that is really the union's flare: 60 mm against a 66 mm union
    trunk = leaning_section_box((0.0, 900.0, depth), 100.0, 60.0, 0.0)
    ph = measure_tree([obj(0, "graft", graft, depth - 33.0), obj(1, "trunk", trunk, depth - 30.0)], CAM)
    assert ph.trunk_diameter.flag.startswith("fallback:graft/2.18")
    assert ph.trunk_diameter.value_mm == pytest.approx(ph.ground_diameter.value_mm / 2.18)
    plausible = leaning_section_box((0.0, 900.0, depth), 60.0, 30.0, 0.0)
    ph = measure_tree([obj(0, "graft", graft, depth - 33.0), obj(1, "trunk", plausible, depth - 15.0)], CAM)
    assert ph.trunk_diameter.flag == "measured"


def test_graft_width_narrower_of_box_and_edges():
    from applepheno.device.measure.phenotypes import measure_graft
    from applepheno.device.measure.stem_edges import StemEdges

    cam = Intrinsics(3000.0, 1499.5, 1999.5, 3000, 4000)
    graft = obj(0, "graft", (1450, 3000, 1550, 3150), 3000.0)  # 100 px wide box
    objects = [graft]

    def ground(mode, edge_px):
        edges = StemEdges(None, None, edge_px, None)
        return measure_graft([graft], objects, cam, MeasureOptions(graft_width=mode), edges, 0.0)

    box_mm = ground("box", 80.0).value_mm
    assert ground("box", 80.0).detail["method"] == "box width"
    narrower = ground("narrower", 80.0)
    assert narrower.detail["method"] == "silhouette edges" and narrower.value_mm < box_mm
    assert abs(narrower.value_mm / box_mm - 0.8) < 0.01
    assert ground("narrower", 120.0).value_mm == box_mm  # wider edges: the box stands
    assert ground("narrower", None).value_mm == box_mm  # edges unread: the box stands
    assert ground("edges", 120.0).value_mm > box_mm


@pytest.mark.parametrize("eye_mm", [1200.0, 4500.0])  # looking up at the crown, and down on it from a mast
def test_round_crown_top_read_on_the_tangent_plane(eye_mm):
    """A spherical crown's top row is the ray's tangent to it: in the stem's plane that ray runs high, and
    with `crown_roundness` 1 the sphere of the box's half-width puts it back at the true top."""
    depth, height, radius = 3000.0, 3000.0, 600.0
    down = np.array([0.0, 1.0, 0.0])  # the phone held level
    centre_y = eye_mm - height + radius  # camera frame: y grows downwards, the eye at 0
    # the upper tangent from the eye to the circle in the stem's vertical plane (x = 0)
    dist = math.hypot(depth, centre_y)
    tangent = math.atan2(centre_y, depth) - math.asin(radius / dist)
    top_row = CAM.cy_px + CAM.focal_px * math.tan(tangent)
    base_row = CAM.cy_px + CAM.focal_px * eye_mm / depth
    half_w = CAM.focal_px * radius / depth
    whole = (CAM.cx_px - half_w, top_row, CAM.cx_px + half_w, base_row)
    trunk_c = np.array([0.0, eye_mm - 300.0, depth])
    tc = project_px(trunk_c, CAM)
    trunk = (tc[0] - 18, tc[1] - 36, tc[0] + 18, tc[1] + 36)
    objects = [obj(0, "whole_tree", whole, None), obj(1, "trunk", trunk, depth)]
    plane = measure_tree(objects, CAM, down=down).tree_height.value_mm
    sphere = measure_tree(objects, CAM, MeasureOptions(crown_roundness=1.0), down=down).tree_height.value_mm
    assert plane > height + 20.0  # the stem's plane alone reads the crown tall, from below and from above
    assert sphere == pytest.approx(height, abs=3.0)


def test_a_trunk_failing_the_union_check_is_read_again_at_its_boxes():
    # The trunk's reading above the union fails the check against it (a flare, a bud): its reading at the
    # lowest trunk boxes stands when that one passes, and union / 2.18 only when it fails too. Mutations
    # caught: no second reading (the ratio always stands in), or the second reading kept unchecked.
    from applepheno.device.measure.stem_edges import StemEdges, StemProbe

    cam = Intrinsics(3000.0, 1499.5, 1999.5, 3000, 4000)
    above, at_boxes = StemProbe(1500.0, 2900.0, 50.0, 40.0, 0.0, 1.0), StemProbe(1500.0, 2700.0, 50.0, 40.0, 0.0, 1.0)
    depth = 3000.0
    objects = [obj(0, "graft", (1450, 3000, 1550, 3150), depth),  # a 100 px union
               obj(1, "trunk", (1475, 2700, 1525, 2850), depth),
               obj(2, "trunk", (1475, 2550, 1525, 2700), depth)]

    def trunk(boxes_px, reread=True):
        edges = StemEdges(70.0, above, 100.0, None, boxes_px, at_boxes)  # 70 px above the union: 0.7 x it
        return measure_tree(objects, cam, MeasureOptions(trunk_reread=reread), edges=edges).trunk_diameter

    union_mm = measure_tree(objects, cam, edges=StemEdges(45.0, above, 100.0, None)).ground_diameter.value_mm
    again = trunk(45.0)
    assert again.flag == "measured" and again.detail["method"] == "silhouette edges at the lowest trunk boxes"
    assert again.value_mm == pytest.approx(0.45 * union_mm, rel=0.01)
    assert trunk(45.0, reread=False).flag.startswith("fallback:graft/2.18")
    failed = trunk(90.0)  # the second reading is as wide as the union too
    assert failed.flag.startswith("fallback:graft/2.18")
    assert failed.value_mm == pytest.approx(union_mm / 2.18)


def test_a_trunk_read_alike_at_two_heights_stands_outside_the_papers_ratio():
    # A union only 1.5 x its trunk (the paper's 2.18 varies with the stage): the reading above the union and
    # the one at the trunk boxes both fail the 0.37-0.57 check, and agree. The first stands, measured. Union /
    # 2.18 still stands in where they disagree, where either is nearly as wide as its union or under 0.3 of
    # it, where fewer than 3 of the 5 probes found edges, where the boxes are far narrower, or where the
    # readings are box widths (paper-cos). Mutations caught, each by its case: no agreement asked, no range
    # (or none on the second, or no lower end), no count of probes (or 4 asked), no box check (or the box
    # asked of the second reading), not asking that both come from edges, the second reading kept instead.
    from applepheno.device.measure.stem_edges import StemEdges, StemProbe

    cam = Intrinsics(3000.0, 1499.5, 1999.5, 3000, 4000)
    objects = [obj(0, "graft", (1450, 3000, 1550, 3150), 3000.0),  # a 100 px union
               obj(1, "trunk", (1465, 2700, 1535, 2850), 3000.0),
               obj(2, "trunk", (1465, 2550, 1535, 2700), 3000.0)]

    def trunk(first_px, boxes_px, reads=5, box_px=70.0, o=None):
        above = StemProbe(1500.0, 2900.0, box_px, 40.0, 0.0, 1.0)
        at_boxes = StemProbe(1500.0, 2700.0, box_px, 40.0, 0.0, 1.0)
        edges = StemEdges(first_px, above, 100.0, None, boxes_px, at_boxes, reads)
        return measure_tree(objects, cam, o or MeasureOptions(), edges=edges).trunk_diameter

    probe = StemProbe(1500.0, 2900.0, 70.0, 40.0, 0.0, 1.0)
    union_mm = measure_tree(objects, cam, edges=StemEdges(45.0, probe, 100.0, None)).ground_diameter.value_mm
    alike = trunk(66.0, 63.0)
    assert alike.flag == "measured" and "confirmed" in alike.detail
    assert alike.value_mm == pytest.approx(0.66 * union_mm, rel=0.01)
    fallback = pytest.approx(union_mm / 2.18)
    assert trunk(66.0, 63.0, o=MeasureOptions(trunk_confirm_tol=None)).value_mm == fallback  # the rule off
    assert trunk(66.0, 78.0).value_mm == fallback  # 18 % apart: one of them is misread
    assert trunk(85.0, 84.0).value_mm == fallback  # alike, but 0.85 of the union
    assert trunk(66.0, 63.0, reads=2).value_mm == fallback  # two probes of five found edges
    assert trunk(66.0, 63.0, box_px=50.0).value_mm == fallback  # the boxes say 50 px
    assert trunk(31.0, 29.0, box_px=31.0).value_mm == fallback  # alike, but the second under 0.3 of the union
    assert trunk(66.0, 63.0, reads=3).flag == "measured"  # three probes are enough
    assert trunk(66.0, 72.0, box_px=53.0).flag == "measured"  # the box is asked of the first reading only
    # the paper's box-width trunk is one reading, however often it is taken: nothing to confirm it
    assert trunk(66.0, 63.0, o=MeasureOptions(trunk_method="paper-cos")).flag.startswith("fallback:graft/2.18")
