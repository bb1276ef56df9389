"""Simulator geometry: exact pinhole projection through every phone's two cameras, determinism, and a
virtual-focal pair whose disparity is what the baseline predicts."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from applepheno.device.capture.profiles import list_profiles, load_profile
from applepheno.device.geometry import Intrinsics
from applepheno.device.stereo.virtual_focal import virtual_focal_fast, working_focal_px
from applepheno.sim.cameras import make_cameras
from applepheno.sim.pairs import pair_scene, render_pair
from applepheno.sim.render import render
from applepheno.sim.scene import Fruit, Knobs, assign_ids


def _lone_sphere_scene(profile, radius_mm: float, offset_cam: np.ndarray, which: str, scale: float):
    """A scene with nothing but one sphere at a known point of camera `which` (level, aligned phone)."""
    scene = pair_scene(profile, 0, Knobs.ideal())
    rig = replace(scene.rig, pitch_deg=0.0, roll_deg=0.0, misalign_deg=(0.0, 0.0, 0.0))
    main, uw = make_cameras(profile, rig, scale)
    cam = main if which == "main" else uw
    center = cam.center_mm + cam.r_cam_from_world.T @ offset_cam
    sphere = Fruit(center=center, axis=np.array([0.0, -1.0, 0.0]), r_equator_mm=radius_mm, r_polar_mm=radius_mm,
                   base_color=np.array([0.8, 0.2, 0.1]), blush_color=np.array([0.8, 0.2, 0.1]),
                   blush_dir=np.array([0.0, 0.0, -1.0]), blush_amount=0.0, tex_offset=(0.0, 0.0), tree=-1,
                   motion_mm=np.zeros(3))
    scene = replace(scene, rig=rig, trees=[], posts=[], wires=[], extra_fruits=[sphere])
    assign_ids(scene)
    return scene, cam, sphere


@pytest.mark.parametrize("phone", list_profiles())
@pytest.mark.parametrize("which", ["main", "ultrawide"])
def test_sphere_renders_with_the_pinhole_diameter(phone: str, which: str) -> None:
    prof = load_profile(phone)
    spec = prof.main if which == "main" else prof.ultrawide
    scale = 360.0 / spec.width_px  # every camera at ~360 px wide: the sphere spans ~200 px
    depth_mm, radius_mm = 700.0, 120.0
    scene, cam, sphere = _lone_sphere_scene(prof, radius_mm, np.array([0.0, 0.0, depth_mm]), which, scale)
    frame = render(scene, cam)
    mask = frame.ids == sphere.obj_id
    # Pinhole model: focal_px from the profile (scaled like a binned capture), exact silhouette of a sphere.
    focal_px = spec.focal_mm * 1000.0 / (spec.pixel_size_um * spec.width_px / cam.width_px)
    assert cam.focal_px == pytest.approx(focal_px, rel=1e-9)
    expected_d = 2.0 * focal_px * radius_mm / math.sqrt(depth_mm ** 2 - radius_mm ** 2)
    measured_d = 2.0 * math.sqrt(mask.sum() / math.pi)
    assert measured_d == pytest.approx(expected_d, rel=0.01)
    # The paper's Eq. 3 size (f * D / Z) agrees to the same tolerance at this size/depth ratio.
    assert measured_d == pytest.approx(focal_px * 2 * radius_mm / depth_mm, rel=0.02)
    ys, xs = np.nonzero(mask)
    assert xs.mean() == pytest.approx(cam.cx_px, abs=0.3)
    assert ys.mean() == pytest.approx(cam.cy_px, abs=0.3)
    # Width and height agree: square pixels, no hidden anisotropy.
    assert (xs.max() - xs.min() + 1) == pytest.approx(ys.max() - ys.min() + 1, abs=1)


def test_off_axis_sphere_lands_where_the_pinhole_projects_it() -> None:
    prof = load_profile("realme-gt-neo2")
    offset = np.array([180.0, -240.0, 900.0])
    scene, cam, sphere = _lone_sphere_scene(prof, 40.0, offset, "main", 0.06)
    frame = render(scene, cam)
    ys, xs = np.nonzero(frame.ids == sphere.obj_id)
    u = cam.focal_px * offset[0] / offset[2] + cam.cx_px
    v = cam.focal_px * offset[1] / offset[2] + cam.cy_px
    # An off-axis sphere images as an ellipse whose centre sits a hair outward of the projected centre.
    assert xs.mean() == pytest.approx(u, abs=0.5)
    assert ys.mean() == pytest.approx(v, abs=0.5)


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path) -> None:
    from applepheno.sim.pairs import make_pair

    prof = load_profile("huawei-p30")
    a = make_pair(prof, 11, 1, tmp_path / "a", 0.04, Knobs(), True, False)
    b = make_pair(prof, 11, 1, tmp_path / "b", 0.04, Knobs(), True, False)
    c = make_pair(prof, 12, 1, tmp_path / "c", 0.04, Knobs(), True, False)
    for name in ("main.jpg", "ultrawide.jpg", "truth.json", "capture.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "main.jpg").read_bytes() != (c / "main.jpg").read_bytes()
    assert (a / "truth.json").read_bytes() != (c / "truth.json").read_bytes()


def _match_shift(ref: np.ndarray, img: np.ndarray, x: float, y: float, half: int, search: int,
                 half_x: int | None = None) -> float:
    """Vertical shift of the patch of `ref` at (x, y) in `img` (NCC, parabolic sub-pixel)."""
    xi, yi = int(round(x)), int(round(y))
    hx = half if half_x is None else half_x
    patch = ref[yi - half:yi + half + 1, xi - hx:xi + hx + 1]
    strip = img[yi - half - search:yi + half + search + 1, xi - hx:xi + hx + 1]
    score = cv2.matchTemplate(strip, patch, cv2.TM_CCOEFF_NORMED)[:, 0]
    k = int(np.argmax(score))
    sub = 0.0
    if 0 < k < len(score) - 1:
        a, b, c = score[k - 1], score[k], score[k + 1]
        sub = 0.5 * (a - c) / (a - 2 * b + c)
    return (k + sub) - search


def test_virtual_focal_pair_has_the_baseline_disparity() -> None:
    prof = load_profile("realme-gt-neo2")
    knobs = Knobs.ideal()
    scene = pair_scene(prof, [3, 1], knobs, distance_mm=1800.0)
    scene.rig = replace(scene.rig, pitch_deg=0.0, roll_deg=0.0)
    pair = render_pair(prof, scene, 0.25)
    m, u = pair.main_cam, pair.uw_cam
    main_i = Intrinsics(m.focal_px, m.cx_px, m.cy_px, m.width_px, m.height_px)
    uw_i = Intrinsics(u.focal_px, u.cx_px, u.cy_px, u.width_px, u.height_px)
    focal = working_focal_px(main_i, uw_i)
    vp = virtual_focal_fast(pair.main_rgb, main_i, pair.uw_rgb, uw_i, prof.baseline_mm, focal)
    gm = cv2.cvtColor(vp.main, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gu = cv2.cvtColor(vp.ultrawide, cv2.COLOR_RGB2GRAY).astype(np.float32)
    s = vp.camera.main_scale
    # A nearer point: the nearest open patch of ground (grass or soil, textured in ground coordinates).
    fm = pair.frame_main
    open_ground = ((fm.ids == 0) & (fm.depth < scene.hedge_z_mm - 500.0)).astype(np.uint8)
    open_ground = cv2.erode(open_ground, np.ones((41, 41), np.uint8))
    ys, xs = np.nonzero(open_ground)
    assert len(xs), "no open view of the ground"
    k = int(np.argmax(ys - 0.2 * np.abs(xs - m.cx_px)))
    z = float(fm.depth[ys[k], xs[k]])
    expected = focal * prof.baseline_length_mm / z
    shift = _match_shift(gm, gu, (xs[k] + 0.5) * s - 0.5, (ys[k] + 0.5) * s - 0.5, half=5,
                         search=int(expected) + 5)
    assert -shift == pytest.approx(expected, abs=0.35)
    # A far point: the hedge (rows beyond the back row, ~9 m) where nothing stands in front of it.
    far_z = scene.hedge_z_mm
    hedge = ((pair.frame_main.ids == 0) & (np.abs(pair.frame_main.depth - far_z) < 1.0)).astype(np.uint8)
    hedge = cv2.erode(hedge, np.ones((81, 81), np.uint8))
    ys, xs = np.nonzero(hedge)
    assert len(xs), "no open view of the far hedge"
    k = int(np.argmin((xs - m.cx_px) ** 2 + (ys - m.cy_px) ** 2))
    far_shift = _match_shift(gm, gu, (xs[k] + 0.5) * s - 0.5, (ys[k] + 0.5) * s - 0.5, half=12, search=4)
    assert -far_shift == pytest.approx(focal * prof.baseline_length_mm / far_z, abs=0.3)


@pytest.mark.parametrize("phone", list_profiles())
def test_target_tree_fits_the_main_image_root_to_top(phone: str) -> None:
    from applepheno.sim.truth import tree_box

    prof = load_profile(phone)
    for i in range(12):
        scene = pair_scene(prof, [31, i], Knobs())
        main, _ = make_cameras(prof, scene.rig, 0.02)
        tree = scene.trees[scene.target]
        x1, y1, x2, y2 = tree_box(tree, main)
        assert y1 >= 0 and y2 <= main.height_px, (i, scene.rig.distance_mm, tree.height_mm)
        assert 1500 <= scene.rig.distance_mm <= 5000
        # Centred: the trunk at the graft is near the middle third of the image width.
        gx = main.project(main.to_cam(tree.trunk.point(tree.graft_height_mm)))[0]
        assert main.width_px / 3 < gx < 2 * main.width_px / 3


def test_recorded_misalignment_is_the_rendered_one() -> None:
    """Undoing truth's rotation_main_from_uw (as capture.json records it) re-aligns a misaligned pair."""
    prof = load_profile("realme-gt-neo2")
    knobs = Knobs.ideal()
    scene = pair_scene(prof, [3, 1], knobs, distance_mm=1800.0)
    scene.rig = replace(scene.rig, pitch_deg=0.0, roll_deg=0.0, misalign_deg=(0.35, -0.25, 0.3))
    pair = render_pair(prof, scene, 0.25)
    m, u = pair.main_cam, pair.uw_cam
    focal = working_focal_px(m.intrinsics, u.intrinsics)
    rot = np.array(pair.truth["camera"]["rotation_main_from_uw"])
    fm = pair.frame_main
    hedge = ((fm.ids == 0) & (np.abs(fm.depth - scene.hedge_z_mm) < 1.0)).astype(np.uint8)
    ys, xs = np.nonzero(cv2.erode(hedge, np.ones((81, 81), np.uint8)))
    assert len(xs)
    k = int(np.argmin((xs - m.cx_px) ** 2 + (ys - m.cy_px) ** 2))
    expected = focal * prof.baseline_length_mm / scene.hedge_z_mm
    shifts = []
    for rotation in (rot, None):
        vp = virtual_focal_fast(pair.main_rgb, m.intrinsics, pair.uw_rgb, u.intrinsics, prof.baseline_mm, focal,
                                rotation=rotation)
        gm = cv2.cvtColor(vp.main, cv2.COLOR_RGB2GRAY).astype(np.float32)
        gu = cv2.cvtColor(vp.ultrawide, cv2.COLOR_RGB2GRAY).astype(np.float32)
        s = vp.camera.main_scale
        shifts.append(-_match_shift(gm, gu, (xs[k] + 0.5) * s - 0.5, (ys[k] + 0.5) * s - 0.5, half=12, search=9))
    assert shifts[0] == pytest.approx(expected, abs=0.3)
    # Without the rotation the 0.35 degree pitch of the module shows as ~4.5 px of false disparity.
    assert abs(shifts[1] - expected) > 2.0
