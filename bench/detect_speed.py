"""ncnn latency of our .param/.bin against pnnx's for the same model, in one process and one ncnn build.

Layout under model_dir: one export per input size, `<model_dir>/<H>x<W>/<stem>.yaml` (ours) and
`<model_dir>/<H>x<W>/pnnx/<stem>.yaml` (pnnx's), as `applepheno export ncnn --pnnx` writes them. A size
with no export yet is exported first, from `weights` or else a lively random YOLOv5s (time per image does
not depend on the weights' values). Both nets get the same options and the same input; their runs are
interleaved (ours, pnnx, ours, ...) so that load from other processes hits both alike; the median is reported.

    python -m applepheno.bench.detect_speed runs/detect-speed --sizes 640x640 640x480 --runs 10 --threads 2
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from applepheno.device.detect.detector import NcnnDetector, find_sidecar, read_spec


def _export_dir(model_dir: Path, hw: tuple[int, int], weights: str | Path | None) -> Path:
    folder = model_dir / f"{hw[0]}x{hw[1]}"
    if (folder / "pnnx").is_dir() and list(folder.glob("*.yaml")):
        return folder
    from applepheno.export.build import export_ncnn

    if weights is None:
        from applepheno.export.testing import lively_model

        model = lively_model(seed=0, imgsz=min(hw))
    else:
        model = weights
    export_ncnn(model, folder, hw, fp16=True, with_pnnx=True, stem="yolov5s")
    return folder


def _time_ms(det: NcnnDetector, x: np.ndarray) -> tuple[float, float]:
    """(wall ms, process CPU ms) of one forward pass; CPU time is steadier on a shared machine."""
    t0, c0 = time.perf_counter(), time.process_time()
    det.run(x)
    return (time.perf_counter() - t0) * 1000, (time.process_time() - c0) * 1000


def measure_detect_speed(model_dir: str | Path, sizes: list[tuple[int, int]] = ((640, 640), (640, 480)),
                         runs: int = 10, threads: int = 2, warmup: int = 2, weights: str | Path | None = None,
                         fp16: bool | None = None) -> dict:
    """Median ms per forward pass (input -> three heads) of our files and pnnx's, per size."""
    model_dir = Path(model_dir)
    results: dict = {"threads": threads, "runs": runs, "machine": platform.processor() or platform.machine(),
                     "sizes": {}}
    for hw in sizes:
        folder = _export_dir(model_dir, tuple(hw), weights)
        ours_spec = read_spec(find_sidecar(folder))
        peer_spec = read_spec(find_sidecar(folder / "pnnx"))
        ours = NcnnDetector(ours_spec, threads=threads, fp16=fp16)
        peer = NcnnDetector(peer_spec, threads=threads, fp16=fp16)
        x = np.random.default_rng(0).random((3, *ours_spec.input_hw), dtype=np.float32)
        for _ in range(warmup):
            ours.run(x)
            peer.run(x)
        t_ours, t_peer = [], []
        for k in range(runs):
            pair = ((ours, t_ours), (peer, t_peer)) if k % 2 == 0 else ((peer, t_peer), (ours, t_ours))
            for det, acc in pair:
                acc.append(_time_ms(det, x))
        med = {k: statistics.median(t[i] for t in acc) for k, acc, i in
               [("ours", t_ours, 0), ("pnnx", t_peer, 0), ("ours_cpu", t_ours, 1), ("pnnx_cpu", t_peer, 1)]}
        results["sizes"][f"{hw[0]}x{hw[1]}"] = {
            "ours_ms": round(med["ours"], 2), "pnnx_ms": round(med["pnnx"], 2),
            "ratio": round(med["ours"] / med["pnnx"], 4),
            "ours_cpu_ms": round(med["ours_cpu"], 2), "pnnx_cpu_ms": round(med["pnnx_cpu"], 2),
            "cpu_ratio": round(med["ours_cpu"] / med["pnnx_cpu"], 4),
            "ours_runs_ms": [round(t[0], 2) for t in t_ours], "pnnx_runs_ms": [round(t[0], 2) for t in t_peer],
            "fp16_storage": bool(ours.net.opt.use_fp16_storage), "dir": str(folder)}
    return results


def _size(text: str) -> tuple[int, int]:
    h, _, w = text.partition("x")
    return int(h), int(w or h)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model_dir", type=Path)
    p.add_argument("--sizes", nargs="+", type=_size, default=[(640, 640), (640, 480)], metavar="HxW")
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--weights", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = p.parse_args(argv)
    res = measure_detect_speed(args.model_dir, args.sizes, args.runs, args.threads, weights=args.weights)
    print(f"ncnn, {res['threads']} threads, median of {res['runs']} interleaved runs ({res['machine']})")
    print(f"{'size':<10} {'ours ms':>9} {'pnnx ms':>9} {'ours/pnnx':>10}   {'ours cpu':>9} {'pnnx cpu':>9} "
          f"{'ratio':>6}")
    for size, r in res["sizes"].items():
        print(f"{size:<10} {r['ours_ms']:>9.1f} {r['pnnx_ms']:>9.1f} {r['ratio']:>10.3f}   "
              f"{r['ours_cpu_ms']:>9.1f} {r['pnnx_cpu_ms']:>9.1f} {r['cpu_ratio']:>6.3f}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
