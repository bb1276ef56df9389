"""One phone unit in the simulator: its far-scene calibration capture, `applepheno calibrate` on it, and
orchard pairs that share the unit's module rotation and distortion (issue 7, per-unit calibration)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import yaml

from applepheno.cli import main as cli_main


def per_axis_error_deg(r_est: np.ndarray, r_true: np.ndarray) -> np.ndarray:
    w, _ = cv2.Rodrigues(np.asarray(r_est) @ np.asarray(r_true).T)
    return np.degrees(w.ravel())


def test_far_scene_calibration_recovers_all_three_angles(tmp_path, capsys):
    cap = tmp_path / "far"
    assert cli_main(["sim", "calibration-scene", "--unit-seed", "5", "--misalign-deg", "0.5", "--seed", "2",
                     "--scale", "0.5", "--out", str(cap)]) == 0
    truth = json.loads((cap / "truth.json").read_text())
    assert truth["kind"] == "far scene" and truth["nearest_m"] > 300
    assert not (cap / "capture.json").exists()  # calibration is for phones without metadata
    assert max(abs(a) for a in truth["camera"]["misalign_deg"]) > 0.2  # there is something to find

    out = tmp_path / "calib.yaml"
    assert cli_main(["calibrate", str(cap), "--phone", "realme-gt-neo2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "far scene" in printed
    calib = yaml.safe_load(out.read_text())
    r_est = np.array(calib["rotation_main_from_ultrawide"]["matrix"])
    err = per_axis_error_deg(r_est, np.array(truth["camera"]["rotation_main_from_uw"]))
    # All three, the weak one (x) included: the far scene has no parallax to confuse it with.
    assert np.all(np.abs(err) < [0.03, 0.01, 0.01]), err
    assert calib["disparity_offset_estimated"] and abs(calib["disparity_offset_px"]) < 0.5
    k1_true = truth["knobs"]["unit_distortion_android"][0]
    assert abs(calib["ultrawide_distortion"]["android_upright"][0] - k1_true) < 0.005


def test_unit_pairs_share_the_units_rotation_and_change_nothing_else(tmp_path):
    unit, plain, far = tmp_path / "unit", tmp_path / "plain", tmp_path / "far"
    common = ["--trees", "2", "--seed", "31", "--scale", "0.1", "--misalign-deg", "0.5"]
    assert cli_main(["sim", "pairs", *common, "--unit-seed", "8", "--out", str(unit)]) == 0
    assert cli_main(["sim", "pairs", *common, "--out", str(plain)]) == 0
    assert cli_main(["sim", "calibration-scene", "--unit-seed", "8", "--misalign-deg", "0.5", "--scale", "0.1",
                     "--out", str(far)]) == 0
    t_far = json.loads((far / "truth.json").read_text())
    for i in (1, 2):
        t_unit = json.loads((unit / f"tree_000{i}" / "truth.json").read_text())
        t_plain = json.loads((plain / f"tree_000{i}" / "truth.json").read_text())
        assert t_unit["camera"]["misalign_deg"] == t_far["camera"]["misalign_deg"]
        assert t_unit["knobs"]["drawn"]["uw_distortion_android_upright"] == \
            t_far["knobs"]["drawn"]["uw_distortion_android_upright"]
        assert t_plain["camera"]["misalign_deg"] != t_far["camera"]["misalign_deg"]
        # the same trees, light and phone placement: only the module differs
        for key in ("trunk_diameter_mm", "ground_diameter_mm", "tree_height_mm"):
            assert t_unit[key] == t_plain[key]
        assert t_unit["camera"]["distance_mm"] == t_plain["camera"]["distance_mm"]
        assert t_unit["camera"]["pitch_deg"] == t_plain["camera"]["pitch_deg"]


def test_fixed_pitch(tmp_path):
    out = tmp_path / "pitched"
    assert cli_main(["sim", "pairs", "--trees", "1", "--seed", "3", "--scale", "0.1", "--pitch-deg", "10",
                     "--distance", "4.5", "5", "--out", str(out)]) == 0
    truth = json.loads((out / "tree_0001" / "truth.json").read_text())
    assert truth["camera"]["pitch_deg"] == 10.0
    down = np.array(truth["camera"]["gravity_down_main"])
    # pitched up 10 degrees: the optical axis (+z) points 10 degrees away from "down"'s horizontal plane
    assert abs(np.degrees(np.arcsin(-down[2])) - 10.0) < 0.01
