"""Export toolchain: ONNX export, our ONNX -> NCNN emitter inside the real ncnn runtime, verify, pnnx, CLI."""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

import cv2
import ncnn
import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
import torch.nn as nn
from onnx import TensorProto, helper

from applepheno.cli import main as cli_main
from applepheno.device.detect.detector import preprocess, read_spec
from applepheno.errors import UserError
from applepheno.export.build import export_ncnn
from applepheno.export.ncnn_emitter import FLAG_FP16, onnx_to_ncnn
from applepheno.export.onnx_export import info_from_onnx
from applepheno.export.testing import lively_model
from applepheno.export.verify import smooth_noise, verify_sidecar

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
APPLES = sorted((SHARED / "data" / "apples" / "images").glob("*.jpg"))
IMGSZ = (320, 320)
HEADS = ["head_p3", "head_p4", "head_p5"]
# a random network is less well conditioned than a trained one: beyond |logit| ~20 fp32 itself
# (torch fp32 vs fp64) differs by > 1e-4, so the parity checks use inputs in a trained network's range
LOGIT_RANGE = 20.0


@pytest.fixture(scope="session")
def yolo(tmp_path_factory):
    """YOLOv5s (lively random weights) exported once: ONNX, our .param/.bin (fp16 main, fp32 companion)."""
    out = tmp_path_factory.mktemp("yolo")
    model = lively_model(seed=0, imgsz=IMGSZ[0])
    sidecar = export_ncnn(model, out, IMGSZ, fp16=True, stem="yolov5s")
    yolo = {"dir": out, "sidecar": sidecar, "model": model}
    yolo["images"] = well_conditioned_images(yolo)
    return yolo


def ncnn_heads(param, bin_path, x, blobs=("images", *HEADS), plain=True):
    net = _net(str(param), str(bin_path), plain)
    ex = net.create_extractor()
    ex.input(blobs[0], ncnn.Mat(np.ascontiguousarray(x)))
    outs = []
    for b in blobs[1:]:
        ret, m = ex.extract(b)
        assert ret == 0, b
        outs.append(np.array(m))
    return outs


@functools.cache
def _net(param: str, bin_path: str, plain: bool):
    net = ncnn.Net()
    o = net.opt
    o.num_threads = 2
    o.use_fp16_storage = o.use_fp16_packed = o.use_fp16_arithmetic = False
    if plain:
        o.use_winograd_convolution = o.use_sgemm_convolution = o.use_packing_layout = False
    assert net.load_param(param) == 0
    assert net.load_model(bin_path) == 0
    return net


@functools.cache
def _session(onnx_path):
    return ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])


def ort_run(onnx_path, x):
    sess = _session(onnx_path)
    return sess.run(None, {sess.get_inputs()[0].name: x[None]})


def max_diff(a, b):
    return max(float(np.abs(u.reshape(-1) - v.reshape(-1)).max()) for u, v in zip(a, b))


def well_conditioned_images(yolo, n=2):
    """Shared photos on which the lively network's logits stay in a trained network's range."""
    spec = read_spec(yolo["sidecar"])
    chosen = []
    for p in APPLES:
        x, _ = preprocess(cv2.imread(str(p)), spec)
        if max(float(np.abs(h).max()) for h in ort_run(yolo["dir"] / "yolov5s.onnx", x)) <= LOGIT_RANGE:
            chosen.append(p)
        if len(chosen) == n:
            break
    assert chosen, "no shared photo keeps the test network in range"
    return chosen


