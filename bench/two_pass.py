"""Detection cost per tree: one 1280x960 pass against two passes (a small whole view, windows over the canopy).

For each image of a labelled split the two ways are timed (median of `--rounds` calls after a warm-up) and
scored inside the labelled tree (bench.detector_map's `inside_tree`: the parts measuring uses). The cost in
GFLOPs is the network's conv arithmetic per input pixel (bench.floor's convention, counted on the sidecar's
ONNX, linear in the input area for a fully convolutional net) times the pixels a tree's passes feed it; the
floor is that over this CPU's sgemm rate on the same threads.

    python -m applepheno.bench.two_pass --model runs/candidate/best.yaml --data data/sim300-1280-paper/data.yaml \
        --images 24 --out bench/results/avx2/two_pass.md
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from applepheno.bench.detector_map import VAL_CONF, VAL_IOU, detector_map50, split_images
from applepheno.bench.floor import floor_ms, measure_sgemm, onnx_macs
from applepheno.bench.harness import machine_info
from applepheno.device.detect.detector import find_sidecar, load_detector, read_spec
from applepheno.device.detect.two_pass import TwoPassDetector, TwoPassSettings

THREADS = 2


def _median_ms(fn, img: np.ndarray, rounds: int) -> float:
    fn(img)  # warm-up: ncnn builds its pipelines for a new input shape on the first call
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn(img)
        times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    import cv2

    ap = argparse.ArgumentParser(prog="python -m applepheno.bench.two_pass", description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True, type=Path, help="exported detector (sidecar or its folder)")
    ap.add_argument("--data", required=True, type=Path, help="labelled data.yaml (1280x960 photos)")
    ap.add_argument("--split", default="val")
    ap.add_argument("--images", type=int, default=24, help="how many images of the split (default 24)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--view", type=int, nargs=2, default=None, metavar=("LONG", "SHORT"),
                    help="whole-view input (default: the sidecar's two_pass settings, else 640 480)")
    ap.add_argument("--region", choices=["tree", "frame"], default=None,
                    help="windows over the tree's box or the whole frame (default: the sidecar's, else tree)")
    ap.add_argument("--out", type=Path, help="also write the report (markdown) here")
    a = ap.parse_args(argv)

    sidecar = find_sidecar(a.model)
    spec = read_spec(sidecar)
    settings = TwoPassSettings.from_sidecar(spec.two_pass) or TwoPassSettings()
    if a.view:
        settings = replace(settings, view_hw=tuple(a.view))
    if a.region:
        settings = replace(settings, region=a.region, window_px=1280 if a.region == "frame" else 640)
    macs = onnx_macs(spec.file("onnx"))
    h, w = macs["input_shape"][2:]
    gflops_per_px = macs["gflops"] / (h * w)
    rate = measure_sgemm(THREADS)["gflops"]
    info = machine_info()

    single = load_detector(sidecar, "ncnn", THREADS, VAL_CONF, VAL_IOU, passes="single")
    two = TwoPassDetector(load_detector(sidecar, "ncnn", THREADS, VAL_CONF, VAL_IOU, passes="single"), settings)
    ort = load_detector(sidecar, "onnxruntime", THREADS, VAL_CONF, VAL_IOU, passes="single")
    rows = {"ncnn, one pass": [], "onnxruntime, one pass": [], "ncnn, two passes": []}
    ort_two = None
    if ort.free_input_shape:  # an export with `onnx_any_shape` (export ncnn --two-pass) runs both passes here too
        ort_two = TwoPassDetector(load_detector(sidecar, "onnxruntime", THREADS, VAL_CONF, VAL_IOU, passes="single"),
                                  settings)
        rows["onnxruntime, two passes"] = []
    px_two = []
    images = split_images(a.data, a.split)[:a.images]
    for k, path in enumerate(images, 1):
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        rows["ncnn, one pass"].append(_median_ms(single, img, a.rounds))
        rows["onnxruntime, one pass"].append(_median_ms(ort, img, a.rounds))
        rows["ncnn, two passes"].append(_median_ms(two, img, a.rounds))
        if ort_two is not None:
            rows["onnxruntime, two passes"].append(_median_ms(ort_two, img, a.rounds))
        px_two.append(sum(hh * ww for hh, ww in two.last_inputs))
        print(f"  {k}/{len(images)} {path.name}: " + ", ".join(f"{n} {v[-1]:.0f} ms" for n, v in rows.items()),
              file=sys.stderr)
    ap_one = detector_map50(sidecar, "ncnn", a.data, a.split, THREADS, a.images, inside_tree=True)
    ap_two = detector_map50(sidecar, "ncnn", a.data, a.split, THREADS, a.images, two_pass=settings,
                            inside_tree=True)

    gf_one = gflops_per_px * h * w
    gf_two = gflops_per_px * float(np.mean(px_two))
    flags = " ".join(info["cpu_flags"]) or "no AVX2"
    names = spec.names
    lines = [f"# python -m applepheno.bench.two_pass {' '.join(argv if argv is not None else sys.argv[1:])}",
             f"# {info['cpu']} ({flags}), {THREADS} threads; sgemm {rate:.0f} GFLOP/s; {sidecar}",
             f"# {len(images)} images of {a.data} ({a.split}); two passes: {settings.as_dict()}",
             "", "| detection per tree | GFLOPs | ms, median | x floor | "
             + " | ".join(f"AP@0.5 {n}" for n in names) + " |", "|---" * (4 + len(names)) + "|"]
    table = [("ncnn, one pass", gf_one, ap_one), ("onnxruntime, one pass", gf_one, ap_one),
             ("ncnn, two passes", gf_two, ap_two)]
    if ort_two is not None:
        table.append(("onnxruntime, two passes", gf_two, ap_two))
    for label, gf, ap_r in table:
        ms = statistics.median(rows[label])
        aps = " | ".join("-" if ap_r["ap50_per_class"][n] is None else f"{100 * ap_r['ap50_per_class'][n]:.1f}"
                         for n in names)
        lines.append(f"| {label} | {gf:.1f} | {ms:.0f} | {ms / floor_ms(gf * 1e9, rate):.2f} | {aps} |")
    lines += ["", "AP counts only the parts inside a labelled whole-tree box (onnxruntime's one pass is scored "
              "as ncnn's: the same network, within a pixel); ms is the median over images of each image's median, at "
              f"the AP's confidence floor ({VAL_CONF}), where NMS has more boxes to sort than at the device's 0.25."]
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = a.out.with_name(a.out.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
