"""Device detector: letterbox, numpy decode/NMS against training's, three backends agreeing, bad model files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from applepheno.device.detect.detector import decode, load_detector, postprocess, preprocess, read_spec
from applepheno.device.detect.letterbox import letterbox
from applepheno.device.detect.nms import batched_nms
from applepheno.errors import UserError
from applepheno.export.build import export_ncnn
from applepheno.export.testing import lively_model
from applepheno.train import postprocess as train_post
from applepheno.train.data import letterbox as train_letterbox

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
APPLES = sorted((SHARED / "data" / "apples" / "images").glob("*.jpg"))
SIM_IMAGES = sorted(REPO.glob("data/*/images/val/*.jpg"))[:10]  # simulator renders, where generated
TRAINED = REPO / "models" / "yolov5s-apple.pt"
IMGSZ = (320, 320)


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory):
    """The shipped checkpoint if there is one, else a lively random YOLOv5s; exported once in fp32."""
    out = tmp_path_factory.mktemp("det")
    weights = TRAINED if TRAINED.is_file() else lively_model(seed=0, imgsz=IMGSZ[0])
    export_ncnn(weights, out, IMGSZ, fp16=False, stem="yolov5s")
    return out


def _image_with_detections(model_dir, min_boxes=3):
    det = load_detector(model_dir, "onnxruntime", conf_thres=0.1)
    for p in SIM_IMAGES + APPLES:
        img = cv2.imread(str(p))
        if len(det(img)) >= min_boxes:
            return img
    raise AssertionError("the test network detects nothing in the shared photos")


# ---------------------------------------------------------------------------------------------- letterbox
def test_letterbox_matches_training_and_round_trips_boxes():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (300, 500, 3), dtype=np.uint8)
    ours, lb = letterbox(img, (320, 320))
    theirs, r, (padx, pady) = train_letterbox(img, 320)
    assert np.array_equal(ours, theirs) and (lb.pad_x_px, lb.pad_y_px) == (padx, pady) and lb.scale == r
    assert (ours[:lb.pad_y_px] == 114).all() and (ours[-lb.pad_y_px:] == 114).all()
    box = np.array([[50.0, 20.0, 400.0, 290.0]])
    inp = box * lb.scale + [lb.pad_x_px, lb.pad_y_px, lb.pad_x_px, lb.pad_y_px]
    assert np.allclose(lb.boxes_to_original(inp), box)
    assert np.allclose(lb.boxes_to_original(np.array([[-5.0, -5.0, 400.0, 400.0]])), [[0, 0, 500, 300]],
                       atol=1e-9)
    # a non-square network input keeps the ratio and centres the image
    wide, lb2 = letterbox(img, (480, 640))
    assert wide.shape == (480, 640, 3) and lb2.pad_y_px == (480 - round(300 * lb2.scale)) // 2


def test_preprocess_is_rgb_scaled_chw(plain_spec):
    img = np.zeros((320, 320, 3), np.uint8)
    img[..., 0] = 255  # blue in BGR
    x, _ = preprocess(img, plain_spec)
    assert x.shape == (3, 320, 320) and x.dtype == np.float32
    assert np.allclose(x[2], 1.0) and np.allclose(x[:2], 0.0)


@pytest.fixture(scope="module")
def plain_spec(tmp_path_factory):
    """The sidecar of docs/INTERFACES.md, with no model files behind it."""
    path = tmp_path_factory.mktemp("spec") / "m.yaml"
    path.write_text("format: applepheno-detector/1\nnames: [fruit, graft, trunk, whole_tree]\n"
                    "input_size: [320, 320]\nstrides: [8, 16, 32]\n"
                    "anchors: [[10,13, 16,30, 33,23], [30,61, 62,45, 59,119], [116,90, 156,198, 373,326]]\n"
                    "preprocess: {channel_order: RGB, scale: 0.00392156862745098, letterbox_color: [114,114,114]}\n"
                    "input_blob: images\noutput_blobs: [head_p3, head_p4, head_p5]\noutput_layout: raw_conv\n"
                    "files: {onnx: none.onnx}\n")
    return read_spec(path)


# ---------------------------------------------------------------------------------------------- decode, NMS
def test_numpy_decode_and_nms_equal_training_postprocess(plain_spec):
    spec = plain_spec
    rng = np.random.default_rng(1)
    heads = [rng.normal(0, 2, (27, 320 // s, 320 // s)).astype(np.float32) for s in (8, 16, 32)]
    for h in heads:
        h.reshape(3, 9, *h.shape[1:])[:, 4] -= 5.0  # a few hundred candidates, not all
    ours = decode(heads, spec)
    theirs = train_post.decode([torch.from_numpy(h[None]) for h in heads], torch.from_numpy(spec.anchors_px).float(),
                               torch.tensor(spec.strides, dtype=torch.float32))[0].numpy()
    assert np.allclose(ours, theirs, atol=1e-4)
    lb = letterbox(np.zeros((320, 320, 3), np.uint8), (320, 320))[1]
    dets = postprocess(heads, spec, lb, conf_thres=0.25, iou_thres=0.45)
    ref = train_post.non_max_suppression(torch.from_numpy(theirs[None]), 0.25, 0.45)[0].numpy()
    assert len(dets) == len(ref) > 5
    got = np.array([[*d.box, d.score, d.cls] for d in dets])
    ref[:, :4] = ref[:, :4].clip(0, 320)
    assert np.allclose(got, ref, atol=1e-3)


def test_per_class_thresholds_equal_each_class_at_its_own(plain_spec):
    """The detector decodes the rescued classes (graft, whole tree) down to their floor and the others at
    conf_thres; class-wise greedy NMS makes that the low-threshold run with the others' weak boxes dropped."""
    rng = np.random.default_rng(2)
    heads = [rng.normal(0, 2, (27, 320 // s, 320 // s)).astype(np.float32) for s in (8, 16, 32)]
    for h in heads:
        h.reshape(3, 9, *h.shape[1:])[:, 4] -= 7.5  # tens of boxes, many under 0.25
    lb = letterbox(np.zeros((320, 320, 3), np.uint8), (320, 320))[1]
    low = postprocess(heads, plain_spec, lb, conf_thres=0.02, iou_thres=0.45)
    mixed = postprocess(heads, plain_spec, lb, conf_thres=np.array([0.25, 0.02, 0.25, 0.02]), iou_thres=0.45)
    want = [d for d in low if d.cls in (1, 3) or d.score > 0.25]
    assert sorted((d.cls, d.score) for d in mixed) == sorted((d.cls, d.score) for d in want)
    assert len(low) < 300  # no max_det cut (and a few hundred candidates, far under max_nms)
    assert any(d.cls in (1, 3) and d.score < 0.25 for d in mixed) and len(mixed) < len(low)


def test_trunk_stacks_are_retiled_from_the_greedy_boxes_and_cut_at_the_threshold(plain_spec):
    """Device wiring of device/detect/trunk_stack.py: after class-wise NMS the trunk rows are the greedy boxes
    (merge-NMS only for the other classes), re-tiled, and boxes whose lowered score fell under conf dropped."""
    from applepheno.device.detect.trunk_stack import TrunkStackSettings, retile_trunks

    rng = np.random.default_rng(3)
    heads = [rng.normal(0, 2, (27, 320 // s, 320 // s)).astype(np.float32) for s in (8, 16, 32)]
    for h in heads:
        h.reshape(3, 9, *h.shape[1:])[:, 4] -= 5.0  # under max_det boxes after NMS: no cut to reproduce
    lb = letterbox(np.zeros((320, 320, 3), np.uint8), (320, 320))[1]
    settings = TrunkStackSettings(min_score=0.3, graft_offset=None)  # the trunk rows alone decide
    got = postprocess(heads, plain_spec, lb, 0.25, 0.45, merge=True, trunk_stack=settings)
    merged = postprocess(heads, plain_spec, lb, 0.25, 0.45, merge=True)
    trunk = plain_spec.names.index("trunk")
    rows = lambda ds: sorted((d.cls, round(d.score, 5), tuple(np.round(d.box, 3))) for d in ds)  # noqa: E731
    assert rows(d for d in got if d.cls != trunk) == rows(d for d in merged if d.cls != trunk)
    pred = decode(heads, plain_spec)  # the greedy trunk boxes in input px, before the image-edge clip
    all_scores = pred[:, 5:] * pred[:, 4:5]
    cls, score = all_scores.argmax(1), all_scores.max(1)
    ok = (pred[:, 4] > 0.25) & (score > 0.25)
    xyxy = np.concatenate((pred[ok, :2] - pred[ok, 2:4] / 2, pred[ok, :2] + pred[ok, 2:4] / 2), 1)
    keep = batched_nms(xyxy, score[ok], cls[ok], 0.45)
    assert len(keep) < 300
    t = keep[cls[ok][keep] == trunk]
    b, sc, _ = retile_trunks(xyxy[t], score[ok][t], np.full(len(t), trunk), trunk, settings)
    want = [(trunk, round(float(s), 5), tuple(np.round(x, 3))) for x, s in zip(lb.boxes_to_original(b), sc)
            if s > 0.25]
    assert len(b) > len(t)  # some stack was re-tiled
    assert rows(d for d in got if d.cls == trunk) == sorted(want)
    assert len(want) < len(b)  # and some replaced box fell under the threshold


def test_nms_is_class_wise():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [0, 0, 10, 10]], dtype=np.float64)
    keep = batched_nms(boxes, np.array([0.9, 0.8, 0.7]), np.array([0, 0, 1]), 0.45)
    assert sorted(keep.tolist()) == [0, 2]


# ---------------------------------------------------------------------------------------------- backends
def test_three_backends_agree_within_a_pixel(model_dir):
    img = _image_with_detections(model_dir)
    results = {b: load_detector(model_dir, b, threads=2, conf_thres=0.1)(img)
               for b in ("ncnn", "onnxruntime", "opencv")}
    ref = results["onnxruntime"]
    assert len(ref) >= 3
    h, w = img.shape[:2]
    names = read_spec(model_dir / "yolov5s.yaml").names
    for d in ref:
        x1, y1, x2, y2 = d.box
        assert 0 <= x1 <= x2 <= w and 0 <= y1 <= y2 <= h and d.name == names[d.cls]
    for backend in ("ncnn", "opencv"):
        other = results[backend]
        assert len(other) == len(ref), backend
        for a, b in zip(sorted(other, key=lambda d: (d.cls, d.box)), sorted(ref, key=lambda d: (d.cls, d.box))):
            assert a.cls == b.cls and np.abs(np.subtract(a.box, b.box)).max() <= 1.0, backend
            assert abs(a.score - b.score) < 1e-3


def test_detector_maps_boxes_to_original_pixels(model_dir):
    """Detecting on a non-square photo equals detecting on its letterboxed input, then unletterboxing."""
    det = load_detector(model_dir, "onnxruntime", conf_thres=0.05)
    for p in SIM_IMAGES + APPLES:
        photo = cv2.imread(str(p))
        # widen it with a plain border: not square, and not the network's aspect either
        orig = cv2.copyMakeBorder(photo, 0, 0, 90, 30, cv2.BORDER_CONSTANT, value=(40, 90, 60))
        direct = det(orig)
        if direct:
            break
    assert direct, "the test network detects nothing"
    boxed, lb = letterbox(orig, IMGSZ)
    assert (lb.pad_x_px > 0 or lb.pad_y_px > 0) and lb.scale < 1
    via = det(boxed)  # already network-sized: identity letterbox
    assert len(via) == len(direct)
    expect = lb.boxes_to_original(np.array([d.box for d in via]))
    assert np.allclose(np.array([d.box for d in direct]), expect, atol=1e-3)
    h, w = orig.shape[:2]
    assert all(0 <= d.box[0] <= d.box[2] <= w and 0 <= d.box[1] <= d.box[3] <= h for d in direct)


def test_ncnn_threads_and_precision_follow_the_sidecar(model_dir):
    det = load_detector(model_dir, "ncnn", threads=1)
    assert det.net.opt.num_threads == 1 and not det.net.opt.use_fp16_storage  # fp32 export -> fp32


def test_device_runtime_is_torch_free():
    code = ("import sys, applepheno.device.detect.detector, applepheno.device.detect.letterbox, "
            "applepheno.device.detect.nms; sys.exit('torch' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# ---------------------------------------------------------------------------------------------- bad models
def _copy(model_dir, dst):
    dst.mkdir()
    for f in model_dir.iterdir():
        if f.is_file():
            (dst / f.name).write_bytes(f.read_bytes())
    return dst


def _one_line_error(fn, must_name):
    with pytest.raises(UserError) as err:
        fn()
    msg = str(err.value)
    assert "\n" not in msg and str(must_name) in msg, msg


def test_missing_or_malformed_model_gives_one_line_error(model_dir, tmp_path):
    _one_line_error(lambda: load_detector(tmp_path / "nope.param"), tmp_path / "nope.param")
    _one_line_error(lambda: load_detector(tmp_path), tmp_path)  # a folder without a sidecar
    _one_line_error(lambda: load_detector(model_dir, backend="tflite"), "tflite")

    d = _copy(model_dir, tmp_path / "garbage_param")
    (d / "yolov5s.param").write_text("hello\nnot a param file\n")
    _one_line_error(lambda: load_detector(d, "ncnn"), d / "yolov5s.param")

    d = _copy(model_dir, tmp_path / "short_bin")
    (d / "yolov5s.bin").write_bytes((d / "yolov5s.bin").read_bytes()[:1000])
    _one_line_error(lambda: load_detector(d, "ncnn"), d / "yolov5s.bin")

    d = _copy(model_dir, tmp_path / "bad_onnx")
    (d / "yolov5s.onnx").write_bytes(b"\x00garbage" * 100)
    for backend in ("onnxruntime", "opencv"):
        _one_line_error(lambda b=backend: load_detector(d, b), d / "yolov5s.onnx")

    d = _copy(model_dir, tmp_path / "no_onnx")
    (d / "yolov5s.onnx").unlink()
    _one_line_error(lambda: load_detector(d, "onnxruntime"), d / "yolov5s.onnx")

    d = _copy(model_dir, tmp_path / "bad_yaml")
    (d / "yolov5s.yaml").write_text("format: applepheno-detector/1\nnames: [a\n")
    _one_line_error(lambda: load_detector(d / "yolov5s.yaml"), d / "yolov5s.yaml")
    (d / "yolov5s.yaml").write_text("format: applepheno-detector/1\nnames: [a]\n")
    _one_line_error(lambda: load_detector(d / "yolov5s.yaml"), d / "yolov5s.yaml")

    det = load_detector(model_dir, "ncnn")
    _one_line_error(lambda: det(np.zeros((10, 10), np.uint8)), "image")


def test_rescue_keeps_the_best_low_score_graft_and_tree_only_when_none_passes():
    from applepheno.device.detect.detector import Detection, rescue_single_objects

    def d(name, score):
        return Detection({"fruit": 0, "graft": 1, "trunk": 2, "whole_tree": 3}[name], name, score, (0, 0, 1, 1))

    dets = [d("fruit", 0.9), d("fruit", 0.1), d("graft", 0.17), d("graft", 0.08), d("trunk", 0.12),
            d("whole_tree", 0.6), d("whole_tree", 0.2)]
    kept = rescue_single_objects(dets, 0.25, ("graft", "whole_tree"))
    names = sorted((k.name, k.score) for k in kept)
    # fruit and trunk below the threshold stay out; the best graft is rescued; the tree passed on its own
    assert names == [("fruit", 0.9), ("graft", 0.17), ("whole_tree", 0.6)]
    assert rescue_single_objects([d("fruit", 0.1)], 0.25, ("graft",)) == []


def test_merge_nms_averages_the_overlapping_boxes_of_one_class_only():
    from applepheno.device.detect.nms import batched_nms, merge_boxes

    boxes = np.array([[10, 10, 50, 50], [12, 10, 52, 50], [8, 10, 48, 50], [11, 10, 51, 50], [200, 0, 240, 40]],
                     dtype=np.float64)
    scores = np.array([0.9, 0.6, 0.6, 0.5, 0.8])
    classes = np.array([1, 1, 1, 2, 1])  # the fourth box overlaps but is another class
    keep = batched_nms(boxes, scores, classes, 0.45)
    assert sorted(keep.tolist()) == [0, 3, 4]
    merged = merge_boxes(boxes, scores, classes, keep, 0.45)
    by_index = dict(zip(keep.tolist(), merged))
    # the +2 and -2 px neighbours weigh the same: the merged box stays put; the lone boxes are unchanged
    np.testing.assert_allclose(by_index[0], [10, 10, 50, 50], atol=1e-9)
    np.testing.assert_allclose(by_index[3], boxes[3])
    np.testing.assert_allclose(by_index[4], boxes[4])
    # an uneven neighbourhood pulls the box towards the heavier side
    skewed = merge_boxes(boxes[:2], scores[:2], classes[:2], np.array([0]), 0.45)[0]
    assert 10 < skewed[0] < 12 and 50 < skewed[2] < 52