# ---------------------------------------------------------------------------------------------- small nets
class ToyNet(nn.Module):
    """Every operator the emitter claims, in one small graph."""

    def __init__(self):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(3, 8, 3, 2, 1, bias=False), nn.BatchNorm2d(8), nn.SiLU())
        self.dw = nn.Conv2d(8, 8, 3, 1, 1, groups=8)
        self.pool = nn.MaxPool2d(5, 1, 2)
        self.up = nn.Upsample(scale_factor=2, mode="nearest")
        self.down = nn.Conv2d(8, 8, 3, 2, 1)
        self.gain = nn.Parameter(torch.linspace(0.5, 1.5, 16).view(1, 16, 1, 1))
        self.head = nn.Conv2d(16, 12, 1)

    def forward(self, x):
        y = self.conv(x)                           # Conv (+BN folded) + Sigmoid*Mul -> Swish
        a, b = torch.split(y, [3, 5], dim=1)       # Split -> Slice
        z = torch.cat((a * torch.sigmoid(b[:, :3]), b), 1)   # Slice -> Crop, Sigmoid, Mul, Concat
        z = self.dw(z) + self.pool(z)              # depthwise conv, MaxPool, Add
        z = self.down(self.up(z))                  # Resize nearest
        z = torch.cat((z, z - 0.25), 1) * self.gain   # scalar Sub, per-channel constant Mul
        h = self.head(z)                           # (1, 12, 16, 16)
        r = h.reshape(1, 3, 4, 256).transpose(2, 3)  # Reshape, Transpose
        return h, r.reshape(1, 3 * 256, 4) / 2.0 + 1.0


def _export_toy(path: Path, imgsz: int = 32) -> Path:
    torch.manual_seed(0)
    net = ToyNet().eval()
    with torch.no_grad():
        net.conv[1].running_mean.uniform_(-0.5, 0.5)
        net.conv[1].running_var.uniform_(0.5, 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(net, (torch.zeros(1, 3, imgsz, imgsz),), str(path), input_names=["images"],
                          output_names=["feat", "flat"], opset_version=13, dynamo=False)
    return path


def test_small_convnet_round_trip_matches_onnxruntime(tmp_path):
    onnx_path = _export_toy(tmp_path / "toy.onnx")
    layers = onnx_to_ncnn(onnx_path, tmp_path / "toy.param", tmp_path / "toy.bin")
    types = {layer.type for layer in layers}
    assert {"Convolution", "ConvolutionDepthWise", "Swish", "Slice", "Crop", "Pooling", "Interp", "Concat",
            "BinaryOp", "MemoryData", "Reshape", "Permute", "Sigmoid", "Split"} <= types
    x = np.random.default_rng(1).random((3, 32, 32), dtype=np.float32)
    ref = ort_run(onnx_path, x)
    out = ncnn_heads(tmp_path / "toy.param", tmp_path / "toy.bin", x, ("images", "feat", "flat"))
    assert out[0].shape == ref[0].shape[1:] and out[1].shape == ref[1].shape[1:]
    assert max_diff(out, [r[0] for r in ref]) <= 1e-4


def _bn_graph(path: Path) -> Path:
    """Conv -> BatchNormalization -> x*sigmoid(x) as separate nodes (the case onnxsim did not fold)."""
    rng = np.random.default_rng(2)
    w = rng.normal(0, 0.3, (4, 3, 3, 3)).astype(np.float32)
    inits = [helper.make_tensor(n, TensorProto.FLOAT, v.shape, v.ravel()) for n, v in [
        ("w", w), ("gamma", rng.uniform(0.5, 1.5, 4).astype(np.float32)),
        ("beta", rng.normal(0, 0.2, 4).astype(np.float32)), ("mean", rng.normal(0, 0.3, 4).astype(np.float32)),
        ("var", rng.uniform(0.5, 2, 4).astype(np.float32))]]
    nodes = [helper.make_node("Conv", ["images", "w"], ["c"], name="/stem/conv/Conv", pads=[1, 1, 1, 1]),
             helper.make_node("BatchNormalization", ["c", "gamma", "beta", "mean", "var"], ["bn"],
                              name="/stem/bn/BatchNormalization", epsilon=1e-3),
             helper.make_node("Sigmoid", ["bn"], ["s"], name="/stem/act/Sigmoid"),
             helper.make_node("Mul", ["bn", "s"], ["out"], name="/stem/act/Mul")]
    graph = helper.make_graph(nodes, "bn", [helper.make_tensor_value_info("images", TensorProto.FLOAT,
                                                                          [1, 3, 16, 16])],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, [1, 4, 16, 16])], inits)
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), str(path))
    return path


