"""Ultralytics YOLO datasets: data.yaml, images/, labels/, letterbox, RAM cache, online augmentation, collate.

data.yaml keys: `path` (dataset root; relative to the YAML's folder), `train`, `val` (each a folder of images,
a .txt list of image paths, or a list of either; relative to `path`), `names` (list or {id: name}), `nc`.
The label of `.../images/<split>/x.jpg` is `.../labels/<split>/x.txt`: one `cls xc yc w h` row per object,
normalised to the image size. A missing label file means an image without objects.

One key of our own, `partial_labels`, maps image folders (relative to `path`) to the classes their labels cover,
by name or id: `{images/train/real: [fruit]}`. Elsewhere in such an image an object of another class may be
present and unlabelled, so training must not call it background there (YoloLoss `labelled`), and validation
drops detections of the uncovered classes there. Ultralytics tools ignore the key and read the labels as usual.

Samples come out letterboxed (gray 114 padding) to a square imgsz, or with `rect` to the imgsz-long,
stride-rounded rectangle of the first image's aspect (`input_shape`: 960 x 736 for 3:4 portrait photos at
960, 23 % fewer pixels than the square), as RGB uint8 CHW tensors; labels as rows
(image index in batch, cls, xc, yc, w, h) normalised to the input's width and height, the layout YoloLoss expects.
"""

from __future__ import annotations

import os
import random
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
import yaml

from applepheno.errors import UserError

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"}
PAD_COLOR = 114


@dataclass
class DataConfig:
    yaml_path: Path
    root: Path
    names: list[str]
    train: list[Path] = field(default_factory=list)  # image files
    val: list[Path] = field(default_factory=list)
    partial: dict[Path, list[int]] = field(default_factory=dict)  # image folder -> class ids its labels cover

    @property
    def nc(self) -> int:
        return len(self.names)


def find_data_yaml(data: str | Path) -> Path:
    """A dataset is named by its folder (holding data.yaml) or by the YAML file itself."""
    p = Path(data)
    if p.is_dir():
        for name in ("data.yaml", "data.yml", "dataset.yaml"):
            if (p / name).is_file():
                return p / name
        raise UserError(f"{p}: no data.yaml in this folder (an Ultralytics YOLO dataset needs one)")
    if p.is_file() and p.suffix in (".yaml", ".yml"):
        return p
    raise UserError(f"{p}: no such dataset folder or data.yaml")


