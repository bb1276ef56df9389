"""The paper's offline augmentation (section 2.2), materialised as a new Ultralytics YOLO dataset.

Each original image gets exactly one copy per operation:
  * brightness: pixel values x U(0.65, 1.2) (the two cameras of a pair see different illumination);
  * rotation: U(-30, 30) degrees about the image centre, same canvas size, black corners; each box becomes
    the box enclosing its 4 rotated corners, clipped to the image (boxes mostly rotated out are dropped);
  * contrast: histogram equalisation of the luma channel (the paper's "histogram normalization").
300 originals thus become 1200 images. Split as the paper: 75 % of the originals (225 of 300) and their
augmented copies train, the other 25 % (75) validate as originals only. The paper trains on *all* 900
augmented images, which would put copies of validation images into training; we keep the 225 copies of
validation images apart in `images/val_aug` (never trained on, usable as a harder validation set) unless
`leak_val_copies=True` asks for the paper's literal split.

    python -m applepheno.train.augment SRC_DATASET OUT_DIR [--seed 0] [--val-fraction 0.25]
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from applepheno.errors import UserError
from applepheno.train.data import label_path, load_data_config, read_image, read_labels

BRIGHTNESS_RANGE = (0.65, 1.2)
ROTATION_RANGE_DEG = (-30.0, 30.0)
MIN_VISIBLE_FRACTION = 0.4  # a rotated box keeps this share of its enclosing box's area inside the image


# ---------------------------------------------------------------------------------------------- operations
def adjust_brightness(img: np.ndarray, factor: float) -> np.ndarray:
    return np.clip(img.astype(np.float32) * factor, 0, 255).round().astype(np.uint8)


def equalize_contrast(img: np.ndarray) -> np.ndarray:
    """Histogram equalisation of Y in YCrCb: spreads the intensities over 0..255, keeps the hues."""
    ycc = cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb)
    ycc[:, :, 0] = cv2.equalizeHist(ycc[:, :, 0])
    return cv2.cvtColor(ycc, cv2.COLOR_YCrCb2BGR)


def rotation_matrix(width_px: int, height_px: int, angle_deg: float) -> np.ndarray:
    """2x3 affine rotating about the image centre; positive angles turn the picture anti-clockwise."""
    return cv2.getRotationMatrix2D((width_px / 2, height_px / 2), angle_deg, 1.0)


def rotate_boxes(boxes_xyxy: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The axis-aligned boxes enclosing the 4 corners of each box after the affine m (unclipped)."""
    x1, y1, x2, y2 = boxes_xyxy.T
    corners = np.stack([np.stack([x1, y1], -1), np.stack([x2, y1], -1),
                        np.stack([x2, y2], -1), np.stack([x1, y2], -1)], 1)  # (n, 4, 2)
    rotated = corners @ m[:, :2].T + m[:, 2]
    return np.concatenate([rotated.min(1), rotated.max(1)], 1)


