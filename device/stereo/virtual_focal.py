"""Virtual focal (paper section 2.4): make the main / ultra-wide pair a standard stereo pair.

Both images end up seen by one virtual pinhole camera (one pixel focal, one principal point, one size),
so a point's disparity along the baseline gives its depth by Eq. 1.

- paper mode: the ultra-wide image is scaled by VFSF and cropped about the principal points to the main
  image's resolution; the main image stays as it is. A 64 MP main image means a 64 MP ultra-wide copy.
- fast mode: the same geometry at a working pixel focal. Both images are brought to it, the main one
  usually from a reduced JPEG decode, so no full-size upscaled copy is ever made.

Rotation of the ultra-wide module and its lens distortion (when known, see calibration) are folded into
the same single resampling, so the ultra-wide pixels are interpolated once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from applepheno.device.geometry import Intrinsics


@dataclass(frozen=True)
class VirtualCamera:
    """The shared camera of a virtual-focal pair, and how it maps back to the original photos."""

    intrinsics: Intrinsics
    baseline_mm: tuple[float, float, float]  # ultra-wide optical centre in the main camera frame
    main_scale: float  # virtual px per main-photo px
    ultrawide_scale: float  # virtual px per ultra-wide-photo px (before any rotation)
    mode: str
    main_intrinsics: Intrinsics | None = field(repr=False, default=None)  # full-resolution main photo

    @property
    def focal_px(self) -> float:
        return self.intrinsics.focal_px

    @property
    def baseline_length_mm(self) -> float:
        return math.sqrt(sum(b * b for b in self.baseline_mm))

    @property
    def baseline_dir(self) -> tuple[float, float]:
        """Unit direction of the baseline in the image: a point's ultra-wide image lies at p - d * dir."""
        bx, by, _ = self.baseline_mm
        n = math.hypot(bx, by)
        return (bx / n, by / n)

    def to_main_px(self, xy: np.ndarray) -> np.ndarray:
        """Virtual-image pixels -> full-resolution main-photo pixels (pixel-centre convention)."""
        return (np.asarray(xy, dtype=float) + 0.5) / self.main_scale - 0.5

    def from_main_px(self, xy: np.ndarray) -> np.ndarray:
        return (np.asarray(xy, dtype=float) + 0.5) * self.main_scale - 0.5


@dataclass(frozen=True)
class VirtualPair:
    main: np.ndarray
    ultrawide: np.ndarray
    camera: VirtualCamera


def _ultrawide_to_virtual_affine(uw: Intrinsics, virt: Intrinsics) -> np.ndarray:
    """2x3 affine taking ultra-wide pixels to virtual pixels: scale about the principal points."""
    s = virt.focal_px / uw.focal_px
    return np.array([[s, 0.0, virt.cx_px - s * uw.cx_px], [0.0, s, virt.cy_px - s * uw.cy_px]])


