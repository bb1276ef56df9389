"""Labelled training images in the Ultralytics YOLO format, from the same renderer as the pairs.

Each image is one scene through the main camera of a random phone profile, rendered at the scale that
makes its long side `imgsz` (portrait 3:4 kept, so no letterbox is baked in). The originals are split
train/val with a fixed permutation drawn from the seed (the paper: 225 / 75 of 300); offline
augmentation belongs to training.

With `style="random"` every image draws its own look from its own seed (sim/randomise.py) and the draw is
written to meta/<split>/<stem>.json beside images/ and labels/ (Ultralytics reads neither meta/ nor any
.json; a .json under labels/ would sit where it looks for .txt).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from applepheno.device.capture.profiles import list_profiles, load_profile
from applepheno.sim import sensor
from applepheno.sim.cameras import make_cameras
from applepheno.sim.pairs import atomic_write, vfov_half_deg
from applepheno.sim.randomise import RANDOM, STYLE_STREAM, draw_style, style_rng
from applepheno.sim.render import render
from applepheno.sim.scene import Knobs, make_scene, style_knobs
from applepheno.sim.styles import DEFAULT, HELDOUT_SEEDS, Style, get_style
from applepheno.sim.truth import (
    CLASS_NAMES,
    MIN_FRUIT_BOX_FRACTION,
    MIN_FRUIT_VISIBLE,
    Label,
    fruit_truth,
    labels_for,
)

VAL_FRACTION = 0.25
TRAINING_STYLES = ("default", RANDOM)  # the held-out look never trains or tunes anything


@dataclass
class TrainingImage:
    rgb: np.ndarray
    labels: list[Label]
    phone: str
    seed: list[int]
    style: Style = DEFAULT  # the look it was drawn in (for the random look: this image's own draw)
    knobs: Knobs | None = None
    sunny: bool = False
    cultivar: str = ""


def image_style(style: str | Style, seed: list[int]) -> Style:
    """The look of the image with this seed: the random look draws one from the seed, a fixed look is itself."""
    if isinstance(style, str) and style == RANDOM:
        return draw_style(style_rng(seed))
    return get_style(style)


def render_training_image(seed: list[int], imgsz: int = 640, knobs: Knobs | None = None,
                          style: str | Style = DEFAULT) -> TrainingImage:
    style = image_style(style, seed)
    rng = np.random.default_rng(seed)
    phones = list_profiles()
    prof = load_profile(phones[int(rng.integers(len(phones)))])
    knobs = knobs or style_knobs(style)
    vfov = vfov_half_deg(prof.main)
    if style.focal_scale != 1.0:
        # A longer or shorter main lens: the photographer aims (and steps back) for the field it has.
        vfov = math.degrees(math.atan(math.tan(math.radians(vfov)) / style.focal_scale))
    scene = make_scene(rng, knobs, seed=seed, vfov_half_deg=vfov, wide=False, style=style)
    scale = imgsz / max(prof.main.width_px, prof.main.height_px)
    main, _ = make_cameras(prof, scene.rig, scale)
    if style.focal_scale != 1.0:
        main = replace(main, focal_px=main.focal_px * style.focal_scale)
    frame = render(scene, main)
    rgb = sensor.add_noise(sensor.lens_blur(frame.rgb, knobs.lens_blur_px), scene.rig.noise_sigma,
                           scene.rig.noise_seed)
    fruits = fruit_truth(scene, main, frame, None)
    return TrainingImage(rgb, labels_for(scene, main, frame, fruits), prof.name, list(seed), style, knobs,
                         scene.light.sunny, scene.cultivar)


def style_record(img: TrainingImage, image: str, labels: str) -> dict:
    """What meta/<split>/<stem>.json says of one random-look image: its seed, its look and its knobs."""
    return {
        "format": "applepheno-sim-style-draw/1",
        "image": image, "labels": labels,
        "seed": img.seed, "style_seed": [*img.seed, STYLE_STREAM],  # draw_style(style_rng(seed)) again
        "phone": img.phone, "sunny": img.sunny, "cultivar": img.cultivar,
        "style": img.style.as_dict(),
        "knobs": asdict(img.knobs) if img.knobs is not None else None,
    }


def yolo_lines(labels: list[Label], width_px: int, height_px: int) -> str:
    rows = []
    for lb in labels:
        x1, y1, x2, y2 = lb.box
        rows.append(f"{lb.cls} {(x1 + x2) / 2 / width_px:.6f} {(y1 + y2) / 2 / height_px:.6f} "
                    f"{(x2 - x1) / width_px:.6f} {(y2 - y1) / height_px:.6f}")
    return "\n".join(rows) + ("\n" if rows else "")


def split_of(n_images: int, seed: int) -> list[str]:
    """'train' or 'val' per image index, a fixed permutation of the seed."""
    n_val = int(round(n_images * VAL_FRACTION))
    order = np.random.default_rng([int(seed), 0x5EED]).permutation(n_images)
    val = set(int(i) for i in order[:n_val])
    return ["val" if i in val else "train" for i in range(n_images)]


def _job(args: tuple[int, int, int, str, str, int, str]) -> tuple[int, int]:
    seed, index, imgsz, split, out, quality, style = args
    img = render_training_image([seed, index], imgsz, style=style)
    if style == RANDOM:
        quality = img.knobs.jpeg_quality  # drawn with the look
    name = f"sim_{seed}_{index:05d}"
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(img.rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    root = Path(out)
    h, w = img.rgb.shape[:2]
    atomic_write(root / "images" / split / f"{name}.jpg", jpg.tobytes())
    atomic_write(root / "labels" / split / f"{name}.txt", yolo_lines(img.labels, w, h).encode())
    if style == RANDOM:
        rec = style_record(img, f"images/{split}/{name}.jpg", f"labels/{split}/{name}.txt")
        atomic_write(root / "meta" / split / f"{name}.json", (json.dumps(rec, indent=1) + "\n").encode())
    return index, len(img.labels)


def write_dataset(out: Path, n_images: int, seed: int, imgsz: int = 640, workers: int = 1,
                  progress: bool = True, style: str | Style = DEFAULT) -> Path:
    """A labelled set in `style`. The held-out look's sets are for testing a detector only: data.yaml says so.

    `style="random"`: a look per image drawn from the image's seed, recorded in meta/<split>/<stem>.json.
    """
    random_look = isinstance(style, str) and style == RANDOM
    style = DEFAULT if random_look else get_style(style)
    name = RANDOM if random_look else style.name
    if seed in HELDOUT_SEEDS:
        from applepheno.errors import UserError

        raise UserError(f"--seed {seed}: seeds {HELDOUT_SEEDS.start}-{HELDOUT_SEEDS.stop - 1} are reserved for "
                        "held-out test pairs and never render a dataset (docs/sim_styles.md)")
    splits = split_of(n_images, seed)
    for sub in ("images", "labels", *(("meta",) if random_look else ())):
        for split in ("train", "val"):
            (out / sub / split).mkdir(parents=True, exist_ok=True)
    quality = Knobs().jpeg_quality
    jobs = [(seed, i + 1, imgsz, splits[i], str(out), quality, name) for i in range(n_images)]
    bar = tqdm(total=n_images, desc="sim dataset", unit="img", disable=not progress)
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            for _ in pool.imap_unordered(_job, jobs):
                bar.update()
    else:
        for job in jobs:
            _job(job)
            bar.update()
    bar.close()
    data = {
        "path": str(out.resolve()),
        "train": "images/train",
        "val": "images/val",
        "nc": len(CLASS_NAMES),
        "names": list(CLASS_NAMES),
        # Not read by Ultralytics; records how the set was made.
        "applepheno": {
            "generator": "applepheno sim dataset",
            "seed": seed, "images": n_images, "imgsz": imgsz,
            "style": name,
            # The held-out look is the project's out-of-distribution test: never train or tune on it.
            "for_training": name in TRAINING_STYLES,
            "split": {"train": splits.count("train"), "val": splits.count("val"),
                      "rule": "fixed permutation of the seed, 25 % val (paper: 225/75 of 300)"},
            "originals_only": True,
            "min_fruit_visible_fraction": MIN_FRUIT_VISIBLE,
            "min_fruit_box_fraction_of_long_side": MIN_FRUIT_BOX_FRACTION,
            "labels": "fruit: visible part; graft; trunk: stack of ~2:1 boxes from graft to first branches; "
                      "whole_tree: root to top, crown included",
        },
    }
    if random_look:
        # Only the random look gets the key: the default look's data.yaml keeps its bytes.
        data["applepheno"]["style_draws"] = "meta/<split>/<stem>.json: each image's own look (sim/randomise.py)"
    atomic_write(out / "data.yaml", yaml.safe_dump(data, sort_keys=False).encode())
    return out / "data.yaml"
