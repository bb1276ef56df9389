"""Photos held in landscape: the turn from the phone's portrait frame, and a landscape pair measured end to end."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from applepheno.device.capture.orientation import photo_turn
from applepheno.device.capture.pair import read_pair
from applepheno.device.capture.profiles import load_profile
from applepheno.device.detect.oracle import OracleDetector
from applepheno.device.pipeline import PipelineOptions, run_pair
from applepheno.errors import UserError
from applepheno.sim.pairs import make_pair
from applepheno.sim.scene import Knobs

EXIF = Path(__file__).resolve().parents[2] / "shared" / "data" / "exif" / "orientation"


@pytest.mark.parametrize(("stored", "tag", "baseline", "name"), [
    ((4000, 3000), 6, (0, 12), "portrait"),  # Android's sensor array, held upright
    ((4000, 3000), 1, (12, 0), "landscape, top left"),
    ((4000, 3000), 3, (-12, 0), "landscape, top right"),
    ((4000, 3000), 8, (0, -12), "portrait, upside down"),
    ((3000, 4000), 1, (0, 12), "portrait"),  # pixels already turned upright by an app
    ((3000, 4000), 6, (-12, 0), "landscape, top right"),
    ((3000, 4000), 8, (12, 0), "landscape, top left"),
])
def test_turn_puts_the_baseline_where_the_phone_held_it(stored, tag, baseline, name):
    turn = photo_turn(*stored, tag)
    assert turn.name == name
    np.testing.assert_allclose(turn.vector((0.0, 12.0, 0.0)), (*baseline, 0.0), atol=1e-12)


def test_turn_agrees_with_the_pixels_exif_shows():
    """A mark in the portrait frame lands where the upright photo shows it, for the real tagged JPEGs' tags."""
    w, h = 30, 40
    portrait = np.zeros((h, w), np.uint8)
    portrait[5, 7] = 255
    for tag in (1, 3, 6, 8):
        sensor = cv2.rotate(portrait, cv2.ROTATE_90_COUNTERCLOCKWISE)  # how a tag-6 phone stores it
        from applepheno.device.capture.images import apply_orientation

        upright = apply_orientation(sensor, tag)
        y, x = np.argwhere(upright == 255)[0]
        turn = photo_turn(sensor.shape[1], sensor.shape[0], tag)
        assert turn.point_px(7, 5, w, h) == pytest.approx((x, y)), tag
        assert turn.size(w, h) == (upright.shape[1], upright.shape[0])


def test_tangential_distortion_turns_with_the_image():
    """Distorting then turning equals turning then distorting with the turned coefficients."""
    turn = photo_turn(4000, 3000, 1)
    k = (-0.05, 0.01, 0.002, -0.001, 0.0005)
    kt = turn.opencv_distortion(k)
    pts = np.array([[0.3, -0.2], [-0.4, 0.1], [0.05, 0.35]])

    def distort(p, c):
        k1, k2, p1, p2, k3 = c
        x, y = p[:, 0], p[:, 1]
        r2 = x * x + y * y
        rad = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
        return np.stack([x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                         y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], 1)

    a = turn.a2
    np.testing.assert_allclose(distort(pts, k) @ a.T, distort(pts @ a.T, kt), atol=1e-12)
    assert kt[:2] == k[:2] and kt[4] == k[4]
    assert kt[2:4] != k[2:4]  # the mutation "leave p1, p2 alone" fails the check above


def test_mirrored_tags_are_refused():
    with pytest.raises(UserError, match=r"x\.jpg: EXIF Orientation 2 mirrors the picture"):
        photo_turn(4000, 3000, 2, "x.jpg")


@pytest.fixture(scope="module")
def landscape_pairs(tmp_path_factory) -> dict[str, Path]:
    """One scene held three ways, from the same place (the portrait twin stands where landscape must)."""
    root = tmp_path_factory.mktemp("landscape")
    prof = load_profile("realme-gt-neo2")
    out = {}
    for name, knobs in (("portrait", Knobs(fit_landscape=True)), ("left", Knobs(landscape="left")),
                        ("right", Knobs(landscape="right"))):
        out[name] = make_pair(prof, 9650, 1, root / name, 0.5, knobs, True, name == "right")
    return out


