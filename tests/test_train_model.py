"""YOLOv5 model: size, output layout, decode formula, checkpoint round trip."""

import math

import pytest
import torch

from applepheno.train.model import Model, load_checkpoint, save_checkpoint, strip_checkpoint
from applepheno.train.postprocess import decode, non_max_suppression

NAMES = ["fruit", "graft", "trunk", "whole_tree"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def yolov5s():
    torch.manual_seed(0)
    return Model(nc=4, variant="s", names=NAMES, verbose=False)


def test_yolov5s_four_classes_has_about_7_million_parameters(yolov5s):
    n = sum(p.numel() for p in yolov5s.parameters())
    assert 6.9e6 < n < 7.1e6, n
    # the 80-class COCO model of the same YAML has the published YOLOv5s v6 count
    assert sum(p.numel() for p in Model(nc=80, verbose=False).parameters()) == 7_235_389


def test_variants_scale_from_one_yaml():
    sizes = [sum(p.numel() for p in Model(nc=4, variant=v, verbose=False).parameters()) for v in "nsm"]
    assert sizes[0] < 2.0e6 < sizes[1] < 8e6 < sizes[2]


def test_raw_head_maps_have_the_interfaces_layout(yolov5s):
    x = torch.rand(2, 3, 160, 224)
    outs = yolov5s.eval()(x)
    assert [tuple(o.shape) for o in outs] == [(2, 27, 20, 28), (2, 27, 10, 14), (2, 27, 5, 7)]
    assert torch.equal(yolov5s.stride, torch.tensor([8.0, 16.0, 32.0]))
    assert yolov5s.anchors_px.shape == (3, 3, 2)
    assert yolov5s.anchors_px[2, 2].tolist() == [373.0, 326.0]
    assert yolov5s.names == NAMES and yolov5s.nc == 4
    # raw logits: not squashed into (0, 1)
    assert outs[0].min() < 0 or outs[0].max() > 1
    # objectness bias prior of YOLOv5: log(8 / (640 / s)^2) at each level
    b = yolov5s.detect.m[0].bias.view(3, 9)[:, 4]
    assert abs(float(b.detach().mean()) - math.log(8 / 80**2)) < 0.5


def test_decode_matches_the_interfaces_formula():
    nc, na = 4, 3
    anchors = torch.tensor([[10, 13, 16, 30, 33, 23], [30, 61, 62, 45, 59, 119], [116, 90, 156, 198, 373, 326]],
                           dtype=torch.float32).view(3, 3, 2)
    strides = torch.tensor([8.0, 16.0, 32.0])
    torch.manual_seed(1)
    raw = [torch.randn(1, na * (5 + nc), 64 // s, 96 // s) for s in (8, 16, 32)]
    dec = decode(raw, anchors, strides)
    assert dec.shape == (1, 3 * (8 * 12 + 4 * 6 + 2 * 3), 9)
    level, a, i, j = 1, 2, 3, 5  # anchor 2, row 3, column 5 of the stride-16 map
    s = raw[level][0, a * 9:(a + 1) * 9, i, j].sigmoid()
    expect = [(2 * s[0] - 0.5 + j) * 16, (2 * s[1] - 0.5 + i) * 16, (2 * s[2]) ** 2 * 59, (2 * s[3]) ** 2 * 119]
    row = dec[0, 3 * 8 * 12 + a * 4 * 6 + i * 6 + j]
    assert torch.allclose(row[:4], torch.stack(expect), atol=1e-4)
    assert torch.allclose(row[4:], s[4:], atol=1e-6)


def test_class_wise_nms_keeps_overlapping_boxes_of_different_classes():
    # three boxes on one spot: two of class 0 (one suppressed), one of class 1 (kept)
    pred = torch.zeros(1, 3, 7)
    pred[0, :, :4] = torch.tensor([[50, 50, 20, 20], [51, 50, 20, 20], [50, 51, 20, 20]])
    pred[0, :, 4] = torch.tensor([0.9, 0.8, 0.7])
    pred[0, :, 5:] = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    out = non_max_suppression(pred, conf_thres=0.25, iou_thres=0.45)[0]
    assert out[:, 5].tolist() == [0.0, 1.0]
    assert out[:, 4].tolist() == pytest.approx([0.9, 0.7])


def test_checkpoint_round_trip_and_fp16_strip(tmp_path):
    torch.manual_seed(0)
    m = Model(nc=4, variant="n", names=NAMES, verbose=False)
    ema = {k: v.clone() for k, v in m.state_dict().items()}
    ckpt = {"model_yaml": m.yaml, "state_dict": m.state_dict(), "names": NAMES, "imgsz": 320, "epoch": 3,
            "best_fitness": 0.5, "optimizer": {"state": {}}, "ema": {"state_dict": ema, "updates": 10},
            "train_args": {"epochs": 4}}
    save_checkpoint(ckpt, tmp_path / "last.pt")
    assert not list(tmp_path.glob(".*tmp"))  # the temporary file was renamed into place
    loaded = load_checkpoint(tmp_path / "last.pt")
    assert not loaded.training and loaded.imgsz == 320 and loaded.names == NAMES
    x = torch.rand(1, 3, 128, 128)
    m.eval()
    ref = m(x)
    small = strip_checkpoint(tmp_path / "last.pt", tmp_path / "best.pt")
    assert small.stat().st_size < 0.6 * (tmp_path / "last.pt").stat().st_size
    s = torch.load(small, weights_only=True)
    assert s["optimizer"] is None and s["ema"] is None
    assert all(v.dtype == torch.float16 for v in s["state_dict"].values() if v.is_floating_point())
    for r, o in zip(ref, load_checkpoint(small)(x)):
        assert o.dtype == torch.float32
        assert torch.allclose(r, o, atol=0.05, rtol=0.01)


def test_fused_model_gives_the_same_raw_maps():
    torch.manual_seed(0)
    m = Model(nc=4, variant="n", verbose=False)
    for mod in m.modules():  # non-trivial BN statistics
        if isinstance(mod, torch.nn.BatchNorm2d):
            mod.running_mean.uniform_(-0.5, 0.5)
            mod.running_var.uniform_(0.5, 2.0)
    m.eval()
    x = torch.rand(1, 3, 96, 128)
    ref = m(x)
    n_bn = sum(isinstance(mod, torch.nn.BatchNorm2d) for mod in m.modules())
    fused = m.fuse()
    assert n_bn > 0 and not any(isinstance(mod, torch.nn.BatchNorm2d) for mod in fused.modules())
    for r, f in zip(ref, fused(x)):
        assert torch.allclose(r, f, atol=1e-4, rtol=1e-4)


def test_anchor_scale_gives_the_shipped_1280_anchors_and_keeps_the_weights_loadable():
    # the 1280 px stage starts from the 960 px model's weights, so only the anchors may differ
    from pathlib import Path

    from applepheno.errors import UserError
    from applepheno.train.model import read_checkpoint, resolve_yaml, scale_anchors

    base = Model(nc=4, variant="s", verbose=False)
    big = Model(scale_anchors(resolve_yaml(None), 4 / 3), nc=4, variant="s", verbose=False)
    assert {k: v.shape for k, v in base.state_dict().items()} == {k: v.shape for k, v in big.state_dict().items()}
    assert torch.equal(big.anchors_px, torch.round(base.anchors_px * 4 / 3))
    # the shipped model was trained with these anchors (the sidecar carries them to the device)
    shipped = Path(__file__).resolve().parents[1] / "models" / "yolov5s-apple.pt"
    assert read_checkpoint(shipped)["model_yaml"]["anchors"] == big.yaml["anchors"]
    with pytest.raises(UserError, match="anchor scale"):
        scale_anchors(resolve_yaml(None), 0.0)