def warp_ultrawide(uw_img: np.ndarray, uw: Intrinsics, virt: Intrinsics,
                   rotation: np.ndarray | None = None, distortion: tuple[float, ...] | None = None,
                   interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Resample the ultra-wide photo into the virtual camera in one pass.

    `rotation` takes ultra-wide camera coordinates into main camera coordinates (R_main_from_uw); with
    it the ultra-wide module's misalignment is undone before matching.
    """
    size = (virt.width_px, virt.height_px)
    if rotation is None and not (distortion and any(distortion)):
        s = virt.focal_px / uw.focal_px
        interp = cv2.INTER_AREA if s < 1 and interpolation == cv2.INTER_LINEAR else interpolation
        return cv2.warpAffine(uw_img, _ultrawide_to_virtual_affine(uw, virt), size, flags=interp,
                              borderMode=cv2.BORDER_CONSTANT)
    k_uw = uw.matrix()
    k_v = virt.matrix()
    r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    dist = np.asarray(distortion if distortion else [0.0] * 5, dtype=float)
    # initUndistortRectifyMap's R maps the source camera's frame into the rectified frame.
    map1, map2 = cv2.initUndistortRectifyMap(k_uw, dist, r, k_v, size, cv2.CV_16SC2)
    return cv2.remap(uw_img, map1, map2, interpolation, borderMode=cv2.BORDER_CONSTANT)


def virtual_focal_paper(main_img: np.ndarray, main: Intrinsics, uw_img: np.ndarray, uw: Intrinsics,
                        baseline_mm: tuple[float, float, float], rotation: np.ndarray | None = None,
                        distortion: tuple[float, ...] | None = None) -> VirtualPair:
    """Paper mode: ultra-wide scaled by VFSF = PixF_m / PixF_uw, cropped to the main image."""
    virt = main
    out = warp_ultrawide(uw_img, uw, virt, rotation, distortion)
    cam = VirtualCamera(virt, tuple(baseline_mm), 1.0, virt.focal_px / uw.focal_px, "paper", main)
    return VirtualPair(main_img, out, cam)


def choose_jpeg_reduction(native_width_px: int, target_width_px: float) -> int:
    """Largest libjpeg DCT reduction (1, 2, 4, 8) that still decodes at least target_width_px wide."""
    for r in (8, 4, 2):
        if native_width_px / r >= target_width_px:
            return r
    return 1


def working_focal_px(main: Intrinsics, uw: Intrinsics, upsample: float = 2.0) -> float:
    """Default working focal: the ultra-wide's own sampling times `upsample`, never above the main's.

    Upsampling the ultra-wide a little (not to the main's 4-5x) keeps sub-pixel matching well conditioned
    while the images stay a few megapixels.
    """
    return min(main.focal_px, uw.focal_px * upsample)


def virtual_intrinsics(main_decoded: Intrinsics, focal_px: float) -> Intrinsics:
    """The virtual camera that `virtual_focal_fast` makes from a main image with these intrinsics: its size is
    cv2.resize's for the factor, each side times the factor rounded to the nearest integer (cvRound)."""
    s_main = focal_px / main_decoded.focal_px
    virt = main_decoded.scaled(s_main)
    if abs(s_main - 1.0) < 1e-9:
        return replace(virt, width_px=main_decoded.width_px, height_px=main_decoded.height_px)
    return replace(virt, width_px=int(np.rint(main_decoded.width_px * s_main)),
                   height_px=int(np.rint(main_decoded.height_px * s_main)))


def virtual_focal_fast(main_img: np.ndarray, main_decoded: Intrinsics, uw_img: np.ndarray, uw: Intrinsics,
                       baseline_mm: tuple[float, float, float], focal_px: float,
                       main_native: Intrinsics | None = None, rotation: np.ndarray | None = None,
                       distortion: tuple[float, ...] | None = None,
                       uw_virtual: np.ndarray | None = None) -> VirtualPair:
    """Fast mode: both photos brought to the common pixel focal `focal_px`.

    `main_img` may be a reduced decode; `main_decoded` are the intrinsics of that decoded image and
    `main_native` those of the full-resolution photo (for mapping results back). `uw_virtual`: the
    ultra-wide already warped into `virtual_intrinsics(main_decoded, focal_px)` with this rotation and
    distortion (the pipeline does it while the main photo decodes); used when its size matches.
    """
    main_native = main_native or main_decoded
    s_main = focal_px / main_decoded.focal_px
    virt = virtual_intrinsics(main_decoded, focal_px)
    if abs(s_main - 1.0) < 1e-9:
        main_v = main_img
    else:
        interp = cv2.INTER_AREA if s_main < 1 else cv2.INTER_LINEAR
        # Given fx/fy (no dsize) cv2.resize maps with exactly s_main; with a rounded dsize it would use
        # dsize / size instead, shifting points by up to half a pixel from what `virt` says.
        main_v = cv2.resize(main_img, None, fx=s_main, fy=s_main, interpolation=interp)
        virt = replace(virt, width_px=main_v.shape[1], height_px=main_v.shape[0])
    if uw_virtual is not None and uw_virtual.shape[:2] == main_v.shape[:2]:
        uw_v = uw_virtual
    else:
        uw_v = warp_ultrawide(uw_img, uw, virt, rotation, distortion)
    cam = VirtualCamera(virt, tuple(baseline_mm), focal_px / main_native.focal_px, focal_px / uw.focal_px,
                        "fast", main_native)
    return VirtualPair(main_v, uw_v, cam)