def test_landscape_geometry_is_the_truth_in_the_upright_photo(landscape_pairs):
    for name, folder in landscape_pairs.items():
        pair = read_pair(folder)
        truth = json.loads((folder / "truth.json").read_text())
        cam = truth["camera"]
        assert (pair.main.width_px > pair.main.height_px) == (name != "portrait")
        assert (pair.main.width_px, pair.main.height_px) == (cam["main"]["width_px"], cam["main"]["height_px"])
        assert pair.main.intrinsics.cx_px == pytest.approx(cam["main"]["cx_px"], abs=1e-6)
        np.testing.assert_allclose(pair.gravity_main, cam["gravity_down_main"], atol=1e-6)
        np.testing.assert_allclose(pair.rotation_main_from_ultrawide, cam["rotation_main_from_uw"], atol=1e-6)
    assert read_pair(landscape_pairs["left"]).baseline_mm == pytest.approx((12.0, 0.0, 0.0))
    assert read_pair(landscape_pairs["right"]).baseline_mm == pytest.approx((-12.0, 0.0, 0.0))


def test_landscape_pair_measures_like_portrait(landscape_pairs):
    """True boxes, so the detector stays out: the stem's depth and the phenotypes hold however the phone was held."""
    got = {}
    for name, folder in landscape_pairs.items():
        truth = json.loads((folder / "truth.json").read_text())
        r = run_pair(folder, OracleDetector(folder / "truth.json")).as_dict()
        ph = r["phenotypes"]
        z_true = truth["tree"]["graft_center_mm"][2]
        assert ph["tree_depth_mm"] == pytest.approx(z_true, rel=0.06), name
        got[name] = ph
        for key in ("trunk_diameter", "ground_diameter", "tree_height"):
            assert ph[key]["value_mm"] == pytest.approx(truth[f"{key}_mm"], rel=0.15), (name, key)
    for name in ("left", "right"):
        h_l, h_p = got[name]["tree_height"]["value_mm"], got["portrait"]["tree_height"]["value_mm"]
        assert h_l == pytest.approx(h_p, rel=0.06), name


def test_real_landscape_photos_get_a_result_or_one_line(tmp_path):
    """Real tagged JPEGs (no phone EXIF): held the same way they are measured or flagged, held two ways refused."""
    with pytest.raises(UserError, match=r"landscape_3\.jpg: taken landscape, top right .* not one capture"):
        read_pair((EXIF / "landscape_1.jpg", EXIF / "landscape_3.jpg"), phone="huawei-p30")
    pair = read_pair((EXIF / "landscape_1.jpg", EXIF / "landscape_1.jpg"), phone="huawei-p30")
    assert (pair.main.width_px, pair.main.height_px) == (600, 450)
    assert pair.baseline_mm[0] != 0 and pair.baseline_mm[1] == 0
    assert any("not the profile's main resolution" in w for w in pair.warnings)  # an app's small copy, scaled


def test_landscape_refines_both_ends_of_the_height_and_portrait_does_not(landscape_pairs):
    """Held in landscape, the base is read on the pixels and the top at its first textured row; in portrait
    the map's base and the half-step top stay. Mutation caught: the rule applied by the baseline's vertical
    component (portrait) or not at all."""
    for name, folder in landscape_pairs.items():
        height = run_pair(folder, OracleDetector(folder / "truth.json")).as_dict()["phenotypes"]["tree_height"]
        landscape = name != "portrait"
        assert height["top"]["row"] == ("edge" if landscape else "half-step"), name
        assert height["base"]["plane_from"] in (("pixels",) if landscape else ("dense map",)), name
    off = run_pair(landscape_pairs["left"], OracleDetector(landscape_pairs["left"] / "truth.json"),
                   PipelineOptions(landscape_refined_ends=False)).as_dict()["phenotypes"]["tree_height"]
    assert off["top"]["row"] == "half-step" and off["base"]["plane_from"] == "dense map"
