"""Detection per image, backends side by side: each (backend, model file, input size) in a fresh process.

Shared machines drift by tens of percent over a minute, so the configurations run in rounds, the second
round in reverse order (A B C D, D C B A): a slow spell hits every backend about equally, and the per-round
medians show how much the machine drifted. Reported per configuration: the network alone (`Detector.run`
on a prepared input: what the FLOP floor bounds) and the whole `Detector.__call__` (letterbox, network,
decode, NMS: what the phone pays per image), both median and p90 over every timed run of every round.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from applepheno.bench.harness import Timing, median, run_isolated, time_call

PAPER_DETECT_MS = 190.0  # the paper: "about 190 ms for each image" with NCNN on the phone
REPO = Path(__file__).resolve().parents[1]
DEFAULT_IMAGE = REPO.parent / "shared" / "data" / "apples" / "images"


@dataclass(frozen=True)
class DetectConfig:
    label: str  # e.g. "ncnn (our files)"
    backend: str  # ncnn | onnxruntime | opencv
    sidecar: str
    size_label: str
    model_file: str  # the file the backend reads, for the table


def bench_image(image: str | Path | None = None) -> str:
    """A real orchard photo (shared data) so NMS sees a realistic image; any image gives the same network time."""
    p = Path(image) if image else DEFAULT_IMAGE
    if p.is_dir():
        found = sorted(p.glob("*.jpg"))
        if not found:
            raise FileNotFoundError(f"{p}: no .jpg to run the detector on")
        p = found[0]
    return str(p)


def _detect_child(sidecar: str, backend: str, threads: int, runs: int, warmup: int, call_runs: int,
                  image: str, max_s: float | None = None) -> dict:
    """In a child process: load the detector, time the network and the whole call."""
    import time

    import cv2

    from applepheno.device.detect.detector import load_detector, preprocess

    t0 = time.perf_counter()
    det = load_detector(sidecar, backend=backend, threads=threads)
    load_ms = (time.perf_counter() - t0) * 1000
    img = cv2.imread(image, cv2.IMREAD_COLOR)
    chw, _ = preprocess(img, det.spec)
    net = time_call(lambda: det.run(chw), runs=runs, warmup=warmup, max_s=max_s)
    call = time_call(lambda: det(img), runs=call_runs, warmup=1, max_s=None if max_s is None else max_s / 4)
    return {"load_ms": round(load_ms, 1), "net": net.as_dict(), "call": call.as_dict(),
            "detections": len(det(img)), "input_hw": list(det.spec.input_hw)}


def run_rounds(configs: list[DetectConfig], threads: int = 2, runs: int = 20, warmup: int = 3, rounds: int = 2,
               call_runs: int = 10, image: str | None = None, max_s: float | None = None,
               omp_wait: str | None = None, log=print) -> dict[str, dict]:
    """Time every config in `rounds` alternating rounds; returns label|size -> merged figures.

    max_s caps each child's timed network runs (see harness.time_call); omp_wait sets OMP_WAIT_POLICY.
    """
    image = bench_image(image)
    merged: dict[str, dict] = {}
    order = list(configs)
    for r in range(rounds):
        for cfg in order if r % 2 == 0 else order[::-1]:
            key = f"{cfg.label}|{cfg.size_label}"
            entry = merged.setdefault(key, {"config": cfg, "net": [], "call": [], "round_medians_ms": [],
                                            "peak_rss_mib": 0.0, "load_ms": [], "error": None})
            if entry["error"]:
                continue
            try:
                iso = run_isolated("applepheno.bench.detection:_detect_child",
                                   {"sidecar": cfg.sidecar, "backend": cfg.backend, "threads": threads,
                                    "runs": runs, "warmup": warmup, "call_runs": call_runs, "image": image,
                                    "max_s": max_s}, threads=threads, omp_wait=omp_wait)
            except Exception as exc:  # noqa: BLE001 - one backend failing must not lose the others' figures
                entry["error"] = str(exc)
                log(f"bench: detect {key}: {exc}")
                continue
            res = iso.result
            entry["net"] += res["net"]["runs_ms"]
            entry["call"] += res["call"]["runs_ms"]
            entry["round_medians_ms"].append(res["net"]["median_ms"])
            entry["peak_rss_mib"] = max(entry["peak_rss_mib"], iso.peak_rss_mib)
            entry["load_ms"].append(res["load_ms"])
            entry["detections"] = res["detections"]
            log(f"bench: detect {key} round {r + 1}: net median {res['net']['median_ms']:.1f} ms")
    out = {}
    for key, e in merged.items():
        cfg: DetectConfig = e["config"]
        row = {"label": cfg.label, "backend": cfg.backend, "size": cfg.size_label, "sidecar": cfg.sidecar,
               "model_file": cfg.model_file, "threads": threads, "warmup_per_round": warmup, "rounds": rounds,
               "image": image, "omp_wait_policy": omp_wait or "library default", "error": e["error"]}
        if e["net"]:
            net, call = Timing(e["net"], warmup), Timing(e["call"], 1)
            row.update({"net": {k: v for k, v in net.as_dict().items() if k != "runs_ms"},
                        "call": {k: v for k, v in call.as_dict().items() if k != "runs_ms"},
                        "round_medians_ms": e["round_medians_ms"], "peak_rss_mib": e["peak_rss_mib"],
                        "load_ms": median(e["load_ms"]), "detections": e.get("detections")})
        out[key] = row
    return out


def add_ratios(rows: dict[str, dict], floor_ms_by_size: dict[str, float]) -> None:
    """Each row's median as a ratio to the paper's 190 ms and to the FLOP floor at its size."""
    for row in rows.values():
        if "net" not in row:
            continue
        floor = floor_ms_by_size.get(row["size"])
        row["floor_ms"] = round(floor, 2) if floor else None
        row["net_over_190"] = round(row["net"]["median_ms"] / PAPER_DETECT_MS, 3)
        row["call_over_190"] = round(row["call"]["median_ms"] / PAPER_DETECT_MS, 3)
        row["net_over_floor"] = round(row["net"]["median_ms"] / floor, 3) if floor else None
