"""Simulator outputs: labels inside the image and consistent with truth, EXIF and capture.json that the
foundation reads back, the rendered lens distortion being the one capture.json describes, YOLO datasets."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from PIL import Image, ImageOps

from applepheno.device.capture import camera2
from applepheno.device.capture.pair import read_pair
from applepheno.device.capture.profiles import load_profile, profile_for_exif
from applepheno.device.stereo.virtual_focal import warp_ultrawide
from applepheno.sim.pairs import make_pair, pair_scene, render_pair
from applepheno.sim.scene import Knobs
from applepheno.sim.truth import MIN_FRUIT_VISIBLE


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


@pytest.fixture(scope="module")
def pair_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("pairs")
    return make_pair(load_profile("realme-gt-neo2"), 21, 1, root, 0.08, Knobs(), True, False)


def test_labels_inside_image_and_consistent_with_truth(pair_dir: Path) -> None:
    truth = json.loads((pair_dir / "truth.json").read_text())
    w, h = truth["camera"]["main"]["width_px"], truth["camera"]["main"]["height_px"]
    labels = truth["labels"]
    assert {lb["cls"] for lb in labels} == {0, 1, 2, 3}
    for lb in labels:
        x1, y1, x2, y2 = lb["box_px"]
        assert 0 <= x1 < x2 <= w and 0 <= y1 < y2 <= h
    target = truth["target_tree"]
    fruit_boxes = [lb["box_px"] for lb in labels if lb["cls"] == 0]
    min_side = truth["label_rules"]["min_fruit_box_fraction_of_long_side"] * max(w, h)
    shown = [f for f in truth["fruits"] if f["visible_fraction"] >= MIN_FRUIT_VISIBLE
             and max(f["visible_box_px"][2] - f["visible_box_px"][0], f["visible_box_px"][3] - f["visible_box_px"][1])
             >= min_side]
    assert len(shown) >= 5
    for f in shown:
        # Its label is the box of its visible pixels, and that lies within the projected fruit.
        best = max(_iou(f["visible_box_px"], b) for b in fruit_boxes)
        assert best > 0.99
        px = f["projected_box_px"]
        vb = f["visible_box_px"]
        assert vb[0] >= px[0] - 1 and vb[1] >= px[1] - 1 and vb[2] <= px[2] + 1 and vb[3] <= px[3] + 1
    hidden = [f for f in truth["fruits"] if f["visible_fraction"] < MIN_FRUIT_VISIBLE and f["visible_box_px"]]
    for f in hidden:
        assert max((_iou(f["visible_box_px"], b) for b in fruit_boxes), default=0.0) < 0.99
    # Graft: the box holds the graft centre and is as wide as the ground diameter seen at that depth.
    tree = truth["tree"]
    fx = truth["camera"]["main"]["focal_px"]
    graft = [lb["box_px"] for lb in labels if lb["cls"] == 1 and lb["tree"] == target]
    assert len(graft) == 1
    gx, gy = tree["graft_center_px"]
    g = graft[0]
    assert g[0] <= gx <= g[2] and g[1] <= gy <= g[3]
    width_mm = (g[2] - g[0]) * tree["graft_center_mm"][2] / fx
    assert width_mm == pytest.approx(tree["ground_diameter_mm"] / np.cos(np.radians(tree["image_inclination_deg"])),
                                     rel=0.35)
    # Trunk: a stack of similar boxes, each about twice as tall as wide when the trunk stands upright.
    trunk = sorted((lb["box_px"] for lb in labels if lb["cls"] == 2 and lb["tree"] == target), key=lambda b: -b[3])
    assert len(trunk) >= 2
    heights = np.array([b[3] - b[1] for b in trunk])
    assert heights.max() / heights.min() < 1.6
    if tree["image_inclination_deg"] < 3:
        ratio = np.median(heights / np.array([b[2] - b[0] for b in trunk]))
        assert 1.5 < ratio < 2.6
    for upper, lower in zip(trunk[1:], trunk[:-1]):
        assert upper[3] <= lower[3]  # they climb the trunk
    whole = [lb["box_px"] for lb in labels if lb["cls"] == 3 and lb["tree"] == target]
    assert len(whole) == 1
    wb = whole[0]
    assert wb[0] <= g[0] and wb[2] >= g[2] and wb[3] >= g[3]
    for b in trunk:
        assert wb[1] <= b[1] and wb[3] >= b[3]


def test_exif_identifies_the_phone_and_reader_picks_the_profile(pair_dir: Path) -> None:
    prof = load_profile("realme-gt-neo2")
    for name, spec in (("main.jpg", prof.main), ("ultrawide.jpg", prof.ultrawide)):
        with Image.open(pair_dir / name) as im:
            exif = im.getexif()
            sub = exif.get_ifd(0x8769)
            assert exif[0x010F] == prof.make and exif[0x0110] in prof.models
            assert exif[0x0112] == 1
            assert float(sub[0x920A]) == pytest.approx(spec.focal_mm)
            assert sub[0xA405] == round(spec.focal_35mm)
            assert sub[0xA002] == im.width and sub[0xA003] == im.height
            assert len(sub[0x9003]) == 19
        assert profile_for_exif(exif[0x010F], exif[0x0110]).name == prof.name
    pair = read_pair(pair_dir)
    assert pair.phone == "realme-gt-neo2"
    truth = json.loads((pair_dir / "truth.json").read_text())
    assert pair.main.intrinsics.focal_px == pytest.approx(truth["camera"]["main"]["focal_px"], rel=1e-6)
    assert pair.ultrawide.intrinsics.focal_px == pytest.approx(truth["camera"]["ultrawide"]["focal_px"], rel=1e-6)


def test_capture_json_matches_truth(pair_dir: Path) -> None:
    cap = camera2.load_capture(pair_dir / "capture.json")
    truth = json.loads((pair_dir / "truth.json").read_text())
    prof = load_profile("realme-gt-neo2")
    assert cap.baseline_mm() == pytest.approx(prof.baseline_mm, abs=1e-9)
    assert np.allclose(cap.rotation_main_from_ultrawide(), truth["camera"]["rotation_main_from_uw"], atol=1e-9)
    assert np.allclose(cap.gravity_main(), truth["camera"]["gravity_down_main"], atol=1e-9)
    assert cap.main.intrinsics.focal_px == pytest.approx(truth["camera"]["main"]["focal_px"])
    assert cap.ultrawide.intrinsics.cx_px == pytest.approx(truth["camera"]["ultrawide"]["cx_px"])
    assert cap.ultrawide.distortion_android_upright == pytest.approx(
        truth["knobs"]["drawn"]["uw_distortion_android_upright"])


def test_rendered_distortion_is_the_one_capture_json_describes() -> None:
    prof = load_profile("xiaomi-10")
    knobs = Knobs.ideal()
    knobs.uw_distortion = 2.0  # stronger than default, so a wrong model would show
    scene = pair_scene(prof, [5, 1], knobs)
    distorted = render_pair(prof, scene, 0.12)
    kappa = scene.rig.uw_distortion_android
    straight = render_pair(prof, replace(scene, rig=replace(scene.rig, uw_distortion_android=(0.0,) * 5)), 0.12)
    # The runtime's way of undoing capture.json's distortion: OpenCV coefficients + one remap.
    opencv, resid = camera2.opencv_from_android_distortion(kappa, max_radius=1.0)
    assert resid < 1e-3
    uw = distorted.uw_cam.intrinsics
    undone = warp_ultrawide(distorted.uw_rgb, uw, uw, distortion=opencv)
    ref = straight.uw_rgb.astype(np.float32)
    h, w = ref.shape[:2]
    inner = (slice(h // 8, h - h // 8), slice(w // 8, w - w // 8))
    err = np.abs(cv2.GaussianBlur(undone.astype(np.float32), (5, 5), 0)[inner]
                 - cv2.GaussianBlur(ref, (5, 5), 0)[inner]).mean()
    raw = np.abs(cv2.GaussianBlur(distorted.uw_rgb.astype(np.float32), (5, 5), 0)[inner]
                 - cv2.GaussianBlur(ref, (5, 5), 0)[inner]).mean()
    assert err < 0.5 * raw
    assert err < 6.0


def test_sensor_orientation_stores_landscape_with_orientation_6(tmp_path: Path) -> None:
    prof = load_profile("huawei-p30")
    up = make_pair(prof, 4, 1, tmp_path / "up", 0.04, Knobs(), False, False)
    rot = make_pair(prof, 4, 1, tmp_path / "rot", 0.04, Knobs(), False, True)
    assert not (up / "capture.json").exists()
    with Image.open(rot / "main.jpg") as im:
        assert im.getexif()[0x0112] == 6
        assert im.width > im.height
        shown = np.asarray(ImageOps.exif_transpose(im).convert("RGB")).astype(np.float32)
    with Image.open(up / "main.jpg") as im:
        ref = np.asarray(im.convert("RGB")).astype(np.float32)
    assert shown.shape == ref.shape
    assert np.abs(shown - ref).mean() < 4.0
    pair = read_pair(rot)
    assert pair.main.width_px < pair.main.height_px


def test_dataset_is_yolo_and_inside_the_image(tmp_path: Path) -> None:
    from applepheno.sim.dataset import write_dataset

    data_yaml = write_dataset(tmp_path / "ds", 4, seed=9, imgsz=320, progress=False)
    data = yaml.safe_load(data_yaml.read_text())
    assert data["names"] == ["fruit", "graft", "trunk", "whole_tree"] and data["nc"] == 4
    assert data["applepheno"]["split"]["val"] == 1 and data["applepheno"]["split"]["train"] == 3
    images = sorted((tmp_path / "ds" / "images").glob("*/*.jpg"))
    assert len(images) == 4
    classes = set()
    for img in images:
        with Image.open(img) as im:
            assert max(im.size) == 320 and im.height > im.width
        lbl = tmp_path / "ds" / "labels" / img.parent.name / (img.stem + ".txt")
        rows = [r.split() for r in lbl.read_text().splitlines()]
        assert rows
        for r in rows:
            c, xc, yc, bw, bh = int(r[0]), *map(float, r[1:])
            classes.add(c)
            assert 0 <= xc - bw / 2 + 1e-6 and xc + bw / 2 <= 1 + 1e-6
            assert 0 <= yc - bh / 2 + 1e-6 and yc + bh / 2 <= 1 + 1e-6
    assert {1, 2, 3} <= classes


def test_ultrawide_is_darker_by_the_recorded_gain(pair_dir: Path) -> None:
    truth = json.loads((pair_dir / "truth.json").read_text())
    with Image.open(pair_dir / "main.jpg") as a, Image.open(pair_dir / "ultrawide.jpg") as b:
        main = np.asarray(a.convert("RGB")).astype(np.float32)
        uw = np.asarray(b.convert("RGB")).astype(np.float32)
    # Compare the same field of view: the main photo's footprint in the middle of the ultra-wide.
    cam = truth["camera"]
    s = cam["ultrawide"]["focal_px"] / cam["main"]["focal_px"]
    h, w = uw.shape[:2]
    ch, cw = int(main.shape[0] * s / 2), int(main.shape[1] * s / 2)
    centre = uw[h // 2 - ch:h // 2 + ch, w // 2 - cw:w // 2 + cw]
    ratio = centre.mean() / main.mean()
    gain = truth["knobs"]["drawn"]["uw_gain"]
    assert gain < 0.9
    assert ratio == pytest.approx(gain, rel=0.12)


def test_the_ultrawide_keeps_its_own_scale(tmp_path: Path) -> None:
    """A phone that bins its main photo keeps the ultra-wide at full size: `uw_scale` sizes that photo alone,
    and its EXIF, capture.json and truth say so, so the reader's intrinsics are the camera's."""
    prof = load_profile("realme-gt-neo2")
    both = make_pair(prof, 21, 1, tmp_path / "both", 0.04, Knobs(), True, False)
    own = make_pair(prof, 21, 1, tmp_path / "own", 0.04, Knobs(), True, False, uw_scale=0.08)
    with Image.open(both / "main.jpg") as a, Image.open(own / "main.jpg") as b:
        assert a.size == b.size
    with Image.open(both / "ultrawide.jpg") as a, Image.open(own / "ultrawide.jpg") as b:
        assert abs(b.width - 2 * a.width) <= 1 and abs(b.height - 2 * a.height) <= 1  # each size rounds
    truth = json.loads((own / "truth.json").read_text())
    pair = read_pair(own)
    assert pair.ultrawide.intrinsics.focal_px == pytest.approx(truth["camera"]["ultrawide"]["focal_px"], rel=1e-6)
    cap = camera2.load_capture(own / "capture.json")
    assert cap.ultrawide.intrinsics.focal_px == pytest.approx(truth["camera"]["ultrawide"]["focal_px"])
    assert truth["uw_scale"] == 0.08
    base = json.loads((both / "truth.json").read_text())
    assert truth["camera"]["ultrawide"]["focal_px"] == pytest.approx(2 * base["camera"]["ultrawide"]["focal_px"])
