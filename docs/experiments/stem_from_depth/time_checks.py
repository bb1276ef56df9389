"""What the centre-stem rule, the stem from the dense map and the stem-depth check cost per tree.

Each bench pair (runs/bench-cache/pairs/<phone>-seed1, rendered by `applepheno bench --only tree`) is run
through the pipeline with the three off (the pipeline as it was before them) and on, interleaved, with the
detections cached so that the detector's drift between runs does not enter; the detector's own time is
measured once per pair and added to both totals.

    python docs/experiments/stem_from_depth/time_checks.py --runs 5

`--off "KEY=V;..."` times other rules the same way (ab_options' variant syntax), e.g. the stem-edge rules:
`--off "one_stem=false;map_depth_for_stem=false;check_without_tree_box=false;edge_colour=grey"`.
"""

import argparse
import statistics
import time
from pathlib import Path

from applepheno.bench.ab_options import CachedDetector, parse_variant
from applepheno.device.detect.detector import load_detector
from applepheno.device.pipeline import PipelineOptions, run_pair

p = argparse.ArgumentParser()
p.add_argument("--runs", type=int, default=5)
p.add_argument("--cache", type=Path, default=Path("runs/bench-cache/pairs"))
p.add_argument("--off", default="centre_stem=false;stem_from_depth=false;stem_check=false",
               help="the settings that switch the rules off (default: the three of this folder)")
args = p.parse_args()
det = load_detector("models/yolov5s-apple.yaml", backend="onnxruntime", threads=2)
_, off = parse_variant("off:" + args.off)
on = PipelineOptions()
print("| pair | detect ms | measuring without, ms | with, ms | whole tree without / with | ratio |")
print("|---|---|---|---|---|---|")
for folder in sorted(args.cache.iterdir()):
    pair = next(folder.iterdir())
    cached = CachedDetector(det)
    first = run_pair(pair, cached, on)  # warm-up, and the detections cached for every run below
    detect_ms = first.timings_ms["detect"]
    times = {"off": [], "on": []}
    for _ in range(args.runs):
        for name, opts in (("off", off), ("on", on)):
            t = time.perf_counter()
            r = run_pair(pair, cached, opts)
            times[name].append((time.perf_counter() - t) * 1000 - r.timings_ms["detect"])
    a, b = statistics.median(times["off"]), statistics.median(times["on"])
    print(f"| {folder.name} | {detect_ms:.0f} | {a:.0f} | {b:.0f} | {a + detect_ms:.0f} / {b + detect_ms:.0f} | "
          f"{(b + detect_ms) / (a + detect_ms):.3f} |")
