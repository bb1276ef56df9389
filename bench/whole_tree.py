"""The whole tree, per stage: from the two JPEG files to the five phenotypes, for each phone at full resolution.

One simulated pair per phone profile is rendered once by `applepheno sim pairs` into the bench cache
(runs/bench-cache/pairs/<phone>-seed<S>/). Each phone is then measured in a fresh process: load the
detector, run the pipeline `warmup` times untimed, then `runs` times; the stage times are the pipeline's
own (device.pipeline.run_pair timings_ms) and the peak resident memory is that process's, detector included.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from applepheno.bench.harness import Timing, run_isolated
from applepheno.errors import UserError

PHONES = ("realme-gt-neo2", "huawei-p30", "xiaomi-10")
STAGES = ("decode", "virtual_focal", "detect", "match", "dense", "measure", "total")
PAPER_TREE_S = 10.0  # the paper: "within 10 s" per tree


def ensure_pair(cache_dir: str | Path, phone: str, seed: int = 1, log=print, timeout_s: float = 900.0) -> Path:
    """The cached simulated pair folder for this phone, rendering it on first use."""
    from applepheno.device.capture.pair import find_pairs

    out = Path(cache_dir) / "pairs" / f"{phone}-seed{seed}"
    found = find_pairs(out) if out.is_dir() else []
    if found:
        return found[0]
    cmd = [sys.executable, "-m", "applepheno", "sim", "pairs", "--phone", phone, "--trees", "1", "--seed",
           str(seed), "--out", str(out)]
    log(f"bench: rendering the {phone} pair once: {' '.join(cmd[2:])}")
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    if run.returncode != 0:
        tail = " | ".join((run.stderr or run.stdout).strip().splitlines()[-3:])
        raise UserError(f"applepheno sim pairs --phone {phone} failed (exit {run.returncode}): {tail}")
    found = find_pairs(out)
    if not found:
        raise UserError(f"{out}: `applepheno sim pairs` wrote no pair folder")
    return found[0]


class TruthBoxDetector:
    """The real detector, run and timed as usual, whose boxes are then replaced by the simulator's labels.

    For random weights only: such a network finds nothing, and a pipeline with no boxes skips matching
    and measuring, so its stage times would say nothing. The labels (truth.json, upright main px) are
    scaled to the image the pipeline hands the detector (the virtual main image, a pure rescale).
    """

    def __init__(self, detector, truth_json: Path):
        import json

        self.detector = detector
        truth = json.loads(Path(truth_json).read_text())
        self.main_width_px = float(truth["camera"]["main"]["width_px"])
        self.labels = [(int(lb["cls"]), str(lb["name"]), tuple(float(v) for v in lb["box_px"]))
                       for lb in truth["labels"]]

    def __call__(self, image_bgr):
        from applepheno.device.detect.detector import Detection

        self.detector(image_bgr)  # the network's cost stays in the detect stage
        s = image_bgr.shape[1] / self.main_width_px
        return [Detection(c, n, 1.0, tuple((v + 0.5) * s - 0.5 for v in box)) for c, n, box in self.labels]


def _tree_child(pair: str, sidecar: str, backend: str, threads: int, runs: int, warmup: int,
                truth_boxes: bool = False) -> dict:
    """In a child process: the pipeline on one pair, repeatedly; per-stage times and what it measured."""
    from applepheno.device.detect.detector import load_detector
    from applepheno.device.pipeline import PipelineOptions, run_pair

    det = load_detector(sidecar, backend=backend, threads=threads)
    if truth_boxes:
        det = TruthBoxDetector(det, Path(pair) / "truth.json")
    opts = PipelineOptions()
    first = None
    stage_runs: dict[str, list[float]] = {s: [] for s in STAGES}
    result = None
    for k in range(warmup + runs):
        result = run_pair(pair, det, opts)
        if first is None:
            first = {s: round(result.timings_ms.get(s, float("nan")), 1) for s in STAGES}
        if k >= warmup:
            for s in STAGES:
                stage_runs[s].append(result.timings_ms[s])
    d = result.as_dict()
    main_i, uw_i = result.pair.main.intrinsics, result.pair.ultrawide.intrinsics
    work_focal = d["virtual_camera"]["focal_px"]
    reduce = 1
    if opts.mode == "fast":
        from applepheno.device.stereo.virtual_focal import choose_jpeg_reduction

        reduce = choose_jpeg_reduction(main_i.width_px, main_i.width_px * work_focal / main_i.focal_px)
    return {"main_decode_reduction": reduce, "ultrawide_upscale": round(work_focal / uw_i.focal_px, 3),
            "stages": {s: {k: v for k, v in Timing(t, warmup).as_dict().items() if k != "runs_ms"}
                       for s, t in stage_runs.items()},
            "first_run_ms": first, "main_wh": [result.pair.main.width_px, result.pair.main.height_px],
            "ultrawide_wh": [result.pair.ultrawide.width_px, result.pair.ultrawide.height_px],
            "virtual": d["virtual_camera"], "detections": len(d["detections"]), "flags": d["flags"],
            "phenotypes": d["phenotypes"], "options": {"mode": opts.mode, "upsample": opts.upsample}}


def measure_tree(pair: str | Path, sidecar: str | Path, backend: str = "onnxruntime", threads: int = 2,
                 runs: int = 3, warmup: int = 1, truth_boxes: bool = False) -> dict:
    iso = run_isolated("applepheno.bench.whole_tree:_tree_child",
                       {"pair": str(pair), "sidecar": str(sidecar), "backend": backend, "threads": threads,
                        "runs": runs, "warmup": warmup, "truth_boxes": truth_boxes}, threads=threads)
    main = Path(pair) / "main.jpg"
    return {**iso.result, "pair": str(pair), "backend": backend, "threads": threads, "sidecar": str(sidecar),
            "boxes": "simulator labels (detector still run)" if truth_boxes else "detector",
            "peak_rss_mib": iso.peak_rss_mib, "runs": runs, "warmup": warmup,
            "main_mp": round(iso.result["main_wh"][0] * iso.result["main_wh"][1] / 1e6, 1),
            "main_jpeg_mib": round(main.stat().st_size / 2**20, 2) if main.is_file() else None}