def rotate_image_and_boxes(img: np.ndarray, boxes_xyxy: np.ndarray, angle_deg: float,
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotated image, clipped enclosing boxes, and the mask of boxes kept."""
    h, w = img.shape[:2]
    m = rotation_matrix(w, h, angle_deg)
    out = cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=(0, 0, 0))
    enclosing = rotate_boxes(boxes_xyxy, m)
    clipped = enclosing.copy()
    clipped[:, [0, 2]] = clipped[:, [0, 2]].clip(0, w)
    clipped[:, [1, 3]] = clipped[:, [1, 3]].clip(0, h)
    visible = _area(clipped) >= MIN_VISIBLE_FRACTION * _area(enclosing)
    keep = visible & ((clipped[:, 2:] - clipped[:, :2]) > 2).all(1)
    return out, clipped, keep


def _area(b: np.ndarray) -> np.ndarray:
    return (b[:, 2] - b[:, 0]).clip(0) * (b[:, 3] - b[:, 1]).clip(0)


def labels_to_xyxy(labels: np.ndarray, w: int, h: int) -> np.ndarray:
    xc, yc, bw, bh = labels[:, 1] * w, labels[:, 2] * h, labels[:, 3] * w, labels[:, 4] * h
    return np.stack([xc - bw / 2, yc - bh / 2, xc + bw / 2, yc + bh / 2], 1)


def xyxy_to_labels(cls: np.ndarray, boxes: np.ndarray, w: int, h: int) -> np.ndarray:
    xc, yc = (boxes[:, 0] + boxes[:, 2]) / 2 / w, (boxes[:, 1] + boxes[:, 3]) / 2 / h
    bw, bh = (boxes[:, 2] - boxes[:, 0]) / w, (boxes[:, 3] - boxes[:, 1]) / h
    return np.stack([cls, xc, yc, bw, bh], 1)


@dataclass
class Augmented:
    op: str
    param: float
    image: np.ndarray
    labels: np.ndarray  # (n, 5) normalised


def paper_augmentations(img: np.ndarray, labels: np.ndarray, rng: np.random.Generator) -> list[Augmented]:
    """The three augmented copies of one original."""
    h, w = img.shape[:2]
    factor = float(rng.uniform(*BRIGHTNESS_RANGE))
    angle = float(rng.uniform(*ROTATION_RANGE_DEG))
    rot_img, boxes, keep = rotate_image_and_boxes(img, labels_to_xyxy(labels, w, h), angle)
    rot_labels = xyxy_to_labels(labels[keep, 0], boxes[keep], w, h)
    return [
        Augmented("bright", factor, adjust_brightness(img, factor), labels.copy()),
        Augmented("rot", angle, rot_img, rot_labels),
        Augmented("contrast", 0.0, equalize_contrast(img), labels.copy()),
    ]


# ---------------------------------------------------------------------------------------------- dataset
def write_labels(path: Path, labels: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{int(r[0])} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f} {r[4]:.6f}\n" for r in labels))


def materialise_paper_dataset(src: str | Path, out: str | Path, seed: int = 0, val_fraction: float = 0.25,
                              leak_val_copies: bool = False, overwrite: bool = False) -> Path:
    """Build the augmented, split dataset in `out` from the originals of `src` (all its splits pooled).

    Returns the new data.yaml. Writes `manifest.csv` (file, split, source, op, parameter) beside it.
    """
    cfg = load_data_config(src)
    out = Path(out).resolve()
    if (out / "data.yaml").exists() and not overwrite:
        raise UserError(f"{out}: already holds a dataset (pass overwrite=True / --overwrite)")
    originals = sorted(dict.fromkeys(cfg.train + cfg.val))
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(originals))
    n_val = int(round(len(originals) * val_fraction))
    val_set = {originals[i] for i in order[:n_val]}
    if out.exists() and overwrite:
        for sub in ("images", "labels"):
            shutil.rmtree(out / sub, ignore_errors=True)
    stems: set[str] = set()
    manifest = []
    for k, src_img in enumerate(originals):
        stem = src_img.stem if src_img.stem not in stems else f"{src_img.stem}_{k}"
        stems.add(stem)
        is_val = src_img in val_set
        img = read_image(src_img)
        labels = read_labels(label_path(src_img), cfg.nc)
        split = "val" if is_val else "train"
        dst = out / "images" / split / f"{stem}{src_img.suffix.lower()}"
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src_img, dst)
        write_labels(label_path(dst), labels)
        manifest.append((dst.relative_to(out), split, src_img, "original", ""))
        aug_split = "train" if (not is_val or leak_val_copies) else "val_aug"
        for a in paper_augmentations(img, labels, np.random.default_rng((seed, k))):
            dst = out / "images" / aug_split / f"{stem}_{a.op}{src_img.suffix.lower()}"
            dst.parent.mkdir(parents=True, exist_ok=True)
            params = [cv2.IMWRITE_JPEG_QUALITY, 95] if dst.suffix in (".jpg", ".jpeg") else []
            if not cv2.imwrite(str(dst), a.image, params):
                raise UserError(f"{dst}: cannot write image")
            write_labels(label_path(dst), a.labels)
            manifest.append((dst.relative_to(out), aug_split, src_img, a.op, f"{a.param:.4f}"))
    with open(out / "manifest.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["file", "split", "source", "op", "param"])
        w.writerows(manifest)
    data = {"path": str(out), "train": "images/train", "val": "images/val", "names": cfg.names, "nc": cfg.nc}
    if (out / "images" / "val_aug").exists():
        data["val_aug"] = "images/val_aug"
    (out / "data.yaml").write_text(
        f"# paper augmentation of {cfg.yaml_path} (seed {seed}, val fraction {val_fraction}, "
        f"val copies {'in train (paper literal)' if leak_val_copies else 'held out in val_aug'})\n"
        + yaml.safe_dump(data, sort_keys=False))
    counts = {s: sum(1 for m in manifest if m[1] == s) for s in ("train", "val", "val_aug")}
    print(f"paper augmentation: {len(originals)} originals -> {len(manifest)} images "
          f"(train {counts['train']}, val {counts['val']}, val_aug {counts['val_aug']}) in {out}")
    return out / "data.yaml"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m applepheno.train.augment",
                                description=__doc__.splitlines()[0])
    p.add_argument("src", help="original dataset folder (with data.yaml) or data.yaml")
    p.add_argument("out", help="folder for the augmented dataset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-fraction", type=float, default=0.25)
    p.add_argument("--leak-val-copies", action="store_true",
                   help="put augmented copies of validation images into train, as the paper literally did")
    p.add_argument("--overwrite", action="store_true")
    a = p.parse_args(argv)
    try:
        materialise_paper_dataset(a.src, a.out, a.seed, a.val_fraction, a.leak_val_copies, a.overwrite)
    except UserError as exc:
        print(f"augment: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
