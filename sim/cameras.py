"""The phone's two cameras placed in the world: pinhole intrinsics from the profile, pose from the rig.

Main camera: optical centre at the world origin, rotated by the tripod's pitch and roll. Ultra-wide:
optical centre at profile.baseline_mm in the main camera frame, rotated by the module misalignment
M = R_uw_from_main (camera2.rotation_from_euler_deg of the drawn angles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from applepheno.device.capture.camera2 import rotation_from_euler_deg
from applepheno.device.capture.profiles import CameraSpec, PhoneProfile
from applepheno.device.geometry import Intrinsics
from applepheno.sim.scene import Rig


@dataclass(frozen=True)
class ViewCamera:
    """A pinhole camera in the world: x_cam = R (x_world - C)."""

    name: str
    focal_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    r_cam_from_world: np.ndarray
    center_mm: np.ndarray
    moved: bool  # this exposure sees the scene after the fruit/leaf motion

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics(self.focal_px, self.cx_px, self.cy_px, self.width_px, self.height_px)

    def to_cam(self, p_world: np.ndarray) -> np.ndarray:
        return (np.asarray(p_world, dtype=float) - self.center_mm) @ self.r_cam_from_world.T

    def dir_to_cam(self, v_world: np.ndarray) -> np.ndarray:
        return np.asarray(v_world, dtype=float) @ self.r_cam_from_world.T

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        p = np.asarray(p_cam, dtype=float)
        return np.stack([self.focal_px * p[..., 0] / p[..., 2] + self.cx_px,
                         self.focal_px * p[..., 1] / p[..., 2] + self.cy_px], axis=-1)

    def padded(self, pad_x: int, pad_y: int) -> ViewCamera:
        """The same camera on a canvas grown by pad px on every side (for distortion resampling)."""
        return ViewCamera(self.name, self.focal_px, self.cx_px + pad_x, self.cy_px + pad_y,
                          self.width_px + 2 * pad_x, self.height_px + 2 * pad_y, self.r_cam_from_world,
                          self.center_mm, self.moved)


def scaled_spec(spec: CameraSpec, scale: float) -> CameraSpec:
    """The camera recorded at `scale` x its linear resolution (binning: pixels grow, focal_mm stays)."""
    if scale == 1.0:
        return spec
    return spec.scaled_to(max(8, round(spec.width_px * scale)), max(8, round(spec.height_px * scale)))


def tripod_rotation(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """R_cam_from_world of a phone pitched up by pitch_deg and rolled by roll_deg about its optical axis."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    z = np.array([0.0, -math.sin(p), math.cos(p)])
    y = np.array([0.0, math.cos(p), math.sin(p)])
    x = np.array([1.0, 0.0, 0.0])
    # Roll turns the image axes about the optical axis (positive: image content turns counter-clockwise).
    xr = math.cos(r) * x + math.sin(r) * y
    yr = -math.sin(r) * x + math.cos(r) * y
    return np.stack([xr, yr, z])


def misalignment(rig: Rig) -> np.ndarray:
    """R_uw_from_main: the ultra-wide module's small rotation relative to the main module."""
    return rotation_from_euler_deg(*rig.misalign_deg)


def make_cameras(profile: PhoneProfile, rig: Rig, scale: float = 1.0,
                 uw_scale: float | None = None) -> tuple[ViewCamera, ViewCamera]:
    """The main and ultra-wide cameras at `scale` (the ultra-wide at `uw_scale` where given: a phone that bins
    its main sensor to 16 MP still takes the ultra-wide at full size)."""
    main_spec = scaled_spec(profile.main, scale)
    uw_spec = scaled_spec(profile.ultrawide, scale if uw_scale is None else uw_scale)
    r_main = tripod_rotation(rig.pitch_deg, rig.roll_deg)
    main = ViewCamera("main", main_spec.focal_px, main_spec.cx_px, main_spec.cy_px, main_spec.width_px,
                      main_spec.height_px, r_main, np.zeros(3), moved=False)
    r_uw = misalignment(rig) @ r_main
    c_uw = r_main.T @ np.asarray(profile.baseline_mm, dtype=float)
    uw = ViewCamera("ultrawide", uw_spec.focal_px, uw_spec.cx_px, uw_spec.cy_px, uw_spec.width_px,
                    uw_spec.height_px, r_uw, c_uw, moved=True)
    return main, uw


def gravity_down_main(main: ViewCamera) -> np.ndarray:
    """Unit 'down' in the main camera frame."""
    return main.dir_to_cam(np.array([0.0, 1.0, 0.0]))
