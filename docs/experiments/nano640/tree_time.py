"""The whole tree with the stage-2 YOLOv5n in two passes (640x480 view, one 1280x960 window) in onnxruntime,
against the shipped YOLOv5s in its one 1280x960 pass, per phone, in one run (bench/whole_tree.py's
measure_tree: a fresh process per phone and model, median of 5 runs after a warm-up, 2 threads).

    python docs/experiments/nano640/tree_time.py runs/candidate_nmix/best.yaml
"""

import sys

from applepheno.bench.harness import machine_info
from applepheno.bench.whole_tree import PHONES, ensure_pair, measure_tree

nano = sys.argv[1]
shipped = "models/yolov5s-apple.yaml"
info = machine_info()
print(f"# {info['cpu']}, {info['usable_cores']} cores, flags {', '.join(info['cpu_flags'])}; onnxruntime, 2 threads")
print("| phone | detector | decode | virtual_focal | detect | match | dense | measure | total ms | peak RSS MiB |")
print("|---|---|---|---|---|---|---|---|---|---|")
for phone in PHONES:
    pair = ensure_pair("runs/bench-cache", phone)
    for name, side in (("YOLOv5s, one 1280x960 pass", shipped), ("YOLOv5n stage 2, two passes", nano)):
        r = measure_tree(pair, side, "onnxruntime", 2, runs=5, warmup=1)
        st = {k: v["median_ms"] for k, v in r["stages"].items()}
        print(f"| {phone} | {name} | {st['decode']:.0f} | {st['virtual_focal']:.0f} | {st['detect']:.0f} | "
              f"{st['match']:.0f} | {st['dense']:.0f} | {st['measure']:.0f} | {st['total']:.0f} | "
              f"{r['peak_rss_mib']:.0f} |", flush=True)
