"""Two-pass detection: a small whole view for the tree, windows at the fine scale over its canopy."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from applepheno.device.detect.detector import load_detector
from applepheno.device.detect.two_pass import TwoPassDetector, TwoPassSettings, mark_sidecar, windows
from applepheno.errors import UserError

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "models" / "yolov5s-apple.yaml"
PHOTO = REPO / "demo" / "pairs" / "tree_0001" / "main.jpg"


@pytest.mark.parametrize("seed", range(6))
def test_windows_cover_the_region_at_the_networks_stride(seed):
    rng = np.random.default_rng(seed)
    s = TwoPassSettings(window_px=int(rng.choice([320, 640])), overlap_px=int(rng.choice([32, 96])))
    w, h = 960, 1280
    x1, y1 = rng.uniform(0, 500), rng.uniform(0, 700)
    region = (x1, y1, x1 + rng.uniform(50, 900), y1 + rng.uniform(50, 1000))
    wins = windows(region, (w, h), s)
    for a, b, c, d in wins:
        assert 0 <= a < c <= w and 0 <= b < d <= h
        assert (c - a) % 32 == 0 and (d - b) % 32 == 0 and c - a <= s.window_px + 32 and d - b <= s.window_px + 32
    pts = rng.uniform((region[0], region[1]), (min(region[2], w - 1), min(region[3], h - 1)), (500, 2))
    inside = [any(a <= x < c and b <= y < d for a, b, c, d in wins) for x, y in pts]
    assert all(inside)
    xs = sorted({(a, c) for a, _, c, _ in wins})
    for (_, c0), (a1, _) in zip(xs, xs[1:]):  # neighbours share at least the overlap: no fruit only seen cut
        assert c0 - a1 >= s.overlap_px


@pytest.fixture(scope="module")
def photo():
    img = cv2.imread(str(PHOTO))
    h, w = img.shape[:2]
    return cv2.resize(img, (w // 4, h // 4), interpolation=cv2.INTER_AREA)  # still above the fine scale


def test_two_passes_find_the_single_passs_fruit_in_the_canopy(photo):
    """The shipped model was trained at 1280x960 only, so its view pass runs there too: the windows, at the same
    scale, must find what the single pass finds inside the canopy."""
    single = load_detector(MODEL, "ncnn", conf_thres=0.25)
    two = TwoPassDetector(load_detector(MODEL, "ncnn", conf_thres=0.25),
                          TwoPassSettings(view_hw=(1280, 960), margin=0.1))
    ref, got = single(photo), two(photo)
    trees = [d for d in got if d.name == "whole_tree"]
    assert len(trees) >= 1 and two.last_inputs[0] == (1280, 960)
    assert len(two.last_inputs) >= 2  # the view and at least one window
    x1, y1, x2, y2 = max(trees, key=lambda d: d.score).box
    mx, my = 0.1 * (x2 - x1), 0.1 * (y2 - y1)

    def in_canopy(d):
        cx, cy = (d.box[0] + d.box[2]) / 2, (d.box[1] + d.box[3]) / 2
        return x1 + mx < cx < x2 - mx and y1 + my < cy < y2 - my

    fruit_ref = [d for d in ref if d.name == "fruit" and in_canopy(d)]
    fruit_got = [d for d in got if d.name == "fruit"]
    assert len(fruit_ref) >= 10

    def iou(a, b):
        ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
        iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
        inter = ix * iy
        return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)

    found = sum(any(iou(r.box, g.box) > 0.5 for g in fruit_got) for r in fruit_ref)
    assert found >= 0.85 * len(fruit_ref)  # the same network at the same scale sees the same fruit


def test_the_frame_region_with_one_large_window_is_the_single_pass(photo):
    """region "frame" with a window as large as the fine image: the fine classes are exactly the one pass's."""
    single = load_detector(MODEL, "ncnn", conf_thres=0.25)
    two = TwoPassDetector(load_detector(MODEL, "ncnn", conf_thres=0.25),
                          TwoPassSettings(view_hw=(1280, 960), region="frame", window_px=1280))
    fine = sorted((d.cls, d.box) for d in two(photo) if d.name != "whole_tree")
    ref = sorted((d.cls, d.box) for d in single(photo) if d.name != "whole_tree")
    assert two.last_inputs == [(1280, 960), (1280, 960)]
    assert len(fine) == len(ref) and all(a[0] == b[0] and np.allclose(a[1], b[1], atol=1.0) for a, b in zip(fine, ref))


