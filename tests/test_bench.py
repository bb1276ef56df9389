"""bench/: correctness of the harness, the FLOP counter, the int8 quantizer and the report logic (no timings)."""

from __future__ import annotations

import json
import time

import cv2
import numpy as np
import onnx
import pytest
import yaml
from onnx import TensorProto, helper, numpy_helper

from applepheno.bench import floor, harness, report
from applepheno.bench.detector_map import label_path, read_labels
from applepheno.bench.whole_tree import STAGES, TruthBoxDetector


# ---------------------------------------------------------------------------------------------- harness
def test_percentile_matches_numpy_linear_interpolation():
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 20, 37):
        xs = rng.exponential(50.0, n).tolist()
        for q in (0, 10, 50, 90, 100):
            assert harness.percentile(xs, q) == pytest.approx(float(np.percentile(xs, q)))
    assert harness.median([5, 1, 3]) == 3
    assert harness.median([4, 1, 3, 2]) == 2.5
    with pytest.raises(ValueError):
        harness.percentile([], 50)
    with pytest.raises(ValueError):
        harness.percentile([1.0], 101)


def test_time_call_counts_warmup_and_runs():
    calls = []
    t = harness.time_call(lambda: calls.append(1), runs=7, warmup=2)
    assert len(calls) == 9 and t.n == 7 and t.warmup == 2
    d = t.as_dict()
    assert d["runs"] == 7 and len(d["runs_ms"]) == 7
    assert d["min_ms"] <= d["median_ms"] <= d["p90_ms"]
    capped = harness.time_call(lambda: time.sleep(0.02), runs=1000, warmup=0, max_s=0.1, min_runs=3)
    assert 3 <= capped.n < 1000  # stopped by the time cap, never below min_runs
    assert harness.time_call(lambda: None, runs=4, warmup=0, max_s=0.0, min_runs=3).n == 3


def test_run_isolated_returns_result_and_the_childs_own_peak():
    hog = np.ones(400 * 2**20, np.uint8)  # this process is big; its children must not inherit that peak
    target = "applepheno.bench.floor:_sgemm_child"
    small = harness.run_isolated(target, {"sizes": [64], "repeats": 1}, threads=1)
    big = harness.run_isolated(target, {"sizes": [3072], "repeats": 1}, threads=1)
    assert set(big.result["gflops_per_size"]) == {"3072"}
    # three 3072^2 float32 matrices = 108 MiB more in the big child, and neither near the parent's 400 MiB
    assert 90 < big.peak_rss_mib - small.peak_rss_mib < 200
    assert small.peak_rss_mib < harness.peak_rss_mib() - 300
    del hog
    with pytest.raises(RuntimeError, match="failed"):
        harness.run_isolated("applepheno.bench.harness:no_such_function", {})


def test_other_load_and_note():
    with harness.OtherLoad() as load:
        sum(range(10000))
    assert load.cores >= 0.0
    assert harness.load_note(0.0, 2) is None
    assert "busy" in harness.load_note(1.5, 2)


def test_thread_env_pins_every_pool():
    env = harness.thread_env(2)
    assert all(env[k] == "2" for k in harness.THREAD_ENV) and "OMP_WAIT_POLICY" not in env
    assert harness.thread_env(1, "passive")["OMP_WAIT_POLICY"] == "PASSIVE"