def test_unfolded_batchnorm_is_folded_into_the_convolution(tmp_path):
    onnx_path = _bn_graph(tmp_path / "bn.onnx")
    layers = onnx_to_ncnn(onnx_path, tmp_path / "bn.param", tmp_path / "bn.bin")
    assert [layer.type for layer in layers] == ["Input", "Convolution", "Swish"]
    x = np.random.default_rng(3).random((3, 16, 16), dtype=np.float32)
    out = ncnn_heads(tmp_path / "bn.param", tmp_path / "bn.bin", x, ("images", "out"))
    assert max_diff(out, [r[0] for r in ort_run(onnx_path, x)]) <= 1e-5


# ---------------------------------------------------------------------------------------------- YOLOv5s
def test_yolov5s_param_file_is_well_formed(yolo):
    lines = (yolo["dir"] / "yolov5s.param").read_text().splitlines()
    assert lines[0] == "7767517"
    n_layers, n_blobs = map(int, lines[1].split())
    rows = [line.split() for line in lines[2:]]
    assert len(rows) == n_layers
    produced, consumed = [], []
    for r in rows:
        n_in, n_out = int(r[2]), int(r[3])
        consumed += r[4:4 + n_in]
        produced += r[4 + n_in:4 + n_in + n_out]
        assert all("=" in kv for kv in r[4 + n_in + n_out:])
    assert len(produced) == len(set(produced)) == n_blobs
    assert len(consumed) == len(set(consumed)), "a blob feeds two layers without a Split"
    assert set(consumed) <= set(produced)
    assert rows[0][:2] == ["Input", "images"] and set(HEADS) <= set(produced) - set(consumed)
    types = [r[0] for r in rows]
    assert types.count("Convolution") == 60 and types.count("Swish") == 57 and "Split" in types
    assert {"Pooling", "Interp", "Concat", "BinaryOp"} <= set(types)
    assert "model.9.cv1.conv" in produced  # blobs are named after the module that made them


def test_yolov5s_fp32_parity_with_onnxruntime(yolo):
    d = yolo["dir"]
    rng = np.random.default_rng(0)
    spec = read_spec(yolo["sidecar"])
    inputs = [smooth_noise(rng, *IMGSZ)] + [preprocess(cv2.imread(str(p)), spec)[0] for p in yolo["images"]]
    for x in inputs:
        ref = [r[0] for r in ort_run(d / "yolov5s.onnx", x)]
        assert [r.shape for r in ref] == [(27, 40, 40), (27, 20, 20), (27, 10, 10)]
        out = ncnn_heads(d / "yolov5s.param", d / "yolov5s.fp32.bin", x)
        assert max_diff(out, ref) <= 1e-4
        # the default (Winograd, packed) kernels too: the file is right whichever path ncnn picks
        assert max_diff(ncnn_heads(d / "yolov5s.param", d / "yolov5s.fp32.bin", x, plain=False), ref) <= 1e-4


def test_fp16_bin_is_half_the_fp32_bin_and_tagged(yolo):
    d = yolo["dir"]
    b16, b32 = (d / "yolov5s.bin").read_bytes(), (d / "yolov5s.fp32.bin").read_bytes()
    assert 0.49 < len(b16) / len(b32) < 0.51
    assert len(b16) % 4 == 0 and len(b32) % 4 == 0
    assert int.from_bytes(b16[:4], "little") == FLAG_FP16 and int.from_bytes(b32[:4], "little") == 0


def test_fp16_gives_the_same_boxes_after_nms(yolo):
    report = verify_sidecar(yolo["sidecar"], images=yolo["images"], conf_thres=0.1, n_random=1)
    fp16 = next(c for c in report.checks if c.name.startswith("fp16 boxes"))
    assert fp16.ok, report.table()
    n_boxes = int(fp16.value.split()[0])
    assert n_boxes > 0, "the check must see boxes to mean anything"
    assert report.ok, report.table()