def test_a_fixed_shape_model_refuses_other_inputs():
    det = load_detector(MODEL, "onnxruntime")
    assert not det.free_input_shape  # the shipped ONNX is exported at 1280x960 exactly
    with pytest.raises(ValueError, match="one input shape"):
        TwoPassDetector(det, TwoPassSettings())
    with pytest.raises(UserError, match="takes"):
        det.detect(np.zeros((480, 640, 3), np.uint8), (480, 640))


def test_settings_travel_in_the_sidecar(tmp_path):
    import shutil

    import yaml

    s = TwoPassSettings(view_hw=(512, 384), window_px=512, margin=0.1)
    assert TwoPassSettings.from_sidecar(s.as_dict()) == s
    assert TwoPassSettings.from_sidecar(None) is None
    for f in MODEL.parent.glob("yolov5s-apple.*"):
        if f.suffix in (".param", ".bin", ".onnx"):
            shutil.copy(f, tmp_path / f.name)
    shutil.copy(MODEL, tmp_path / MODEL.name)
    mark_sidecar(tmp_path / MODEL.name, s)  # what `export ncnn --two-pass` does
    meta = yaml.safe_load((tmp_path / MODEL.name).read_text())
    assert meta["files"] == yaml.safe_load(MODEL.read_text())["files"]
    det = load_detector(tmp_path / MODEL.name, "ncnn")
    assert isinstance(det, TwoPassDetector) and det.settings == s
    det.merge_nms = False  # settings of the one pass reach the wrapped detector
    assert det.base.merge_nms is False and det.backend == "ncnn"
    assert not isinstance(load_detector(tmp_path / MODEL.name, "ncnn", passes="single"), TwoPassDetector)
    with pytest.raises(UserError, match="any input shape"):
        load_detector(tmp_path / MODEL.name, "onnxruntime")
    meta["two_pass"] = {"window": 3}
    (tmp_path / MODEL.name).write_text(yaml.safe_dump(meta))
    with pytest.raises(UserError, match="unknown key.*window"):
        load_detector(tmp_path / MODEL.name, "ncnn")


def test_onnxruntime_runs_two_passes_from_the_exports_any_shape_onnx(tmp_path, photo):
    # Mutations caught: the extra ONNX exported at a fixed shape (onnxruntime then refuses the view's 640x480),
    # or the detector loading the sidecar's fixed `onnx` for a two-pass model (the same refusal). At both of
    # the passes' shapes onnxruntime must compute ncnn's heads, from the same export.
    import yaml

    from applepheno.cli import main
    from applepheno.train.model import Model, save_checkpoint

    model = Model(variant="n", verbose=False, names=["fruit", "graft", "trunk", "whole_tree"])
    ckpt = {"model_yaml": model.yaml, "state_dict": model.state_dict(), "names": model.names, "imgsz": 320,
            "epoch": 0, "best_fitness": 0.0, "optimizer": None, "ema": None, "train_args": {}}
    save_checkpoint(ckpt, tmp_path / "tiny.pt")
    out = tmp_path / "export"
    assert main(["export", "ncnn", "--weights", str(tmp_path / "tiny.pt"), "--out", str(out), "--imgsz", "320",
                 "256", "--two-pass", "frame", "--fp32"]) == 0
    meta = yaml.safe_load((out / "tiny.yaml").read_text())
    assert meta["files"]["onnx_any_shape"] == "tiny.any.onnx" and meta["two_pass"]["region"] == "frame"
    ort_two, ncnn_two = load_detector(out, "onnxruntime"), load_detector(out, "ncnn")
    assert isinstance(ort_two, TwoPassDetector) and ort_two.base.free_input_shape
    ort_two(photo), ncnn_two(photo)
    assert ort_two.last_inputs == ncnn_two.last_inputs == [(640, 480), (1280, 960)]
    rng = np.random.default_rng(0)
    for hw in ort_two.last_inputs:
        chw = rng.random((3, *hw), dtype=np.float32)
        for a, b in zip(ort_two.base.run(chw), ncnn_two.base.run(chw)):
            assert a.reshape(-1).shape == b.reshape(-1).shape
            assert np.abs(a.reshape(-1) - b.reshape(-1)).max() <= 1e-3
