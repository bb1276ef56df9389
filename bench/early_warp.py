"""The ultra-wide warped while the main photo decodes, against after it: one process, turns interleaved.

Each phone's bench pair (runs/bench-cache/pairs, as `applepheno bench --only tree` renders them) is measured
`--rounds` times each way, in turns, by device.pipeline.run_pair with the onnxruntime detector. "after" is
the pipeline's decode without the early warp (the two photos decoded in parallel, the warp done inside the
virtual-focal stage), as before the change. The figure is decode + virtual_focal, the two stages the warp
moves between; the ratio is early over after, per phone, in the same run.

    python -m applepheno.bench.early_warp --rounds 6 --out bench/results/avx2/early_warp.md
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from applepheno.bench.harness import machine_info
from applepheno.bench.whole_tree import PHONES, ensure_pair
from applepheno.device import pipeline as P
from applepheno.device.capture.pair import load_images
from applepheno.device.detect.detector import load_detector

STAGES = ("decode", "virtual_focal", "detect", "match", "dense", "measure", "total")


def decode_after(pair, opts, rotation=None, distortion=None):
    """The decode as it was: both photos in parallel, no early warp."""
    return (*load_images(pair, main_reduce=P.main_reduction(pair, opts), uw_reduce=1, parallel=True), None)


def time_phone(pair_dir: Path, detector, rounds: int) -> dict[str, dict[str, float]]:
    early = P.decode_pair
    ways = {"early": early, "after": decode_after}
    runs: dict[str, list[dict]] = {k: [] for k in ways}
    try:
        for fn in ways.values():  # a warm-up each way
            P.decode_pair = fn
            P.run_pair(pair_dir, detector)
        for _ in range(rounds):
            for name, fn in ways.items():
                P.decode_pair = fn
                runs[name].append(P.run_pair(pair_dir, detector).timings_ms)
    finally:
        P.decode_pair = early
    return {name: {s: statistics.median(t[s] for t in ts) for s in STAGES} for name, ts in runs.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/yolov5s-apple.yaml", help="detector sidecar (onnxruntime)")
    ap.add_argument("--cache", default="runs/bench-cache", help="the bench's cache folder (pairs rendered there)")
    ap.add_argument("--rounds", type=int, default=6, help="timed runs each way per phone (default 6)")
    ap.add_argument("--out", help="write the table here (markdown) as well as printing it")
    args = ap.parse_args(argv)
    det = load_detector(args.model, backend="onnxruntime", threads=2)
    info = machine_info()
    flags = ", ".join(info["cpu_flags"]) if isinstance(info["cpu_flags"], list) else info["cpu_flags"]
    lines = [f"# Early ultra-wide warp: {info['cpu']}, {info['usable_cores']} cores, flags {flags}", "",
             f"`python -m applepheno.bench.early_warp --rounds {args.rounds}`; median ms over {args.rounds} "
             "interleaved runs each way after a warm-up, 2 threads.", "",
             "| phone | way | " + " | ".join(f"{s} ms" for s in STAGES) + " | decode + virtual_focal | ratio |",
             "|---|---|" + "---|" * (len(STAGES) + 2)]
    for phone in PHONES:
        pair_dir = ensure_pair(args.cache, phone)
        t = time_phone(pair_dir, det, args.rounds)
        both = {k: v["decode"] + v["virtual_focal"] for k, v in t.items()}
        for way in ("after", "early"):
            ratio = f"{both[way] / both['after']:.2f}x" if way == "early" else "1.00x"
            lines.append(f"| {phone} | {way} | " + " | ".join(f"{t[way][s]:.0f}" for s in STAGES)
                         + f" | {both[way]:.0f} | {ratio} |")
        print(lines[-2], lines[-1], sep="\n", flush=True)
    text = "\n".join(lines) + "\n"
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