def test_fp16_check_catches_damaged_fp16_weights(yolo, tmp_path):
    for f in yolo["dir"].iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    data = bytearray((tmp_path / "yolov5s.bin").read_bytes())
    data[4:3000] = bytes(2996)  # the stem convolution's fp16 weights, after the storage flag
    (tmp_path / "yolov5s.bin").write_bytes(bytes(data))
    report = verify_sidecar(tmp_path / "yolov5s.yaml", images=yolo["images"], conf_thres=0.1, n_random=1)
    checks = {c.name.split(",")[0]: c.ok for c in report.checks}
    assert checks["fp32 heads"] and not checks["fp16 boxes"] and not report.ok


def test_onnx_metadata_and_sidecar_describe_the_model(yolo):
    info = info_from_onnx(yolo["dir"] / "yolov5s.onnx")
    spec = read_spec(yolo["sidecar"])
    model = yolo["model"]
    assert info.names == spec.names == list(model.names)
    assert list(info.input_size) == list(spec.input_hw) == list(IMGSZ)
    assert info.strides == spec.strides == [8, 16, 32]
    assert np.allclose(spec.anchors_px, model.anchors_px.numpy())
    assert spec.input_blob == "images" and spec.output_blobs == HEADS
    proto = onnx.load(str(yolo["dir"] / "yolov5s.onnx"))
    onnx.checker.check_model(proto)
    assert [i.name for i in proto.graph.input] == ["images"] and [o.name for o in proto.graph.output] == HEADS
    for role in ("onnx", "ncnn_param", "ncnn_bin", "ncnn_bin_fp32", "ncnn_bin_fp16"):
        assert spec.file(role).is_file()


# ---------------------------------------------------------------------------------------------- errors
def test_unsupported_operator_names_op_and_node(tmp_path):
    nodes = [helper.make_node("Softmax", ["images"], ["out"], name="/head/softmax/Softmax", axis=1)]
    graph = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("images", TensorProto.FLOAT,
                                                                         [1, 3, 8, 8])],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, [1, 3, 8, 8])])
    path = tmp_path / "softmax.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), str(path))
    with pytest.raises(UserError, match=r"Softmax node '/head/softmax/Softmax'"):
        onnx_to_ncnn(path, tmp_path / "x.param", tmp_path / "x.bin")
    assert not (tmp_path / "x.param").exists()


def test_malformed_onnx_files_give_a_clear_error(tmp_path, yolo):
    good = (yolo["dir"] / "yolov5s.onnx").read_bytes()
    cases = {"truncated.onnx": good[: len(good) // 3], "random.onnx": np.random.default_rng(0).bytes(4096),
             "text.onnx": b"this is not a model\n", "empty.onnx": b""}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    # a graph that parses but fails onnx.checker: a node reads a tensor nobody produces
    nodes = [helper.make_node("Relu", ["nowhere"], ["out"], name="relu")]
    graph = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("images", TensorProto.FLOAT,
                                                                         [1, 3, 8, 8])],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, [1, 3, 8, 8])])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), str(tmp_path / "bad.onnx"))
    for name in [*cases, "bad.onnx", "missing.onnx"]:
        with pytest.raises(UserError) as err:
            onnx_to_ncnn(tmp_path / name, tmp_path / "x.param", tmp_path / "x.bin")
        msg = str(err.value)
        assert msg.startswith(str(tmp_path / name) + ":") and "\n" not in msg, msg


# ---------------------------------------------------------------------------------------------- pnnx, CLI
def test_pnnx_peer_matches_our_files(tmp_path):
    model = lively_model(seed=1, imgsz=128, variant="n")
    ours = export_ncnn(model, tmp_path / "ours", (128, 128), fp16=False, stem="y", with_pnnx=True)
    spec = read_spec(tmp_path / "ours" / "pnnx" / "y.yaml")
    assert spec.input_blob == "in0" and spec.output_blobs == ["out0", "out1", "out2"]
    assert spec.input_hw == (128, 128) and spec.names == read_spec(ours).names
    x = smooth_noise(np.random.default_rng(5), 128, 128)
    theirs = ncnn_heads(spec.file("ncnn_param"), spec.file("ncnn_bin"), x, ("in0", "out0", "out1", "out2"))
    mine = ncnn_heads(tmp_path / "ours" / "y.param", tmp_path / "ours" / "y.bin", x)
    # pnnx folds BatchNorm with its own rounding, so the same model agrees to fp32 precision of its logits
    peak = max(float(np.abs(h).max()) for h in mine)
    assert max_diff(theirs, mine) <= 1e-4 * max(1.0, peak)
    assert (tmp_path / "ours" / "pnnx" / "y.bin").stat().st_size > 0.9 * (tmp_path / "ours" / "y.bin").stat().st_size


