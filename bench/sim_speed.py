"""Simulator speed: a full-resolution Realme GT Neo2 pair and a 640-px training image, on one core.

    .venv/bin/python bench/sim_speed.py [--repeats N] [--pair-scale F]

Times are medians over `repeats` different seeds (wall and CPU), with OpenCV limited to one thread; a pair
includes rendering both cameras, the sensor effects, truth, and writing both JPEGs, capture.json and
truth.json. Texture tiles are made once per process before timing (cached, as in any long run).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import cv2

from applepheno.device.capture.profiles import load_profile
from applepheno.sim import textures
from applepheno.sim.dataset import render_training_image
from applepheno.sim.pairs import pair_scene, render_pair, write_pair
from applepheno.sim.scene import Knobs


def _median_s(fn, repeats: int) -> tuple[float, float, list[float]]:
    """Median wall and CPU seconds (CPU time is what counts on a shared machine; both are reported)."""
    wall, cpu = [], []
    for i in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn(i)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu), wall


def measure_sim_speed(repeats: int = 3, pair_scale: float = 1.0, threads: int = 1) -> dict:
    cv2.setNumThreads(threads)
    t0 = time.perf_counter()
    for name in ("bark", "bark_fine", "grass", "grass_blades", "soil", "clouds", "speckle", "foliage", "hills"):
        textures.tile(name)
    tiles_s = time.perf_counter() - t0
    prof = load_profile("realme-gt-neo2")

    with tempfile.TemporaryDirectory() as tmp:
        def one_pair(i: int) -> None:
            scene = pair_scene(prof, [1000 + i, 1], Knobs())
            pair = render_pair(prof, scene, pair_scale)
            write_pair(pair, Path(tmp) / f"tree_{i:04d}")

        pair_s, pair_cpu, pair_all = _median_s(one_pair, repeats)

    def one_image(i: int) -> None:
        render_training_image([2000 + i, 1], 640)

    render_training_image([1999, 1], 640)  # warm-up
    img_s, img_cpu, img_all = _median_s(one_image, max(repeats, 5))
    return {
        "threads": threads,
        "texture_tiles_once_s": tiles_s,
        "pair_scale": pair_scale,
        "pair_main_px": [round(prof.main.width_px * pair_scale), round(prof.main.height_px * pair_scale)],
        "pair_median_s": pair_s, "pair_cpu_median_s": pair_cpu, "pair_all_s": pair_all,
        "train_image_640_median_s": img_s, "train_image_640_cpu_median_s": img_cpu, "train_image_all_s": img_all,
        "targets": {"pair_s": 20.0, "train_image_s": 0.2},
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--pair-scale", type=float, default=1.0)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    print(json.dumps(measure_sim_speed(a.repeats, a.pair_scale, a.threads), indent=1))
