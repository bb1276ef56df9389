"""The device runtime end to end on simulator pairs: depth, truth-blindness, batch behaviour, bad input."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from applepheno.cli import main
from applepheno.device.capture.profiles import load_profile
from applepheno.device.detect.detector import load_detector
from applepheno.device.detect.oracle import OracleDetector
from applepheno.device.pipeline import run_pair
from applepheno.sim.pairs import make_pair
from applepheno.sim.scene import Knobs

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "yolov5s-apple.yaml"


@pytest.fixture(scope="module")
def full_res_pair(tmp_path_factory) -> Path:
    """One Realme GT Neo2 pair at full resolution with default realism (misalignment, distortion, noise)."""
    out = tmp_path_factory.mktemp("pairs")
    return make_pair(load_profile("realme-gt-neo2"), 4242, 1, out, 1.0, Knobs(), True, False)


@pytest.fixture(scope="module")
def small_pairs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("small")
    for i in (1, 2):
        make_pair(load_profile("realme-gt-neo2"), 77, i, out, 0.25, Knobs(), True, False)
    return out


def test_stem_depth_within_2_percent_of_truth(full_res_pair):
    truth = json.loads((full_res_pair / "truth.json").read_text())
    result = run_pair(full_res_pair, OracleDetector(full_res_pair / "truth.json"))
    assert result.rectification == "capture.json"
    graft_z = truth["tree"]["graft_center_mm"][2]
    ph = result.phenotypes
    for value in (ph.trunk_diameter, ph.ground_diameter):
        assert value.depth_source.startswith("stem median")
        # the match sees the stem's near surface: compare the axis depth
        axis_depth = value.depth_mm + ph.ground_diameter.value_mm / 2
        assert axis_depth == pytest.approx(graft_z, rel=0.02)
    stem = [d for d in result.detections if d.cls_name in ("trunk", "graft") and d.depth_mm is not None]
    assert len(stem) >= 3


def test_stereo_top_trims_a_loose_whole_tree_box(full_res_pair):
    """A whole-tree box 15 % too tall at the top (the detector's typical slack) reads the height that much too
    tall; the stereo top brings it back to the tree's own first row."""
    from dataclasses import replace

    from applepheno.device.measure.phenotypes import MeasureOptions
    from applepheno.device.pipeline import PipelineOptions

    oracle = OracleDetector(full_res_pair / "truth.json")

    def loose(image):
        out = []
        for d in oracle(image):
            if d.name == "whole_tree":
                x1, y1, x2, y2 = d.box
                d = replace(d, box=(x1, max(0.0, y1 - 0.15 * (y2 - y1)), x2, y2))
            out.append(d)
        return out

    as_boxed = PipelineOptions(measure=MeasureOptions(tree_top="box"))
    exact = run_pair(full_res_pair, oracle, as_boxed).phenotypes.tree_height.value_mm  # the true box
    box = run_pair(full_res_pair, loose, as_boxed).phenotypes
    stereo = run_pair(full_res_pair, loose).phenotypes
    assert box.tree_height.value_mm > 1.1 * exact
    assert stereo.tree_height.value_mm == pytest.approx(exact, rel=0.03)
    assert stereo.tree_height.detail["top"]["method"] == "stereo" and stereo.tree_height.detail["top"]["trimmed_px"] > 0


def test_without_gravity_the_height_is_taken_along_the_grounds_down(full_res_pair, tmp_path):
    """A photo without capture.json's accelerometer reading still shows the ground. The plane's roll is
    sharp (on 25 bench trees within 2 degrees of the accelerometer's, median 0.4) and its camera height a
    hand-held one; its pitch is the weak part (median 2.4 degrees off, up to 10; on this pair about 10), so
    only the roll is held to the accelerometer here."""
    from applepheno.device.measure.posture import pitch_roll_deg
    from applepheno.device.pipeline import PipelineOptions

    oracle = OracleDetector(full_res_pair / "truth.json")
    result = run_pair(full_res_pair, oracle)
    g = result.phenotypes.tree_height.detail["ground_posture"]
    assert result.phenotypes.tree_height.detail["posture"] == "gravity"
    assert "reason" not in g and 300 < g["camera_height_mm"] < 2500
    _, roll_deg = pitch_roll_deg(result.pair.gravity_main)
    assert g["roll_deg"] == pytest.approx(roll_deg, abs=2.0)
    bare = tmp_path / full_res_pair.name
    shutil.copytree(full_res_pair, bare)
    capture = json.loads((bare / "capture.json").read_text())
    del capture["gravity"]
    (bare / "capture.json").write_text(json.dumps(capture))
    ground = run_pair(bare, oracle).phenotypes.tree_height
    facing = run_pair(bare, oracle, PipelineOptions(ground_posture=False)).phenotypes.tree_height
    assert ground.detail["posture"] == "ground plane" and facing.detail["posture"] == "none"
    assert "angle_to_capture_gravity_deg" not in ground.detail["ground_posture"]
    assert ground.value_mm != pytest.approx(facing.value_mm, rel=1e-4)


def test_runtime_never_reads_truth(small_pairs, tmp_path):
    detector = load_detector(MODEL, backend="ncnn")
    pair = next(small_pairs.glob("tree_*"))
    blind = tmp_path / pair.name
    shutil.copytree(pair, blind)
    (blind / "truth.json").unlink()

    def strip(d: dict) -> dict:
        d = dict(d)
        d.pop("timings_ms")
        d.pop("pair")
        d.pop("main")
        d.pop("ultrawide")
        return d

    a = strip(run_pair(pair, detector).as_dict())
    b = strip(run_pair(blind, detector).as_dict())
    assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)