def test_cli_verify_passes_and_fails(yolo, tmp_path, capsys):
    images = [str(yolo["images"][0])]
    assert cli_main(["export", "verify", str(yolo["dir"]), "--images", *images]) == 0
    assert "PASS" in capsys.readouterr().out
    # the same files with damaged fp32 weights must fail the parity check
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in yolo["dir"].iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    data = bytearray((bad / "yolov5s.fp32.bin").read_bytes())
    data[4:4000] = bytes(3996)
    (bad / "yolov5s.fp32.bin").write_bytes(bytes(data))
    assert cli_main(["export", "verify", str(bad), "--images", *images]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert cli_main(["export", "verify", str(tmp_path / "nothing")]) == 2


def test_cli_export_onnx_with_checkpoint_and_non_square_size(tmp_path, capsys):
    from applepheno.train.model import Model, save_checkpoint

    model = Model(variant="n", verbose=False, names=["fruit", "graft", "trunk", "whole_tree"])
    ckpt = {"model_yaml": model.yaml, "state_dict": model.state_dict(), "names": model.names, "imgsz": 320,
            "epoch": 0, "best_fitness": 0.0, "optimizer": None, "ema": None, "train_args": {}}
    save_checkpoint(ckpt, tmp_path / "w.pt")
    assert cli_main(["export", "onnx", "--weights", str(tmp_path / "w.pt"), "--out", str(tmp_path / "o"),
                     "--imgsz", "256", "320"]) == 0
    spec = read_spec(tmp_path / "o" / "w.yaml")
    assert spec.input_hw == (256, 320) and spec.names[3] == "whole_tree"
    # a non-square input converts and runs too
    onnx_to_ncnn(spec.file("onnx"), tmp_path / "w.param", tmp_path / "w.bin")
    x = np.random.default_rng(0).random((3, 256, 320), dtype=np.float32)
    ref = [r[0] for r in ort_run(spec.file("onnx"), x)]
    assert ref[0].shape == (27, 32, 40)
    assert max_diff(ncnn_heads(tmp_path / "w.param", tmp_path / "w.bin", x), ref) <= 1e-4
    # without --imgsz the export takes the input the checkpoint was trained at
    save_checkpoint({**ckpt, "input_hw": [320, 256]}, tmp_path / "r.pt")
    assert cli_main(["export", "onnx", "--weights", str(tmp_path / "r.pt"), "--out", str(tmp_path / "o")]) == 0
    assert read_spec(tmp_path / "o" / "r.yaml").input_hw == (320, 256)
    assert cli_main(["export", "onnx", "--weights", str(tmp_path / "w.pt"), "--out", str(tmp_path / "o")]) == 0
    assert read_spec(tmp_path / "o" / "w.yaml").input_hw == (320, 320)  # older files: imgsz square
    assert cli_main(["export", "onnx", "--weights", str(tmp_path / "none.pt"), "--out", str(tmp_path)]) == 2
    assert "none.pt" in capsys.readouterr().err


def test_shipped_files_run_at_the_input_the_checkpoint_was_trained_at():
    from applepheno.train.model import checkpoint_input_hw, read_checkpoint

    root = Path(__file__).resolve().parents[1] / "models"
    spec = read_spec(root / "yolov5s-apple.yaml")
    ckpt = read_checkpoint(root / "yolov5s-apple.pt")
    assert spec.input_hw == checkpoint_input_hw(ckpt)
    assert spec.names == list(ckpt["names"])
    # the exported graph takes that input, too
    dims = onnx.load(str(spec.file("onnx")), load_external_data=False).graph.input[0].type.tensor_type.shape.dim
    assert [d.dim_value for d in dims][2:] == list(spec.input_hw)
