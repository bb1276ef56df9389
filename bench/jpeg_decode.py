"""JPEG decode cost: cv2.imread of a full-resolution phone photo in full and at libjpeg's DCT reductions.

libjpeg can skip the high-frequency coefficients and decode 1/2, 1/4 or 1/8 of each side for less than
the full cost (the entropy decoding still reads every byte); the pipeline relies on this for the main photo.
"""

from __future__ import annotations

from pathlib import Path

from applepheno.bench.harness import run_isolated, time_call

FLAGS = {1: "IMREAD_COLOR", 2: "IMREAD_REDUCED_COLOR_2", 4: "IMREAD_REDUCED_COLOR_4", 8: "IMREAD_REDUCED_COLOR_8"}


def _decode_child(path: str, runs: int, warmup: int) -> dict:
    import cv2

    out = {}
    for reduce, flag_name in FLAGS.items():
        flag = getattr(cv2, flag_name) | cv2.IMREAD_IGNORE_ORIENTATION
        img = cv2.imread(path, flag)
        if img is None:
            raise FileNotFoundError(f"{path}: cv2 cannot decode")
        t = time_call(lambda f=flag: cv2.imread(path, f), runs=runs, warmup=warmup)
        out[str(reduce)] = {"flag": flag_name, "decoded_wh": [img.shape[1], img.shape[0]],
                            **{k: v for k, v in t.as_dict().items() if k != "runs_ms"}}
    return out


def measure_decode(path: str | Path, runs: int = 5, warmup: int = 1) -> dict:
    """Median / p90 decode time per reduction of one JPEG, one thread (libjpeg decodes serially)."""
    path = Path(path)
    iso = run_isolated("applepheno.bench.jpeg_decode:_decode_child",
                       {"path": str(path), "runs": runs, "warmup": warmup}, threads=1)
    return {"file": str(path), "file_mib": round(path.stat().st_size / 2**20, 2), "per_reduction": iso.result,
            "peak_rss_mib": iso.peak_rss_mib}