# ---------------------------------------------------------------------------------------------- FLOPs
def _tiny_net(path, h=32, w=32, head_channels=27):
    """images (1,3,h,w) -> conv 3x3 s2 (8) -> relu -> depthwise 3x3 s2 (8 groups) -> 1x1 s2 conv -> head."""
    rng = np.random.default_rng(0)
    inits = [numpy_helper.from_array(rng.normal(0, 0.3, (8, 3, 3, 3)).astype(np.float32), "w1"),
             numpy_helper.from_array(rng.normal(0, 0.1, 8).astype(np.float32), "b1"),
             numpy_helper.from_array(rng.normal(0, 0.3, (8, 1, 3, 3)).astype(np.float32), "w2"),
             numpy_helper.from_array(rng.normal(0, 0.3, (head_channels, 8, 1, 1)).astype(np.float32), "w3")]
    nodes = [helper.make_node("Conv", ["images", "w1", "b1"], ["c1"], kernel_shape=[3, 3], strides=[2, 2],
                              pads=[1, 1, 1, 1]),
             helper.make_node("Relu", ["c1"], ["r1"]),
             helper.make_node("Conv", ["r1", "w2"], ["c2"], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1],
                              group=8),
             helper.make_node("Conv", ["c2", "w3"], ["head_p3"], kernel_shape=[1, 1], strides=[2, 2])]
    graph = helper.make_graph(nodes, "tiny", [helper.make_tensor_value_info("images", TensorProto.FLOAT,
                                                                            [1, 3, h, w])],
                              [helper.make_tensor_value_info("head_p3", TensorProto.FLOAT,
                                                             [1, head_channels, h // 8, w // 8])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def test_flop_counter_on_a_tiny_conv_net(tmp_path):
    d = floor.onnx_macs(_tiny_net(tmp_path / "tiny.onnx", 32, 48))
    # by hand: out HxW 16x24, 8x12, 4x6
    conv1 = 8 * 16 * 24 * (3 * 3 * 3)
    depthwise = 8 * 8 * 12 * (1 * 3 * 3)
    head = 27 * 4 * 6 * (8 * 1 * 1)
    assert d["macs"] == conv1 + depthwise + head
    assert d["flops"] == 2 * d["macs"]
    assert d["input_shape"] == [1, 3, 32, 48]
    assert floor.floor_ms(d["flops"], 100.0) == pytest.approx(d["flops"] / 100e9 * 1000)


def test_sgemm_rate_child_reports_every_size():
    r = floor.measure_sgemm(threads=1, sizes=(128, 256), repeats=1)
    assert set(r["gflops_per_size"]) == {"128", "256"} and r["gflops"] > 0
    assert r["gflops"] == max(r["gflops_per_size"].values())


# ---------------------------------------------------------------------------------------------- int8
def _tiny_detector(tmp_path):
    _tiny_net(tmp_path / "tiny.onnx", 32, 32)
    side = tmp_path / "tiny.yaml"
    side.write_text(yaml.safe_dump({
        "format": "applepheno-detector/1", "names": ["fruit", "graft", "trunk", "whole_tree"],
        "input_size": [32, 32], "strides": [8], "anchors": [[10, 13, 16, 30, 33, 23]],
        "preprocess": {"channel_order": "RGB", "scale": 1 / 255.0, "letterbox_color": [114, 114, 114]},
        "input_blob": "images", "output_blobs": ["head_p3"], "output_layout": "raw_conv",
        "files": {"onnx": "tiny.onnx"}}))
    return side


def _images(folder, n, seed):
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(n):
        img = cv2.GaussianBlur(rng.integers(0, 256, (48, 40, 3), dtype=np.uint8), (5, 5), 0)
        paths.append(folder / f"im{i}.jpg")
        cv2.imwrite(str(paths[-1]), img)
    return paths


def _int8_tracks_fp32(side, q_side):
    from applepheno.device.detect.detector import load_detector, preprocess

    fp32 = load_detector(side, backend="onnxruntime", threads=1)
    int8 = load_detector(q_side, backend="onnxruntime", threads=1)
    for path in _images(q_side.parent / "test", 3, 2):
        chw, _ = preprocess(cv2.imread(str(path)), fp32.spec)
        a, b = fp32.run(chw)[0].ravel(), int8.run(chw)[0].ravel()
        assert np.corrcoef(a, b)[0, 1] > 0.98
        assert not np.array_equal(a, b)  # it really is a different (quantized) model


def test_int8_quantizer_tracks_fp32_on_a_tiny_net(tmp_path):
    """The 0.98 bound holds on every x86-64 CPU by construction, not by luck of the CPU the test runs on.

    The quantizer picks the weight range for the CPU it runs on. With VNNI or AMX, u8 x s8 products are summed
    in int32, so full 8-bit weights never overflow. Without them (AVX2), onnxruntime sums pairs of products in a
    saturating int16 (VPMADDUBSW), so it quantises to 7 bits: 2 x 255 x 64 = 32640 fits, and nothing clips.
    Full-range weights on AVX2 gave a correlation of 0.92 on this net: that is what this test guards.
    """
    from applepheno.bench.quantize import quantize_detector, record_accuracy
    from applepheno.device.detect.cpu import cpu_flags, int8_reduce_range
    from applepheno.device.detect.int8 import int8_verdict, load_int8_detector
    from applepheno.errors import UserError

    side = _tiny_detector(tmp_path)
    q_side = quantize_detector(side, _images(tmp_path / "calib", 12, 1), tmp_path / "int8")
    meta = yaml.safe_load(q_side.read_text())
    assert meta["precision"] == "int8" and meta["files"]["onnx"] == "tiny.int8.onnx"
    q = meta["quantization"]
    assert q["reduce_range"] is int8_reduce_range(cpu_flags()) and q["cpu_flags"] == cpu_flags()
    assert q["weights_bits"] == (7 if q["reduce_range"] else 8)
    q_model = onnx.load(str(q_side.parent / "tiny.int8.onnx"))
    ops = {n.op_type for n in q_model.graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops  # QDQ format
    _int8_tracks_fp32(side, q_side)
    with pytest.raises(UserError, match="no accuracy check"):
        load_int8_detector(q_side)
    assert record_accuracy(q_side, 0.80, 0.795, "val") is True
    assert int8_verdict(q_side)[0] is True
    assert load_int8_detector(q_side, threads=1).backend == "onnxruntime"
    assert record_accuracy(q_side, 0.80, 0.785, "val") is False
    assert yaml.safe_load(q_side.read_text())["accuracy"]["offered"] is False
    with pytest.raises(UserError, match="loses 1.50"):
        load_int8_detector(q_side)
    assert record_accuracy(q_side, 0.0, 0.0, "val", random_weights=True) is False
    assert int8_verdict(side)[0] is False  # the fp32 sidecar is no int8 model


def test_int8_seven_bit_weights_track_fp32_on_any_cpu(tmp_path):
    """7-bit weights are the range that cannot saturate on any x86-64 kernel, so they must hold everywhere."""
    from applepheno.bench.quantize import quantize_detector

    side = _tiny_detector(tmp_path)
    q_side = quantize_detector(side, _images(tmp_path / "calib", 12, 1), tmp_path / "int8", reduce_range=True)
    meta = yaml.safe_load(q_side.read_text())["quantization"]
    assert meta["reduce_range"] is True and meta["range_chosen"] == "by the caller"
    _int8_tracks_fp32(side, q_side)


CPUINFO_AVX2 = "processor\t: 0\nmodel name\t: AMD EPYC 7B13\nflags\t\t: fpu sse2 avx fma avx2 bmi2\n\n"
CPUINFO_AMX = ("processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Platinum 8481C\nflags\t\t: avx2 avx512f "
               "avx512_vnni avx512_bf16 amx_bf16 amx_tile amx_int8\n")


def test_cpu_flags_decide_the_int8_weight_range():
    from applepheno.device.detect.cpu import cpu_flags, cpu_model, int8_reduce_range

    avx2, amx = cpu_flags(cpuinfo_text=CPUINFO_AVX2), cpu_flags(cpuinfo_text=CPUINFO_AMX)
    assert cpu_model(CPUINFO_AVX2) == "AMD EPYC 7B13" and avx2 == ["avx2"]
    assert amx == ["avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_int8", "amx_bf16"]
    assert int8_reduce_range(avx2) is True and int8_reduce_range(amx) is False
    assert int8_reduce_range(["avx2", "avx_vnni"]) is False  # client CPUs' AVX-VNNI sums in int32 too
    assert int8_reduce_range([]) is True  # unknown CPU: the range that is safe everywhere


def test_full_range_int8_is_refused_on_a_cpu_without_vnni(tmp_path):
    from applepheno.bench.quantize import record_accuracy
    from applepheno.device.detect.int8 import int8_verdict

    q_side = tmp_path / "m.int8.yaml"
    (tmp_path / "m.int8.onnx").write_bytes(b"")
    meta = {"format": "applepheno-detector/1", "precision": "int8", "files": {"onnx": "m.int8.onnx"},
            "quantization": {"reduce_range": False, "cpu": "Xeon", "cpu_flags": ["avx2", "avx512_vnni"]}}
    q_side.write_text(yaml.safe_dump(meta))
    record_accuracy(q_side, 0.80, 0.799, "val")
    assert int8_verdict(q_side, flags=["avx2", "avx512_vnni"])[0] is True
    ok, why = int8_verdict(q_side, flags=["avx2"])
    assert ok is False and "saturate" in why and "m.int8.yaml" in why
    meta["quantization"]["reduce_range"] = True
    q_side.write_text(yaml.safe_dump({**meta, "accuracy": yaml.safe_load(q_side.read_text())["accuracy"]}))
    assert int8_verdict(q_side, flags=["avx2"])[0] is True


# ---------------------------------------------------------------------------------------------- mAP inputs
def test_labels_scale_to_pixels(tmp_path):
    img = tmp_path / "ds" / "images" / "val" / "a.jpg"
    lab = label_path(img)
    assert lab == tmp_path / "ds" / "labels" / "val" / "a.txt"
    lab.parent.mkdir(parents=True)
    lab.write_text("2 0.5 0.25 0.2 0.1\n")
    gt = read_labels(lab, 200, 100)
    np.testing.assert_allclose(gt, [[2, 80, 20, 120, 30]])
    assert read_labels(tmp_path / "missing.txt", 10, 10).shape == (0, 5)


def test_split_images_joins_splits(tmp_path):
    from applepheno.bench.detector_map import split_images
    from applepheno.errors import UserError

    for split, n in (("train", 3), ("val", 2)):
        _images(tmp_path / "ds" / "images" / split, n, 0)
    data = tmp_path / "ds" / "data.yaml"
    data.write_text(yaml.safe_dump({"path": str(tmp_path / "ds"), "train": "images/train", "val": "images/val"}))
    assert len(split_images(data, "val")) == 2
    both = split_images(data, "train+val")
    assert len(both) == 5 and len(set(both)) == 5
    with pytest.raises(UserError, match="no 'test' split"):
        split_images(data, "test")


# ---------------------------------------------------------------------------------------------- whole tree
def test_truth_boxes_land_where_the_pipeline_maps_them_back(tmp_path):
    truth = {"camera": {"main": {"width_px": 4000}},
             "labels": [{"cls": 0, "name": "fruit", "box_px": [1000.0, 2000.0, 1100.0, 2120.0]}]}
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    seen = []
    det = TruthBoxDetector(lambda im: seen.append(im.shape), tmp_path / "truth.json")
    image = np.zeros((750, 1000, 3), np.uint8)  # the virtual main image at 1/4 of the photo
    (d,) = det(image)
    assert seen == [image.shape]  # the real detector still ran on the image
    s = 1000 / 4000
    back = (np.asarray(d.box) + 0.5) / s - 0.5  # VirtualCamera.to_main_px
    np.testing.assert_allclose(back, truth["labels"][0]["box_px"])


# ---------------------------------------------------------------------------------------------- report
def _row(label, size, median_ms):
    return {"label": label, "size": size, "net": {"median_ms": median_ms, "p90_ms": median_ms * 1.1, "runs": 24},
            "call": {"median_ms": median_ms + 3}, "round_medians_ms": [median_ms], "peak_rss_mib": 100.0,
            "model_file": "m", "net_over_190": median_ms / 190, "net_over_floor": None}


def test_targets_pick_the_best_backend_and_judge_each_target():
    rows = {f"{r['label']}|{r['size']}": r for r in (
        _row("onnxruntime fp32", "640x480", 45.0), _row("opencv dnn fp32", "640x480", 85.0),
        _row("ncnn (our files)", "640x480", 70.0), _row("ncnn (pnnx files)", "640x480", 75.0),
        _row("ncnn (our files)", "640x640", 100.0), _row("ncnn (pnnx files)", "640x640", 90.0),
        _row("onnxruntime int8", "640x480", 25.0))}
    sgemm = {"gflops": 300.0, "threads": 2, "method": "m", "gflops_per_size": {"4096": 300.0}}
    flops = {"640x480": {"macs": 5.9e9, "gflops": 11.8, "file": "m.onnx"}}
    results = {"floor": {"floor_ms": {"640x480": 40.0}, "sgemm": sgemm, "model_flops": flops, "convention": "c"},
               "detect": {"rows": rows, "threads": 2, "rounds": 2, "runs_per_round": 20, "warmup": 3, "image": "x"},
               "int8": {"accuracy": {"drop_points": 0.4, "random_weights": False, "offered": True, "data": "d",
                                     "fp32": {"map50": 0.8, "map50_95": 0.5, "images": 10},
                                     "int8": {"map50": 0.796, "map50_95": 0.5, "images": 10}}},
               "tree": {"runs": 3, "warmup": 1, "detector": "d", "phones": {"realme-gt-neo2": {
                   "stages": {s: {"median_ms": 1200.0 if s == "total" else 200.0} for s in STAGES},
                   "peak_rss_mib": 900.0, "main_mp": 64.4, "virtual": {"size_px": [2951, 3944]}}}}}
    t = {x["target"]: x for x in report.targets(results)}
    fp32 = next(v for k, v in t.items() if k.startswith("fp32"))
    assert fp32["value"].startswith("onnxruntime fp32") and fp32["met"] is True  # 45 / 40 = 1.125
    assert next(v for k, v in t.items() if k.startswith("int8"))["met"] is True
    ours = {k: v["met"] for k, v in t.items() if k.startswith("our NCNN")}
    assert ours == {"our NCNN files no slower than pnnx's in the same ncnn (640x640)": False,
                    "our NCNN files no slower than pnnx's in the same ncnn (640x480)": True}
    assert next(v for k, v in t.items() if k.startswith("whole 64 MP"))["met"] is False  # 1.2 s
    results["int8"]["accuracy"]["random_weights"] = True
    i8 = next(x for x in report.targets(results) if x["target"].startswith("int8"))
    assert i8["met"] is None  # fast enough, but random weights say nothing about accuracy
    md = report.markdown(results)
    assert "| onnxruntime int8 | 640x480 |" in md and "## Targets" in md
    # the shipped model's own input gets its own target against the paper's 190 ms
    assert not any("its own input" in x["target"] for x in report.targets(results))
    results["model"] = {"own_size": "960x736"}
    rows.update({f"{r['label']}|{r['size']}": r for r in (_row("onnxruntime fp32", "960x736", 150.0),
                                                          _row("ncnn (our files)", "960x736", 240.0))})
    own = next(x for x in report.targets(results) if "its own input 960x736" in x["target"])
    assert own["met"] is True and own["value"] == "onnxruntime fp32: 150.0 ms; ncnn (our files) 240.0 ms"
    rows["onnxruntime int8|960x736"] = _row("onnxruntime int8", "960x736", 60.0)
    own_i8 = next(x for x in report.targets(results) if x["target"].startswith("int8 at the shipped input"))
    assert own_i8["met"] is True and own_i8["value"] == "60.0 vs 150.0 ms (onnxruntime fp32)"
    results["int8"]["size"] = "960x736"  # the accuracy was checked at the shipped input
    assert "drop 0.40 points at 960x736" in next(x for x in report.targets(results)
                                                 if x["target"].startswith("int8 detection"))["value"]
    rows["onnxruntime fp32|960x736"] = _row("onnxruntime fp32", "960x736", 200.0)
    assert next(x for x in report.targets(results) if "its own input" in x["target"])["met"] is False


def test_size_recall_sorts_detections_into_kinds():
    from applepheno.bench.size_recall import _count_kinds

    gt = np.array([[0, 0, 10, 20], [0, 20, 10, 40]], float)
    dets = np.array([[0, 0, 10, 20, 0.9, 2],     # matches section 1
                     [0, 1, 10, 21, 0.8, 2],     # section 1 again
                     [0, 10, 10, 30, 0.7, 2],    # half a section off: IoU 1/3 with either
                     [50, 50, 60, 70, 0.6, 2],   # nowhere near
                     [0, 20, 10, 40, 0.5, 2]])   # matches section 2
    kinds = {"true positive": 0, "duplicate": 0, "misplaced": 0, "elsewhere": 0}
    misplaced = []
    _count_kinds(gt, dets, kinds, misplaced)
    assert kinds == {"true positive": 2, "duplicate": 1, "misplaced": 1, "elsewhere": 1}
    assert np.allclose(misplaced, [(1.0, 10 / 30)])  # right across, a third along the stem


def test_ab_variants_take_each_options_own_type():
    """A variant's settings arrive as the options' types: a float, a bool, an int, a string, a range."""
    from applepheno.bench.ab_options import parse_variant

    name, opts = parse_variant("v:refine_base=True;top_fine=edge;top_edge_frac=0.05;fruit_neighbours=6;"
                               "target_agree_range=0.7,1.7")
    assert name == "v" and opts.refine_base is True and opts.measure.top_fine == "edge"
    assert opts.measure.top_edge_frac == 0.05 and opts.measure.fruit_neighbours == 6
    assert opts.target_agree_range == (0.7, 1.7)
