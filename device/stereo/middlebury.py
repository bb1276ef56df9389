"""Reading Middlebury-style rectified stereo sets: PFM disparity maps and calib.txt.

Used to check matching on real photographs (tests, bench); the runtime itself never needs them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from applepheno.errors import UserError


def read_pfm(path: str | Path) -> np.ndarray:
    """A PFM image as float32, rows top to bottom (the file stores them bottom to top).

    The sign of the scale line gives the byte order: negative is little-endian.
    """
    path = Path(path)
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind not in (b"Pf", b"PF"):
            raise UserError(f"{path}: not a PFM file (header {kind[:8]!r})")
        dims = f.readline().split()
        scale_line = f.readline().strip()
        try:
            width, height = int(dims[0]), int(dims[1])
            scale = float(scale_line)
        except (IndexError, ValueError) as e:
            raise UserError(f"{path}: malformed PFM header") from e
        channels = 3 if kind == b"PF" else 1
        dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
        data = np.frombuffer(f.read(), dtype=dtype)
    if data.size != width * height * channels:
        raise UserError(f"{path}: PFM has {data.size} values, header says {width}x{height}x{channels}")
    img = data.reshape(height, width, channels) if channels == 3 else data.reshape(height, width)
    return np.ascontiguousarray(img[::-1]).astype(np.float32)


def read_calib(path: str | Path) -> dict[str, object]:
    """Middlebury calib.txt: `cam0`/`cam1` as 3x3 arrays, every other key as a float.

    The files are loose about whitespace and line breaks, so they are parsed as `key=value` tokens.
    """
    path = Path(path)
    text = Path(path).read_text()
    out: dict[str, object] = {}
    for key, value in re.findall(r"(\w+)\s*=\s*(\[[^\]]*\]|[-+0-9.eE]+)", text):
        if value.startswith("["):
            rows = [r.split() for r in value.strip("[]").split(";")]
            out[key] = np.array(rows, dtype=float)
        else:
            out[key] = float(value)
    if "cam0" not in out or "cam1" not in out:
        raise UserError(f"{path}: no cam0/cam1 matrices")
    return out


@dataclass(frozen=True)
class StereoScene:
    """One rectified pair: im0 left, im1 right; x_right = x_left - disparity."""

    name: str
    im0: np.ndarray  # BGR uint8
    im1: np.ndarray
    disp0: np.ndarray  # float32 px, inf where unknown
    nonoccluded: np.ndarray  # bool, im0 pixels visible in im1
    calib: dict[str, object]

    @property
    def focal_px(self) -> float:
        return float(self.calib["cam0"][0, 0])

    @property
    def baseline_mm(self) -> float:
        return float(self.calib["baseline"])

    @property
    def ndisp(self) -> int:
        return int(self.calib.get("ndisp", 0))


def load_middlebury(folder: str | Path) -> StereoScene:
    folder = Path(folder)
    im0 = cv2.imread(str(folder / "im0.png"), cv2.IMREAD_COLOR)
    im1 = cv2.imread(str(folder / "im1.png"), cv2.IMREAD_COLOR)
    if im0 is None or im1 is None:
        raise UserError(f"{folder}: cannot read im0.png / im1.png")
    disp = read_pfm(folder / "disp0GT.pfm")
    mask_path = folder / "mask0nocc.png"
    mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
    nonocc = (mask == 255) if mask is not None else np.ones(disp.shape, bool)
    nonocc &= np.isfinite(disp)
    return StereoScene(folder.name, im0, im1, disp, nonocc, read_calib(folder / "calib.txt"))