def load_data_config(data: str | Path) -> DataConfig:
    yaml_path = find_data_yaml(data)
    try:
        cfg = yaml.safe_load(yaml_path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise UserError(f"{yaml_path}: not valid YAML ({exc.__class__.__name__})") from exc
    if not isinstance(cfg, dict) or "names" not in cfg:
        raise UserError(f"{yaml_path}: needs a `names` list (and `train`, `val`)")
    names = cfg["names"]
    if isinstance(names, dict):
        names = [names[k] for k in sorted(names, key=int)]
    names = [str(n) for n in names]
    if "nc" in cfg and int(cfg["nc"]) != len(names):
        raise UserError(f"{yaml_path}: nc={cfg['nc']} but {len(names)} names")
    root = Path(cfg.get("path") or yaml_path.parent)
    if not root.is_absolute():
        root = (yaml_path.parent / root).resolve()
    out = DataConfig(yaml_path=yaml_path, root=root, names=names,
                     partial=_partial_labels(cfg.get("partial_labels"), root, names, yaml_path))
    for split in ("train", "val"):
        if split not in cfg or cfg[split] is None:
            raise UserError(f"{yaml_path}: no `{split}` entry")
        files = list_images(cfg[split], root)
        if not files:
            raise UserError(f"{yaml_path}: `{split}` ({cfg[split]}) holds no images under {root}")
        setattr(out, split, files)
    return out


def refuse_held_out(yaml_path: Path) -> None:
    """A set written for testing only (`sim dataset --style heldout`: data.yaml `applepheno: {for_training:
    false}`) must not be trained on; raise a UserError naming it."""
    cfg = yaml.safe_load(Path(yaml_path).read_text()) or {}
    meta = cfg.get("applepheno") if isinstance(cfg.get("applepheno"), dict) else {}
    if cfg.get("for_training") is False or meta.get("for_training") is False:
        style = meta.get("style") or cfg.get("style") or "?"
        raise UserError(f"{yaml_path}: marked for_training: false (style {style}, a test-only set); "
                        "it stays out of training")


def _partial_labels(entry, root: Path, names: list[str], yaml_path: Path) -> dict[Path, list[int]]:
    if not entry:
        return {}
    if not isinstance(entry, dict):
        raise UserError(f"{yaml_path}: `partial_labels` must map image folders to class lists")
    out = {}
    for folder, classes in entry.items():
        ids = []
        for c in classes if isinstance(classes, list) else [classes]:
            if isinstance(c, int) and 0 <= c < len(names):
                ids.append(c)
            elif str(c) in names:
                ids.append(names.index(str(c)))
            else:
                raise UserError(f"{yaml_path}: partial_labels {folder}: unknown class {c!r} (names: {names})")
        p = Path(folder)
        # absolute but not resolved: an image folder of symlinks is named by where the links are
        out[Path(os.path.abspath(p if p.is_absolute() else root / p))] = sorted(set(ids))
    return out


def labelled_classes(files: Sequence[Path], nc: int, partial: dict[Path, list[int]] | None) -> np.ndarray:
    """(n, nc) bool: which classes each image's labels cover (all, unless its folder is in `partial`)."""
    out = np.ones((len(files), nc), bool)
    where = [Path(os.path.abspath(f)) for f in files] if partial else []
    for folder, ids in (partial or {}).items():
        for k, f in enumerate(where):
            if f.is_relative_to(folder):
                out[k] = False
                out[k, ids] = True
    return out


def list_images(entry: str | Sequence[str], root: Path) -> list[Path]:
    entries = [entry] if isinstance(entry, (str, Path)) else list(entry)
    files: list[Path] = []
    for e in entries:
        p = Path(e)
        p = p if p.is_absolute() else root / p
        if p.is_dir():
            files += sorted(f for f in p.rglob("*") if f.suffix.lower() in IMAGE_SUFFIXES)
        elif p.is_file() and p.suffix == ".txt":
            for line in p.read_text().splitlines():
                if line.strip():
                    f = Path(line.strip())
                    files.append(f if f.is_absolute() else (p.parent / f).resolve())
        elif p.exists() is False:
            raise UserError(f"{p}: split folder or list does not exist")
    return files


def label_path(image: Path) -> Path:
    """The last `images` folder in the path becomes `labels`, the suffix `.txt` (the Ultralytics rule)."""
    parts = list(image.parts)
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            break
    return Path(*parts).with_suffix(".txt")


def read_labels(path: Path, nc: int) -> np.ndarray:
    """(n, 5) float32 rows of cls, xc, yc, w, h (normalised)."""
    if not path.is_file():
        return np.zeros((0, 5), np.float32)
    rows = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            vals = [float(v) for v in line.split()]
        except ValueError:
            raise UserError(f"{path}:{k}: not numbers: {line.strip()!r}") from None
        if len(vals) != 5:
            raise UserError(f"{path}:{k}: expected `cls xc yc w h`, got {len(vals)} values")
        if not (0 <= vals[0] < nc and vals[0] == int(vals[0])):
            raise UserError(f"{path}:{k}: class {vals[0]:g} outside 0..{nc - 1}")
        rows.append(vals)
    lab = np.array(rows, np.float32).reshape(-1, 5)
    lab[:, 1:] = lab[:, 1:].clip(0, 1)
    return lab[(lab[:, 3] > 0) & (lab[:, 4] > 0)]


def read_image(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise UserError(f"{path}: cannot read image")
    return img


def input_shape(imgsz: int, rect: bool = False, sample: Path | None = None, stride: int = 32) -> tuple[int, int]:
    """Network input (height, width): imgsz square, or with rect the sample image's aspect, long side imgsz,
    short side rounded up to the stride."""
    if not rect:
        return imgsz, imgsz
    if sample is None:
        raise UserError("rect input needs a sample image for its aspect")
    h, w = read_image(sample).shape[:2]
    short = int(np.ceil(imgsz * min(h, w) / max(h, w) / stride) * stride)
    return (imgsz, short) if h >= w else (short, imgsz)


def letterbox(img: np.ndarray, size: int | tuple[int, int], color: int = PAD_COLOR,
              ) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Resize keeping aspect to fit `size` (an int: square; or (height, width)), pad the rest.

    Returns the image, the scale and the (padx, pady) offset of the resized image.
    """
    out_h, out_w = (size, size) if isinstance(size, int) else (int(size[0]), int(size[1]))
    h, w = img.shape[:2]
    r = min(out_h / h, out_w / w)
    if r != 1:
        new = (max(1, round(w * r)), max(1, round(h * r)))
        img = cv2.resize(img, new, interpolation=cv2.INTER_AREA if r < 1 else cv2.INTER_LINEAR)
    h2, w2 = img.shape[:2]
    padx, pady = (out_w - w2) // 2, (out_h - h2) // 2
    out = np.full((out_h, out_w, 3), color, np.uint8)
    out[pady:pady + h2, padx:padx + w2] = img
    return out, r, (padx, pady)


def resize_keep_aspect(img: np.ndarray, size: int) -> np.ndarray:
    h, w = img.shape[:2]
    r = size / max(h, w)
    new = (max(1, round(w * r)), max(1, round(h * r)))
    return cv2.resize(img, new, interpolation=cv2.INTER_AREA if r < 1 else cv2.INTER_LINEAR)


def augment_hsv(img: np.ndarray, hgain: float, sgain: float, vgain: float, rng: np.random.Generator) -> None:
    """In-place random hue/saturation/value gains through lookup tables (YOLOv5's online colour jitter)."""
    if not (hgain or sgain or vgain):
        return
    r = rng.uniform(-1, 1, 3) * [hgain, sgain, vgain] + 1
    hue, sat, val = cv2.split(cv2.cvtColor(img, cv2.COLOR_BGR2HSV))
    x = np.arange(256, dtype=r.dtype)
    lut_h = ((x * r[0]) % 180).astype(np.uint8)
    lut_s = np.clip(x * r[1], 0, 255).astype(np.uint8)
    lut_v = np.clip(x * r[2], 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(hue, lut_h), cv2.LUT(sat, lut_s), cv2.LUT(val, lut_v)))
    cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR, dst=img)


class YoloDataset(torch.utils.data.Dataset):
    """Images and labels of one split. `hyp` supplies the online augmentation (hsv_h/s/v, fliplr, flipud,
    mosaic); with augment=False (validation) none is applied."""

    def __init__(self, files: list[Path], nc: int, imgsz: int = 640, augment: bool = False,
                 hyp: dict | None = None, cache: bool = True, seed: int = 0, shape: tuple[int, int] | None = None,
                 partial: dict[Path, list[int]] | None = None):
        self.files, self.nc, self.imgsz, self.augment = list(files), nc, imgsz, augment
        self.labelled = labelled_classes(self.files, nc, partial)
        self._index = {str(f): k for k, f in enumerate(self.files)}
        self.shape = (int(shape[0]), int(shape[1])) if shape else (imgsz, imgsz)  # network input (h, w)
        if max(self.shape) != imgsz:
            raise UserError(f"input shape {self.shape}: its long side must be imgsz {imgsz}")
        self.hyp = hyp or {}
        if augment and self.hyp.get("mosaic", 0.0) > 0 and self.shape[0] != self.shape[1]:
            raise UserError("mosaic needs a square input: drop --rect or set mosaic=0")
        if augment and self.hyp.get("mosaic", 0.0) > 0 and not self.labelled.all():
            # a mosaic tile of a partly labelled image would lend its gaps to the other three
            raise UserError("mosaic with partial_labels is not supported: set mosaic=0")
        self.labels = [read_labels(label_path(f), nc) for f in self.files]
        self.seed = seed
        self.epoch = 0
        self.cache: list[np.ndarray] | None = None
        if cache:
            with ThreadPoolExecutor(4) as pool:
                self.cache = list(pool.map(self._load_resized, range(len(self.files))))

    def __len__(self) -> int:
        return len(self.files)

    def labelled_mask(self, paths: Sequence[str]) -> torch.Tensor:
        """(batch, nc) bool for the paths a collated batch carries."""
        return torch.from_numpy(self.labelled[[self._index[p] for p in paths]])

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _load_resized(self, i: int) -> np.ndarray:
        return resize_keep_aspect(read_image(self.files[i]), self.imgsz)

    def load_resized(self, i: int) -> np.ndarray:
        return self.cache[i] if self.cache is not None else self._load_resized(i)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor, str]:
        # seeded per (seed, epoch, index) so a run is reproducible whatever the worker count
        rng = np.random.default_rng((self.seed, self.epoch, i))
        h = self.hyp
        if self.augment and rng.random() < h.get("mosaic", 0.0):
            img, boxes, cls = self._mosaic(i, rng)
        else:
            img, boxes, cls = self._letterboxed(i)
        if self.augment:
            img = img.copy()
            augment_hsv(img, h.get("hsv_h", 0.0), h.get("hsv_s", 0.0), h.get("hsv_v", 0.0), rng)
            sh, sw = self.shape
            if rng.random() < h.get("fliplr", 0.0):
                img = img[:, ::-1]
                boxes[:, [0, 2]] = sw - boxes[:, [2, 0]]
            if rng.random() < h.get("flipud", 0.0):
                img = img[::-1]
                boxes[:, [1, 3]] = sh - boxes[:, [3, 1]]
        labels = torch.zeros((len(cls), 6))
        if len(cls):
            sh, sw = self.shape
            labels[:, 1] = torch.from_numpy(cls)
            xywh = np.concatenate(((boxes[:, :2] + boxes[:, 2:]) / 2, boxes[:, 2:] - boxes[:, :2]), 1)
            xywh /= np.array([sw, sh, sw, sh], np.float32)
            labels[:, 2:] = torch.from_numpy(xywh.astype(np.float32))
        rgb = np.ascontiguousarray(img[:, :, ::-1].transpose(2, 0, 1))
        return torch.from_numpy(rgb), labels, str(self.files[i])

    def _letterboxed(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        img = self.load_resized(i)
        h, w = img.shape[:2]
        out, _, (padx, pady) = letterbox(img, self.shape)
        return out, self._boxes_px(i, w, h, padx, pady), self.labels[i][:, 0].copy()

    def _boxes_px(self, i: int, w: int, h: int, dx: float, dy: float) -> np.ndarray:
        lab = self.labels[i]
        xyxy = np.empty((len(lab), 4), np.float32)
        xyxy[:, 0] = (lab[:, 1] - lab[:, 3] / 2) * w + dx
        xyxy[:, 1] = (lab[:, 2] - lab[:, 4] / 2) * h + dy
        xyxy[:, 2] = (lab[:, 1] + lab[:, 3] / 2) * w + dx
        xyxy[:, 3] = (lab[:, 2] + lab[:, 4] / 2) * h + dy
        return xyxy

    def _mosaic(self, i: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Four images around a random centre of a 2s x 2s canvas, then the canvas shrunk to s x s."""
        s = self.imgsz
        xc, yc = (int(rng.uniform(s * 0.5, s * 1.5)) for _ in range(2))
        canvas = np.full((2 * s, 2 * s, 3), PAD_COLOR, np.uint8)
        all_boxes, all_cls = [], []
        for k, idx in enumerate([i, *rng.integers(0, len(self), 3).tolist()]):
            img = self.load_resized(idx)
            h, w = img.shape[:2]
            if k == 0:  # top left
                x1a, y1a, x2a, y2a = max(xc - w, 0), max(yc - h, 0), xc, yc
                x1b, y1b, x2b, y2b = w - (x2a - x1a), h - (y2a - y1a), w, h
            elif k == 1:  # top right
                x1a, y1a, x2a, y2a = xc, max(yc - h, 0), min(xc + w, 2 * s), yc
                x1b, y1b, x2b, y2b = 0, h - (y2a - y1a), min(w, x2a - x1a), h
            elif k == 2:  # bottom left
                x1a, y1a, x2a, y2a = max(xc - w, 0), yc, xc, min(2 * s, yc + h)
                x1b, y1b, x2b, y2b = w - (x2a - x1a), 0, w, min(y2a - y1a, h)
            else:  # bottom right
                x1a, y1a, x2a, y2a = xc, yc, min(xc + w, 2 * s), min(2 * s, yc + h)
                x1b, y1b, x2b, y2b = 0, 0, min(w, x2a - x1a), min(y2a - y1a, h)
            canvas[y1a:y2a, x1a:x2a] = img[y1b:y2b, x1b:x2b]
            boxes = self._boxes_px(idx, w, h, x1a - x1b, y1a - y1b)
            # keep what is inside this image's visible tile
            boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(x1a, x2a)
            boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(y1a, y2a)
            all_boxes.append(boxes)
            all_cls.append(self.labels[idx][:, 0])
        boxes, cls = np.concatenate(all_boxes) / 2, np.concatenate(all_cls)
        keep = ((boxes[:, 2] - boxes[:, 0]) > 2) & ((boxes[:, 3] - boxes[:, 1]) > 2)
        return cv2.resize(canvas, (s, s), interpolation=cv2.INTER_AREA), boxes[keep], cls[keep].copy()


Sample = tuple[torch.Tensor, torch.Tensor, str]


def collate(batch: list[Sample]) -> tuple[torch.Tensor, torch.Tensor, list[str]]:
    imgs, labels, paths = zip(*batch)
    for k, lab in enumerate(labels):
        lab[:, 0] = k
    return torch.stack(imgs), torch.cat(labels), list(paths)


def seed_worker(worker_id: int) -> None:
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)


def batch_to_float(imgs: torch.Tensor, device: torch.device) -> torch.Tensor:
    return imgs.to(device, non_blocking=True).float() / 255.0

