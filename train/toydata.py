"""Tiny synthetic detection datasets (coloured shapes on noise) for tests and smoke runs of the loop."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

TOY_NAMES = ["fruit", "graft", "trunk", "whole_tree"]
# per class: BGR colour, shape, (min, max) size as a fraction of the image side, aspect h/w
TOY_CLASSES = [
    ((40, 40, 220), "ellipse", (0.12, 0.22), 1.0),
    ((40, 220, 230), "rect", (0.10, 0.16), 0.5),
    ((30, 70, 120), "rect", (0.10, 0.14), 2.5),
    ((60, 180, 60), "ellipse", (0.30, 0.40), 1.3),
]


def draw_toy_image(rng: np.random.Generator, size_px: int, n_objects: int, nc: int = 4,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """An image and its (n, 5) normalised labels; objects do not overlap much (placed on a coarse grid)."""
    img = rng.integers(70, 150, (size_px, size_px, 3), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (5, 5), 0)
    labels = []
    cells = rng.permutation(9)[:n_objects]
    for cell in cells:
        c = int(rng.integers(0, nc))
        colour, shape, (lo, hi), aspect = TOY_CLASSES[c]
        w = rng.uniform(lo, hi) * size_px
        h = min(w * aspect, size_px / 3.2)
        cx = (cell % 3 + 0.5) * size_px / 3 + rng.uniform(-0.05, 0.05) * size_px
        cy = (cell // 3 + 0.5) * size_px / 3 + rng.uniform(-0.05, 0.05) * size_px
        x1, y1, x2, y2 = cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2
        if shape == "ellipse":
            cv2.ellipse(img, (round(cx), round(cy)), (round(w / 2), round(h / 2)), 0, 0, 360, colour, -1)
        else:
            cv2.rectangle(img, (round(x1), round(y1)), (round(x2), round(y2)), colour, -1)
        labels.append([c, cx / size_px, cy / size_px, w / size_px, h / size_px])
    return img, np.array(labels, np.float32).reshape(-1, 5)


def make_toy_dataset(out: str | Path, n_train: int = 8, n_val: int = 4, size_px: int = 128, seed: int = 0,
                     nc: int = 4, objects: tuple[int, int] = (1, 4), same_val: bool = False) -> Path:
    """Write an Ultralytics-format dataset; returns its data.yaml. same_val: val = the train images."""
    out = Path(out)
    rng = np.random.default_rng(seed)
    for split, n in (("train", n_train), ("val", 0 if same_val else n_val)):
        (out / "images" / split).mkdir(parents=True, exist_ok=True)
        (out / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            img, lab = draw_toy_image(rng, size_px, int(rng.integers(objects[0], objects[1] + 1)), nc)
            cv2.imwrite(str(out / "images" / split / f"{split}{i:03d}.png"), img)
            (out / "labels" / split / f"{split}{i:03d}.txt").write_text(
                "".join(f"{int(r[0])} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f} {r[4]:.6f}\n" for r in lab))
    data = {"path": str(out.resolve()), "train": "images/train", "val": "images/train" if same_val else "images/val",
            "names": TOY_NAMES[:nc], "nc": nc}
    (out / "data.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return out / "data.yaml"
