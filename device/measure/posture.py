"""Posture: the phone's pitch and roll from capture.json's gravity, and lengths measured along gravity.

The gravity direction lets a tree's height be measured along gravity in 3D instead of in a sensor plane
that is not parallel to the tree.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

# --- posture -------------------------------------------------------------------------------------------

def _unit(v: Sequence[float]) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise ValueError("direction vector must be finite and non-zero")
    return v / n


def pitch_roll_deg(down_unit: Sequence[float]) -> tuple[float, float]:
    """Phone pitch and roll from the 'down' direction in the main camera frame (x right, y down, z forward).

    pitch > 0: the optical axis points above the horizon. roll > 0: the phone is turned clockwise about
    its optical axis as seen from behind (gravity in the image leans toward +x). Both 0 when upright and level.
    """
    d = _unit(down_unit)
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, -d[2]))))
    roll = math.degrees(math.atan2(d[0], d[1]))
    return pitch, roll


def down_from_pitch_roll(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Inverse of pitch_roll_deg: the unit 'down' of a camera pitched up by pitch_deg, then rolled."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    return np.array([math.sin(r) * math.cos(p), math.cos(r) * math.cos(p), -math.sin(p)])


def height_along_gravity_mm(top_point_mm: Sequence[float], bottom_point_mm: Sequence[float],
                            down_unit: Sequence[float]) -> float:
    """Vertical extent of a 3D segment (camera frame, mm): positive when the top is above the bottom."""
    d = _unit(down_unit)
    return float(np.dot(np.asarray(bottom_point_mm, float) - np.asarray(top_point_mm, float), d))


def split_along_gravity_mm(p1_mm: Sequence[float], p2_mm: Sequence[float],
                           down_unit: Sequence[float]) -> tuple[float, float]:
    """(vertical, horizontal) parts of the segment p1 -> p2, mm; vertical > 0 when p2 is below p1."""
    d = _unit(down_unit)
    seg = np.asarray(p2_mm, float) - np.asarray(p1_mm, float)
    v = float(np.dot(seg, d))
    return v, float(np.linalg.norm(seg - v * d))


def vertical_plane_normal(down_unit: Sequence[float]) -> np.ndarray:
    """Normal of the vertical plane that faces the camera (a tree's plane): the level part of the optical axis."""
    d = _unit(down_unit)
    z = np.array([0.0, 0.0, 1.0])
    n = z - np.dot(z, d) * d
    if np.linalg.norm(n) < 1e-6:
        raise ValueError("camera looks straight up or down: no vertical plane faces it")
    return n / np.linalg.norm(n)


def level_rotation(down_unit: Sequence[float]) -> np.ndarray:
    """R_level_from_cam: the rotation to a frame with the camera's heading whose y axis is gravity's 'down'."""
    d = _unit(down_unit)
    zl = vertical_plane_normal(d)
    xl = np.cross(d, zl)
    return np.stack([xl, d, zl])
