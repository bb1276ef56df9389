"""Measuring geometry: pure functions, units in every name.

Pinhole camera, x right, y down, z forward; image points in px, world in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of one (virtual) camera image."""

    focal_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int

    def matrix(self) -> np.ndarray:
        return np.array([[self.focal_px, 0.0, self.cx_px], [0.0, self.focal_px, self.cy_px], [0.0, 0.0, 1.0]])

    def scaled(self, s: float) -> Intrinsics:
        """The same camera with its image resized by s (pixel-centre convention)."""
        return Intrinsics(
            self.focal_px * s,
            (self.cx_px + 0.5) * s - 0.5,
            (self.cy_px + 0.5) * s - 0.5,
            round(self.width_px * s),
            round(self.height_px * s),
        )


def depth_from_disparity_mm(disparity_px: float, focal_px: float, baseline_mm: float) -> float:
    """Paper Eq. 1: D = PixF * B / Disp. Non-positive disparity has no finite depth."""
    if disparity_px <= 0:
        return math.inf
    return focal_px * baseline_mm / disparity_px


def disparity_from_depth_px(depth_mm: float, focal_px: float, baseline_mm: float) -> float:
    return focal_px * baseline_mm / depth_mm


def size_from_depth_mm(size_px: float, depth_mm: float, focal_px: float) -> float:
    """Paper Eqs. 3-4: PS = D * IPS / F, with IPS = size_px * pixel size and F = focal_px * pixel size.

    Valid for an object facing the camera near the optical axis; `distance_mm` is the general form.
    """
    return depth_mm * size_px / focal_px


def backproject_mm(u_px: float, v_px: float, depth_mm: float, cam: Intrinsics) -> np.ndarray:
    """The 3D point (mm, camera frame) whose image is (u, v) and whose z is depth_mm."""
    return np.array([(u_px - cam.cx_px) * depth_mm / cam.focal_px,
                     (v_px - cam.cy_px) * depth_mm / cam.focal_px,
                     depth_mm])


def project_px(point_mm: np.ndarray, cam: Intrinsics) -> np.ndarray:
    p = np.asarray(point_mm, dtype=float)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    return np.stack([cam.focal_px * x / z + cam.cx_px, cam.focal_px * y / z + cam.cy_px], axis=-1)


def distance_mm(p1_px: tuple[float, float], p2_px: tuple[float, float], depth_mm: float, cam: Intrinsics,
                depth2_mm: float | None = None) -> float:
    """3D distance between two image points back-projected at their depths.

    Unlike Eq. 4 this does not assume the object sits at the image centre: the rays of two points far
    off-axis are not parallel to the optical axis, and giving each end its own depth handles a tilted object.
    """
    a = backproject_mm(p1_px[0], p1_px[1], depth_mm, cam)
    b = backproject_mm(p2_px[0], p2_px[1], depth_mm if depth2_mm is None else depth2_mm, cam)
    return float(np.linalg.norm(a - b))


def ray_plane_point_mm(u_px: float, v_px: float, cam: Intrinsics, plane_point_mm: np.ndarray,
                       plane_normal: np.ndarray) -> np.ndarray:
    """Intersection of the pixel's viewing ray with a plane (e.g. the tree's vertical plane)."""
    ray = np.array([(u_px - cam.cx_px) / cam.focal_px, (v_px - cam.cy_px) / cam.focal_px, 1.0])
    n = np.asarray(plane_normal, dtype=float)
    t = float(np.dot(n, plane_point_mm)) / float(np.dot(n, ray))
    return ray * t


def inclination_deg(lower_center_px: tuple[float, float], upper_center_px: tuple[float, float]) -> float:
    """Lean of a trunk from the centres of its two lowest boxes: angle to the image vertical (section 2.6)."""
    dx = upper_center_px[0] - lower_center_px[0]
    dy = lower_center_px[1] - upper_center_px[1]
    if dx == 0 and dy == 0:
        return 0.0
    return math.degrees(math.atan2(abs(dx), abs(dy)))


def trunk_diameter_paper(box_width: float, inclination: float) -> float:
    """The paper's correction: diameter = box width * cos(lean). Biased for a leaning trunk."""
    return box_width * math.cos(math.radians(inclination))


def trunk_diameter_from_box(box_width: float, box_height: float, inclination: float) -> float:
    """Diameter of a leaning cylinder section from its enclosing box.

    A section of diameter d and length L leaning by a has box width W = L sin a + d cos a and height
    H = L cos a + d sin a; solving the pair for d gives d = (W cos a - H sin a) / cos 2a. Near 45 degrees
    the system degenerates, and a very small lean needs no solve; both fall back to the plain width.
    """
    a = math.radians(inclination)
    c2 = math.cos(2 * a)
    if abs(a) < 1e-6:
        return box_width
    if c2 < 0.2:
        return trunk_diameter_paper(box_width, inclination)
    d = (box_width * math.cos(a) - box_height * math.sin(a)) / c2
    # A box drawn loosely around the trunk can make the solve non-physical; clamp to a sane range.
    return float(min(max(d, 0.25 * box_width * math.cos(a)), box_width))
