"""How the phone was held: the turn from its portrait frame to the upright photo, and geometry moved across it.

Profiles and capture.json describe the cameras in the phone's portrait frame: x right, y down with the phone
upright in portrait, the ultra-wide below the main camera (baseline +y). A photo taken in landscape is shown
upright after its EXIF Orientation, and in that upright image the baseline runs along x: to the right when
the phone's top was turned to the left, to the left when it was turned to the right. Everything geometric
(intrinsics, baseline, module rotation, lens distortion, gravity) is re-expressed in the upright photo's
axes once, here, so the rest of the pipeline never needs to know how the phone was held. The detector then
sees upright trees however the phone was held.

What the stored pixels are decides the turn, together with the tag:
- stored landscape (wider than tall): the sensor array of a phone whose portrait photo is tagged 6 (rotate
  90 degrees clockwise), which is how Android's rear cameras (SENSOR_ORIENTATION 90) store every photo;
- stored portrait: the portrait frame itself (an app turned the pixels and kept the tag consistent).
An app that resized a landscape photo and wrote Orientation 1 loses which way the phone was turned; the
sensor-array reading then assumes the phone's top was to the left, and the notes say so.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from applepheno.device.capture.images import apply_orientation
from applepheno.device.capture.profiles import CameraSpec
from applepheno.device.geometry import Intrinsics
from applepheno.errors import UserError

PORTRAIT_SENSOR_TAG = 6  # Android's rear cameras: a portrait photo of the landscape array is tagged 6


@dataclass(frozen=True)
class Turn:
    """p_upright = A p_portrait for directions in the image plane (centred pixel coordinates)."""

    matrix: tuple[tuple[int, int], tuple[int, int]]
    orientation: int | None  # the EXIF tag it was read from
    name: str  # "portrait", "landscape, top left", "landscape, top right", "portrait, upside down"

    @property
    def a2(self) -> np.ndarray:
        return np.array(self.matrix, dtype=float)

    @property
    def a3(self) -> np.ndarray:
        a = np.eye(3)
        a[:2, :2] = self.a2
        return a

    @property
    def identity(self) -> bool:
        return self.matrix == ((1, 0), (0, 1))

    @property
    def swaps_axes(self) -> bool:
        return self.matrix[0][0] == 0

    def size(self, width_px: int, height_px: int) -> tuple[int, int]:
        return (height_px, width_px) if self.swaps_axes else (width_px, height_px)

    def vector(self, v: tuple[float, ...] | np.ndarray) -> np.ndarray:
        """A 3-vector of the portrait camera frame (baseline, gravity) in the upright camera frame."""
        return self.a3 @ np.asarray(v, dtype=float)

    def rotation(self, r: np.ndarray) -> np.ndarray:
        """A rotation between two cameras' portrait frames, between their upright frames."""
        return self.a3 @ np.asarray(r, dtype=float) @ self.a3.T

    def point_px(self, x_px: float, y_px: float, width_px: int, height_px: int) -> tuple[float, float]:
        """A pixel of the portrait image (width x height) in the upright image (pixel-centre convention)."""
        w2, h2 = self.size(width_px, height_px)
        u = self.a2 @ np.array([x_px - (width_px - 1) / 2, y_px - (height_px - 1) / 2])
        return float(u[0] + (w2 - 1) / 2), float(u[1] + (h2 - 1) / 2)

    def intrinsics(self, intr: Intrinsics) -> Intrinsics:
        w, h = self.size(intr.width_px, intr.height_px)
        cx, cy = self.point_px(intr.cx_px, intr.cy_px, intr.width_px, intr.height_px)
        return Intrinsics(intr.focal_px, cx, cy, w, h)

    def opencv_distortion(self, k: tuple[float, ...]) -> tuple[float, ...]:
        """OpenCV (k1, k2, p1, p2, k3): radial terms are turn-invariant, and (p2, p1) turns as a vector."""
        k = tuple(float(v) for v in k)
        p2, p1 = self.a2 @ np.array([k[3], k[2]])
        return (k[0], k[1], float(p1), float(p2), *k[4:])

    def android_distortion(self, kappa: tuple[float, ...]) -> tuple[float, ...]:
        """Android (k1, k2, k3, p1, p2): the same tangential model as OpenCV's, in another order."""
        k = tuple(float(v) for v in kappa)
        p2, p1 = self.a2 @ np.array([k[4], k[3]])
        return (k[0], k[1], k[2], float(p1), float(p2))

    def spec(self, spec: CameraSpec) -> CameraSpec:
        w, h = self.size(spec.width_px, spec.height_px)
        cx, cy = self.point_px(spec.cx_px, spec.cy_px, spec.width_px, spec.height_px)
        return replace(spec, width_px=w, height_px=h, cx_px=cx, cy_px=cy,
                       distortion=self.opencv_distortion(spec.distortion))


_NAMES = {((1, 0), (0, 1)): "portrait", ((0, 1), (-1, 0)): "landscape, top left",
          ((0, -1), (1, 0)): "landscape, top right", ((-1, 0), (0, -1)): "portrait, upside down"}


def _positions(img: np.ndarray) -> dict[int, np.ndarray]:
    h, w = img.shape
    return {int(img[y, x]): np.array([x - (w - 1) / 2, y - (h - 1) / 2]) for y in range(h) for x in range(w)}


def photo_turn(stored_width_px: int, stored_height_px: int, orientation: int | None, path: str = "") -> Turn:
    """The turn from the phone's portrait frame to this photo's upright image (see the module doc)."""
    tag = orientation if orientation in range(1, 9) else 1
    # A 2 x 3 marker image stands in for the photo: where each marker lands gives the linear map.
    stored = np.arange(6, dtype=np.uint8).reshape((2, 3) if stored_width_px > stored_height_px else (3, 2))
    portrait = apply_orientation(stored, PORTRAIT_SENSOR_TAG) if stored_width_px > stored_height_px else stored
    upright = apply_orientation(stored, tag)
    p, u = _positions(portrait), _positions(upright)
    keys = sorted(p)
    a, *_ = np.linalg.lstsq(np.array([p[k] for k in keys]), np.array([u[k] for k in keys]), rcond=None)
    matrix = tuple(tuple(int(round(v)) for v in row) for row in a.T)
    if matrix not in _NAMES:
        raise UserError(f"{path}: EXIF Orientation {orientation} mirrors the picture, which no phone's rear "
                        "camera writes; is this a selfie or an edited copy?")
    return Turn(matrix, orientation, _NAMES[matrix])
