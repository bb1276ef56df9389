"""What tracing the fruit outlines costs per tree, and what all the pair's checks cost together.

Each bench pair (runs/bench-cache/pairs/<phone>-seed1, rendered by `applepheno bench --only tree`) is run
through the pipeline three ways, interleaved, with the detections cached so that the detector's drift does not
enter (its own time is measured once per pair and added to every total):
- "before": the measuring as it was before the pair checked itself (no target depth check, the box's bottom
  as the tree's base, no centre-stem rule, no stem from the dense map, no stem-depth check, fruit from boxes);
- "box": today's defaults with fruit sized from their boxes;
- "now": today's defaults (fruit from their outlines).

    python docs/experiments/fruit_outline/time_outline.py --runs 5
"""

import argparse
import statistics
import time
from pathlib import Path

from applepheno.bench.ab_options import CachedDetector
from applepheno.device.detect.detector import load_detector
from applepheno.device.measure.phenotypes import MeasureOptions
from applepheno.device.pipeline import PipelineOptions, run_pair

p = argparse.ArgumentParser()
p.add_argument("--runs", type=int, default=5)
p.add_argument("--cache", type=Path, default=Path("runs/bench-cache/pairs"))
args = p.parse_args()
det = load_detector("models/yolov5s-apple.yaml", backend="onnxruntime", threads=2)
variants = {
    "before": PipelineOptions(target_agree_range=None, centre_stem=False, stem_from_depth=False, stem_check=False,
                              measure=MeasureOptions(tree_base="box", fruit_size="box")),
    "box": PipelineOptions(measure=MeasureOptions(fruit_size="box")),
    "now": PipelineOptions(),
}
print("| pair | fruit traced | detect ms | whole tree, ms: before / box / now | now / box | now / before |")
print("|---|---|---|---|---|---|")
for folder in sorted(args.cache.iterdir()):
    pair = next(folder.iterdir())
    cached = CachedDetector(det)
    first = run_pair(pair, cached, variants["now"])  # warm-up, and the detections cached for every run below
    detect_ms = first.timings_ms["detect"]
    n_traced = sum(f.horizontal.detail.get("size_from") == "outline" for f in first.phenotypes.fruits)
    times = {k: [] for k in variants}
    for _ in range(args.runs):
        for name, opts in variants.items():
            t = time.perf_counter()
            r = run_pair(pair, cached, opts)
            times[name].append((time.perf_counter() - t) * 1000 - r.timings_ms["detect"] + detect_ms)
    m = {k: statistics.median(v) for k, v in times.items()}
    print(f"| {folder.name} | {n_traced} of {len(first.phenotypes.fruits)} | {detect_ms:.0f} | "
          f"{m['before']:.0f} / {m['box']:.0f} / {m['now']:.0f} | {m['now'] / m['box']:.3f} | "
          f"{m['now'] / m['before']:.3f} |", flush=True)