def _bad_batch(small_pairs: Path, root: Path) -> Path:
    good = sorted(small_pairs.glob("tree_*"))
    shutil.copytree(good[0], root / "a_good")
    # swapped file names: the reader decides by EXIF focal length
    swapped = root / "b_swapped"
    swapped.mkdir()
    shutil.copy(good[0] / "main.jpg", swapped / "ultrawide.jpg")
    shutil.copy(good[0] / "ultrawide.jpg", swapped / "main.jpg")
    truncated = root / "c_truncated"
    shutil.copytree(good[1], truncated)
    data = (truncated / "main.jpg").read_bytes()
    (truncated / "main.jpg").write_bytes(data[: len(data) // 2])
    not_image = root / "d_not_an_image"
    shutil.copytree(good[1], not_image)
    (not_image / "ultrawide.jpg").write_text("this is not a photo\n")
    # two photos of different scenes: main of one tree, ultra-wide of another
    mismatched = root / "e_mismatched"
    mismatched.mkdir()
    shutil.copy(good[0] / "main.jpg", mismatched / "main.jpg")
    shutil.copy(good[1] / "ultrawide.jpg", mismatched / "ultrawide.jpg")
    return root


def test_batch_goes_on_past_bad_items(small_pairs, tmp_path, capsys):
    batch = _bad_batch(small_pairs, tmp_path / "batch")
    out = tmp_path / "out" / "results.csv"
    rc = main(["measure", str(batch), "--out", str(out), "--model", str(MODEL)])
    err = capsys.readouterr().err
    assert rc == 1  # something failed, and the exit code says so
    rows = {r["tree"]: r for r in __import__("csv").DictReader(out.open())}
    assert set(rows) == {"a_good", "b_swapped", "c_truncated", "d_not_an_image", "e_mismatched"}
    assert rows["a_good"]["status"] == "ok"
    assert rows["b_swapped"]["status"] == "ok"
    assert rows["c_truncated"]["status"] == "failed" and "main.jpg" in rows["c_truncated"]["error"]
    assert rows["d_not_an_image"]["status"] == "failed" and "ultrawide.jpg" in rows["d_not_an_image"]["error"]
    for line in err.strip().splitlines():
        assert line.startswith("applepheno measure: "), line  # one line per problem, no traceback
    assert "Traceback" not in err
    # nothing half-written beside the results
    assert not [p for p in out.parent.rglob(".*") if p.is_file()]
    assert (out.parent / "results_trees" / "a_good.json").exists()
    assert not (out.parent / "results_trees" / "c_truncated.json").exists()


def test_mismatched_pair_is_flagged(small_pairs, tmp_path):
    detector = OracleDetector(next(small_pairs.glob("tree_*")) / "truth.json")
    good = sorted(small_pairs.glob("tree_*"))
    mismatched = tmp_path / "mismatched"
    mismatched.mkdir()
    shutil.copy(good[0] / "main.jpg", mismatched / "main.jpg")
    shutil.copy(good[1] / "ultrawide.jpg", mismatched / "ultrawide.jpg")
    result = run_pair(mismatched, detector)
    assert all(d.depth_mm is None for d in result.detections)
    assert any(f.startswith("every match rejected") for f in result.flags)
    assert result.phenotypes.trunk_diameter.flag == "missing"


def test_refused_self_calibration_falls_back_with_a_flag(small_pairs, tmp_path):
    """A mismatched pair (no capture.json) and a featureless one: self-calibration refuses, and the pair is
    measured with the profile's nominal geometry, which the flags and the rectification field say."""
    from PIL import Image

    from applepheno.device.pipeline import PipelineOptions

    good = sorted(small_pairs.glob("tree_*"))
    mismatched = tmp_path / "mismatched"
    mismatched.mkdir()
    shutil.copy(good[0] / "main.jpg", mismatched / "main.jpg")
    shutil.copy(good[1] / "ultrawide.jpg", mismatched / "ultrawide.jpg")
    featureless = tmp_path / "featureless"
    featureless.mkdir()
    for name in ("main.jpg", "ultrawide.jpg"):
        with Image.open(good[0] / name) as im:  # keep the size and the EXIF, lose the texture
            Image.new("RGB", im.size, (120, 140, 110)).save(featureless / name, exif=im.info["exif"])
    opts = PipelineOptions(self_calibrate=True)
    for folder, why in ((mismatched, ("mismatched pair", "too few feature matches")),
                        (featureless, ("too little texture",))):
        result = run_pair(folder, OracleDetector(good[0] / "truth.json"), opts)
        flag = [f for f in result.flags if f.startswith("self-calibration refused")]
        assert len(flag) == 1, result.flags
        assert any(w in flag[0] for w in why), flag[0]
        assert "nominal profile geometry" in flag[0]
        assert result.rectification.startswith("none (nominal profile geometry)")
        assert "self-calibration refused" in result.rectification


def test_no_detections_is_flagged(small_pairs):
    pair = next(small_pairs.glob("tree_*"))
    result = run_pair(pair, lambda image: [])
    assert "no detections" in result.flags
    ph = result.phenotypes
    assert ph.trunk_diameter.flag == ph.ground_diameter.flag == ph.tree_height.flag == "missing"


@pytest.mark.parametrize("content", [None, b"7767517\nnot a model\n", b"\x00\x01garbage"])
def test_missing_or_malformed_model_is_one_line(small_pairs, tmp_path, capsys, content):
    model = tmp_path / "model.yaml"
    if content is not None:
        model.write_bytes(content)
    rc = main(["measure", str(next(small_pairs.glob("tree_*"))), "--out", str(tmp_path / "r.csv"),
               "--model", str(model)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "model.yaml" in err
    assert not (tmp_path / "r.csv").exists()


def test_overlay_and_evaluate(small_pairs, tmp_path, capsys):
    out = tmp_path / "results.csv"
    rc = main(["measure", str(small_pairs), "--out", str(out), "--model", str(MODEL), "--overlay",
               str(tmp_path / "overlay"), "--table"])
    assert rc == 0
    assert len(list((tmp_path / "overlay").glob("*.jpg"))) == 2
    printed = capsys.readouterr().out
    assert "trunk mm" in printed
    rc = main(["evaluate", str(out), "--truth", str(small_pairs)])
    printed = capsys.readouterr().out
    assert rc == 0
    assert "MAPE (%) paper" in printed and "11.20" in printed
    report = json.loads((tmp_path / "results_evaluation.json").read_text())
    assert report["trees"] == 2
    assert np.isfinite(report["table"]["tree_height"]["mape_pct"]) or report["table"]["tree_height"]["n"] == 0


def test_the_ultrawide_warped_while_the_main_photo_decodes_is_the_one_warped_after(full_res_pair):
    # Mutations caught: the early warp sized from the photo's metadata some other way than cv2.resize sizes the
    # virtual main image (it is then refused and nothing is gained), or warped without the capture's rotation
    # and distortion (a different image). The pipeline must see the same pixels either way.
    from applepheno.device.capture.pair import read_pair
    from applepheno.device.pipeline import PipelineOptions, _rectification, _virtual_pair, decode_pair

    pair, opts = read_pair(full_res_pair), PipelineOptions()
    rotation, distortion, _ = _rectification(pair, opts)
    assert rotation is not None and distortion is not None
    main_img, uw_img, main_dec, uw_dec, early = decode_pair(pair, opts, rotation, distortion)
    assert early is not None
    late = _virtual_pair(pair, main_img, uw_img, main_dec, uw_dec, rotation, distortion, opts)
    assert early.shape == late.ultrawide.shape
    assert np.array_equal(early, late.ultrawide)


def test_box_templates_can_be_blurred_like_the_upsampled_ultrawide(full_res_pair):
    # The ultra-wide reaches the virtual focal upsampled 2x (fast mode); match_upsample_blur blurs each template
    # by 0.35 x 2 px before it is matched (off by default). Mutations caught: the option not handed to the
    # matcher (the matches come out identical), or the per-tree JSON not saying what the matcher used.
    from applepheno.device.pipeline import PipelineOptions

    oracle = OracleDetector(full_res_pair / "truth.json")
    blurred = run_pair(full_res_pair, oracle, PipelineOptions(match_upsample_blur=True))
    sharp = run_pair(full_res_pair, oracle)
    assert blurred.as_dict()["matching"]["template_blur_px"] == pytest.approx(0.7, abs=1e-3)
    assert sharp.as_dict()["matching"]["template_blur_px"] == 0.0
    pairs = [(a.match.disparity_px, b.match.disparity_px) for a, b in zip(blurred.detections, sharp.detections)
             if a.match is not None and b.match is not None and a.match.ok and b.match.ok]
    assert len(pairs) >= 10
    assert sum(abs(a - b) > 1e-4 for a, b in pairs) >= len(pairs) // 2
    # the same depths to well within the matching's precision: the blur refines, it does not move the scene
    assert np.median([abs(a / b - 1) for a, b in pairs]) < 0.02
