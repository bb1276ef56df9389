"""The frame buffers (colour, depth, object id) and the camera-space light every primitive shades with."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from applepheno.sim.cameras import ViewCamera
from applepheno.sim.scene import Scene

NEAR_MM = 100.0
FAR_MM = 1e9
STRIP_ROWS = 128
SUBPIX = 4  # cv2 fixed-point shift: polygon vertices at 1/16 px
LOD_PX = 3.0  # tubes thinner than this are drawn as flat quads


@dataclass
class Frame:
    """One rendered view: RGB uint8, object ids (Scene.objects index), camera z depth in mm."""

    rgb: np.ndarray
    ids: np.ndarray
    depth: np.ndarray
    silhouette_px: dict[int, int] = field(default_factory=dict)  # fruit id -> unoccluded pixel count


# --- shading ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CamLight:
    """The scene light expressed in one camera's frame."""

    sun: np.ndarray
    up: np.ndarray
    sun_strength: float
    ambient: float
    tint: np.ndarray
    sunny: bool


def cam_light(scene: Scene, cam: ViewCamera) -> CamLight:
    lt = scene.light
    return CamLight(cam.dir_to_cam(lt.sun_dir), cam.dir_to_cam(np.array([0.0, -1.0, 0.0])), lt.sun, lt.ambient,
                    lt.tint, lt.sunny)


def lambert(nx: np.ndarray, ny: np.ndarray, nz: np.ndarray, light: CamLight) -> np.ndarray:
    """Hemisphere ambient plus direct sun for unit normals given as three arrays."""
    up = light.up
    sky = 0.62 + 0.38 * (nx * up[0] + ny * up[1] + nz * up[2])
    s = light.sun
    direct = np.maximum(nx * s[0] + ny * s[1] + nz * s[2], 0.0)
    return light.ambient * sky + light.sun_strength * direct



def _clip_box(x0: float, y0: float, x1: float, y1: float, cam: ViewCamera) -> tuple[int, int, int, int] | None:
    ix0, iy0 = max(0, int(math.floor(x0))), max(0, int(math.floor(y0)))
    ix1, iy1 = min(cam.width_px, int(math.ceil(x1)) + 1), min(cam.height_px, int(math.ceil(y1)) + 1)
    if ix1 <= ix0 or iy1 <= iy0:
        return None
    return ix0, iy0, ix1, iy1


def _ray_grid(cam: ViewCamera, x0: int, x1: int, y0: int, y1: int, dtype=np.float32):
    xs = ((np.arange(x0, x1, dtype=np.float64) - cam.cx_px) / cam.focal_px).astype(dtype)
    ys = ((np.arange(y0, y1, dtype=np.float64) - cam.cy_px) / cam.focal_px).astype(dtype)
    return xs[None, :], ys[:, None]


def crown_light(points_mm: np.ndarray, tree, sun_dir: np.ndarray, sunny: bool) -> np.ndarray:
    """Light reaching points of a crown: the inside is shaded by the leaves around it, and in sun the side
    facing away from the sun is in the crown's own shadow. A cheap stand-in for ray-traced shadows."""
    rel = np.atleast_2d(points_mm) - tree.trunk.p0
    along = rel @ tree.trunk.axis
    radial = rel - along[:, None] * tree.trunk.axis
    rho = np.sqrt(np.einsum("ij,ij->i", radial, radial))
    light = 0.55 + 0.45 * np.clip(rho / 450.0, 0.0, 1.0)
    if sunny:
        sun_h = np.array([sun_dir[0], 0.0, sun_dir[2]])
        sun_h /= max(float(np.linalg.norm(sun_h)), 1e-6)
        side = (radial @ sun_h) / np.maximum(rho, 1.0)
        light *= 0.78 + 0.22 * np.clip(side, -1.0, 1.0)
    return light
