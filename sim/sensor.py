"""What the phone's camera pipeline adds to a rendered view: lens distortion, exposure, colour, noise.

The ultra-wide lens distortion follows camera2's model (Android LENS_DISTORTION, upright frame): an
upright distorted pixel with normalised coordinates xd sees the scene ray android_undistort_points(xd).
So the distorted photo is made by rendering an ideal pinhole view on a padded canvas and sampling it
at those corrected coordinates.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from applepheno.device.capture.camera2 import android_undistort_points
from applepheno.sim.cameras import ViewCamera
from applepheno.sim.scene import Rig


def has_distortion(kappa: tuple[float, ...]) -> bool:
    return any(abs(k) > 0 for k in kappa)


def distortion_padding(cam: ViewCamera, kappa: tuple[float, ...]) -> tuple[int, int]:
    """Pixels the ideal canvas needs beyond the photo so every distorted pixel's ray lands on it."""
    w, h = cam.width_px, cam.height_px
    xs = np.concatenate([np.linspace(0, w - 1, 64), np.zeros(64), np.full(64, w - 1.0), np.linspace(0, w - 1, 64)])
    ys = np.concatenate([np.zeros(64), np.linspace(0, h - 1, 64), np.linspace(0, h - 1, 64), np.full(64, h - 1.0)])
    xd = np.stack([(xs - cam.cx_px) / cam.focal_px, (ys - cam.cy_px) / cam.focal_px], axis=-1)
    xu = android_undistort_points(xd, kappa) * cam.focal_px
    pad_x = max(0.0, float(np.max(-(xu[:, 0] + cam.cx_px))), float(np.max(xu[:, 0] + cam.cx_px - (w - 1))))
    pad_y = max(0.0, float(np.max(-(xu[:, 1] + cam.cy_px))), float(np.max(xu[:, 1] + cam.cy_px - (h - 1))))
    return int(math.ceil(pad_x)) + 2, int(math.ceil(pad_y)) + 2


def distort(ideal_rgb: np.ndarray, cam: ViewCamera, pad: tuple[int, int], kappa: tuple[float, ...],
            rows_per_block: int = 1024) -> np.ndarray:
    """The distorted photo (cam's size) from the ideal render on the padded canvas."""
    w, h = cam.width_px, cam.height_px
    out = np.empty((h, w, 3), np.uint8)
    xn = ((np.arange(w) - cam.cx_px) / cam.focal_px).astype(np.float32)[None, :]
    k1, k2, k3, p1, p2 = (list(kappa) + [0.0] * 5)[:5]
    for y0 in range(0, h, rows_per_block):
        y1 = min(h, y0 + rows_per_block)
        yn = ((np.arange(y0, y1) - cam.cy_px) / cam.focal_px).astype(np.float32)[:, None]
        # android_undistort_points written out in float32 for whole blocks (the same polynomial).
        r2 = xn * xn + yn * yn
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xc = xn * radial + p1 * (2 * xn * yn) + p2 * (r2 + 2 * xn * xn)
        yc = yn * radial + p2 * (2 * xn * yn) + p1 * (r2 + 2 * yn * yn)
        mx = (xc * cam.focal_px + (cam.cx_px + pad[0])).astype(np.float32)
        my = (yc * cam.focal_px + (cam.cy_px + pad[1])).astype(np.float32)
        out[y0:y1] = cv2.remap(ideal_rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out


def ultrawide_tone(rgb: np.ndarray, rig: Rig, vignetting: float) -> np.ndarray:
    """The ultra-wide's darker exposure, colour cast and corner fall-off (Fig. 5), in place where possible."""
    h, w = rgb.shape[:2]
    gains = np.array(rig.uw_color_gain, np.float32) * np.float32(rig.uw_gain)
    if vignetting > 0:
        # Separable approximation of a radial fall-off: cheap at 8 MP and smooth enough to be unseen.
        gx = 1.0 - vignetting * ((np.arange(w, dtype=np.float32) - (w - 1) / 2) / (w / 2)) ** 2 * 0.5
        gy = 1.0 - vignetting * ((np.arange(h, dtype=np.float32) - (h - 1) / 2) / (h / 2)) ** 2 * 0.5
        fall = (gy[:, None] * gx[None, :]).astype(np.float32)
        out = np.empty_like(rgb)
        for k in range(3):
            out[..., k] = cv2.multiply(rgb[..., k], fall, scale=float(gains[k]), dtype=cv2.CV_8U)
        return out
    return cv2.transform(rgb, np.diag(gains).astype(np.float32))


def lens_blur(rgb: np.ndarray, sigma_px: float) -> np.ndarray:
    """The optics' and demosaicing's softness: no real photo has the renderer's hard pixel edges."""
    if sigma_px <= 0:
        return rgb
    k = max(3, 2 * int(math.ceil(2.5 * sigma_px)) + 1)
    return cv2.GaussianBlur(rgb, (k, k), sigma_px, borderType=cv2.BORDER_REPLICATE)


def add_noise(rgb: np.ndarray, sigma: float, seed: int, tile_px: int = 1031) -> np.ndarray:
    """Gaussian sensor noise (8-bit DN) from the scene's seed.

    A noise tile of tile_px x tile_px (a prime, so its repeats line up with nothing) is drawn once and
    laid over the image with a random offset: statistically white at any patch size matching uses, and
    ten times cheaper than drawing 200 million normals for a 64 MP photo.
    """
    if sigma <= 0:
        return rgb
    rng = np.random.default_rng(int(seed))
    h, w = rgb.shape[:2]
    if h * w <= tile_px * tile_px:
        # Small photos: draw the noise for every pixel directly.
        noise = np.rint(rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(sigma)).astype(np.int16)
        return cv2.add(rgb, noise, dtype=cv2.CV_8U)
    tile = np.rint(rng.standard_normal((tile_px, tile_px, 3), dtype=np.float32) * np.float32(sigma)).astype(np.int16)
    ox, oy = (int(v) for v in rng.integers(0, tile_px, 2))
    reps_x = -(-(w + ox) // tile_px)
    band = np.tile(tile, (1, reps_x, 1))[:, ox:ox + w]
    out = np.empty_like(rgb)
    for y0 in range(0, h, tile_px):
        y1 = min(h, y0 + tile_px)
        rows = np.roll(band, -oy, axis=0)[: y1 - y0] if y0 == 0 else band[: y1 - y0]
        out[y0:y1] = cv2.add(rgb[y0:y1], rows, dtype=cv2.CV_8U)
    return out
