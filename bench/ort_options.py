"""Which onnxruntime session options move the detector's fp32 time, against the FLOP floor of this CPU.

    python -m applepheno.bench.ort_options --onnx models/yolov5s-apple.onnx \
        --onnx runs/bench-cache/models/<key>/640x480/yolov5s-apple.onnx --out bench/results/avx2/ort_options.md

Each variant is one InferenceSession with the device detector's settings (2 intra-op threads, 1 inter-op,
ORT_ENABLE_ALL, spinning threads) and one change. Variants are timed in turns, `--rounds` rounds of `--runs`
calls each, each round starting one variant later, so a drift of the machine falls on all of them alike.
The figure is the median over all calls, with its ratio to the baseline in the same run and to the floor
(the graph's multiply-accumulates x 2 at the sgemm rate numpy's BLAS reaches on this CPU with the same
threads, bench/floor.py).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

THREADS = 2


def variants(threads: int = THREADS) -> dict[str, dict]:
    """name -> {intra, level, config: {key: value}}; the first is the device detector's own session."""
    base = {"intra": threads, "level": "ALL", "config": {}}
    other_cpu = str(2 if threads > 1 else 1)
    return {
        "device settings (baseline)": base,
        "threads do not spin (allow_spinning 0)": {**base, "config": {"session.intra_op.allow_spinning": "0"}},
        "ORT_ENABLE_EXTENDED (no NCHWc layout pass)": {**base, "level": "EXTENDED"},
        "ORT_ENABLE_BASIC": {**base, "level": "BASIC"},
        "denormals as zero": {**base, "config": {"session.set_denormal_as_zero": "1"}},
        f"worker thread pinned to CPU {other_cpu}": {**base,
                                                     "config": {"session.intra_op_thread_affinities": other_cpu}},
        "1 intra-op thread": {**base, "intra": 1},
    }


def make_session(onnx_path: Path, v: dict):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = int(v["intra"])
    so.inter_op_num_threads = 1
    so.log_severity_level = 3
    so.graph_optimization_level = getattr(ort.GraphOptimizationLevel, f"ORT_ENABLE_{v['level']}")
    for key, value in v["config"].items():
        so.add_session_config_entry(key, value)
    return ort.InferenceSession(str(onnx_path), so, providers=["CPUExecutionProvider"])


def time_variants(onnx_path: Path, rounds: int, runs: int, threads: int = THREADS) -> dict[str, list[float]]:
    sessions = {}
    for name, v in variants(threads).items():
        try:
            sessions[name] = make_session(onnx_path, v)
        except Exception as exc:  # noqa: BLE001 - an option this onnxruntime lacks is reported, not fatal
            print(f"  {name}: not available ({exc.__class__.__name__}: {str(exc)[:80]})", file=sys.stderr)
    inp = next(iter(sessions.values())).get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in inp.shape]
    x = np.random.default_rng(0).random(shape, dtype=np.float32)
    times: dict[str, list[float]] = {n: [] for n in sessions}
    for s in sessions.values():  # warm-up: first runs allocate and pack weights
        for _ in range(2):
            s.run(None, {inp.name: x})
    names = list(sessions)
    for r in range(rounds):
        # each round starts one variant later, so none is always the first after a pause
        for name in names[r % len(names):] + names[:r % len(names)]:
            s = sessions[name]
            for _ in range(runs):
                t0 = time.perf_counter()
                s.run(None, {inp.name: x})
                times[name].append((time.perf_counter() - t0) * 1000.0)
        print(f"  round {r + 1}/{rounds}", file=sys.stderr)
    return times


def main(argv: list[str] | None = None) -> int:
    from applepheno.bench.floor import floor_ms, measure_sgemm, onnx_macs
    from applepheno.bench.harness import machine_info

    ap = argparse.ArgumentParser(prog="python -m applepheno.bench.ort_options", description=__doc__.split("\n\n")[0])
    ap.add_argument("--onnx", action="append", type=Path, required=True, help="static-shape ONNX (repeat)")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--runs", type=int, default=5, help="calls per variant per round")
    ap.add_argument("--out", type=Path, help="also write the markdown report here")
    a = ap.parse_args(argv)
    info = machine_info()
    sgemm = measure_sgemm(threads=THREADS)
    rate = float(sgemm["gflops"])
    lines = [f"# python -m applepheno.bench.ort_options {' '.join(argv if argv is not None else sys.argv[1:])}", "",
             f"CPU: {info['cpu']}; flags: {' '.join(info['cpu_flags'])}; onnxruntime "
             f"{info['versions'].get('onnxruntime')}; load average at start {info['loadavg'][0]:.2f}; "
             f"sgemm ({THREADS} threads, numpy BLAS) {rate:.0f} GFLOP/s; median of {a.rounds} x {a.runs} calls "
             f"per variant, timed in turns (rotating order).", ""]
    for path in a.onnx:
        macs = onnx_macs(path)
        flops = float(macs["flops"])
        floor = floor_ms(flops, rate)
        print(f"{path}: {flops / 1e9:.1f} GFLOPs, floor {floor:.1f} ms", file=sys.stderr)
        times = time_variants(path, a.rounds, a.runs)
        base = float(np.median(next(iter(times.values()))))
        lines += [f"## {path} ({flops / 1e9:.1f} GFLOPs, floor {floor:.1f} ms)", "",
                  "| variant | median ms | p90 ms | x baseline | x floor |", "|---|---|---|---|---|"]
        for name, t in times.items():
            med = float(np.median(t))
            lines.append(f"| {name} | {med:.1f} | {float(np.percentile(t, 90)):.1f} | {med / base:.3f} | "
                         f"{med / floor:.2f} |")
        lines.append("")
    text = "\n".join(lines)
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = a.out.with_suffix(".tmp")
        tmp.write_text(text + "\n")
        os.replace(tmp, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
