"""Android Camera2 characteristics in capture.json, and their conversion to our upright camera frames.

Conventions (Android's CameraCharacteristics documentation):
- Device (sensor) frame D: phone in its natural portrait orientation, screen towards the user;
  +x right, +y up, +z out of the screen. A back camera looks along -z.
- LENS_POSE_ROTATION (x, y, z, w): quaternion of the rotation from D to the camera-aligned frame A,
  where +X runs along the long side of the pixel array, +Y along its short side, +Z along the optical axis.
- LENS_POSE_TRANSLATION (m): the camera's optical centre in D, relative to the primary camera
  (LENS_POSE_REFERENCE = PRIMARY_CAMERA).
- LENS_INTRINSIC_CALIBRATION [fx, fy, cx, cy, s]: px in the pre-correction active array (landscape).
- LENS_DISTORTION [k1, k2, k3, p1, p2]: Android's order, and Android's direction: it maps normalised
  coordinates of the *distorted* photo to the corrected ones (OpenCV's model goes the other way).

Our frame C (docs/INTERFACES.md) is the upright portrait photo: X right, Y down, Z forward. Phones
store the landscape array and mark the JPEG with EXIF Orientation 6 (rotate 90 degrees clockwise to
show it upright), so upright x runs along the array's -y and upright y along its +x.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from applepheno.device.geometry import Intrinsics
from applepheno.errors import UserError

# v_A = R_A_FROM_C @ v_C for an upright portrait photo of a landscape array rotated 90 degrees clockwise.
R_A_FROM_C = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
# An ideal back camera: upright X = device x, upright Y (down) = -device y, optical axis = -device z.
R_C_FROM_D_IDEAL = np.diag([1.0, -1.0, -1.0])


def quat_to_matrix(q_xyzw: tuple[float, float, float, float]) -> np.ndarray:
    x, y, z, w = (float(v) for v in q_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    r = np.asarray(r, dtype=float)
    tr = np.trace(r)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    return (float(x), float(y), float(z), float(w))


def rotation_from_euler_deg(rx: float, ry: float, rz: float) -> np.ndarray:
    """R = Rz @ Ry @ Rx, small angles about the camera's X (pitch), Y (yaw) and Z (roll) axes."""
    a, b, c = (math.radians(v) for v in (rx, ry, rz))
    rot_x = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    rot_y = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rot_z = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rot_z @ rot_y @ rot_x


def euler_deg_from_rotation(r: np.ndarray) -> tuple[float, float, float]:
    """Inverse of rotation_from_euler_deg (valid away from gimbal lock, i.e. for small module rotations)."""
    r = np.asarray(r, dtype=float)
    ry = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    rx = math.atan2(r[2, 1], r[2, 2])
    rz = math.atan2(r[1, 0], r[0, 0])
    return (math.degrees(rx), math.degrees(ry), math.degrees(rz))


# --- distortion ------------------------------------------------------------------------------------

def android_undistort_points(xy_distorted: np.ndarray, kappa: tuple[float, ...]) -> np.ndarray:
    """Android's model: normalised distorted coordinates -> corrected (ideal pinhole) coordinates."""
    k1, k2, k3, p1, p2 = (list(kappa) + [0.0] * 5)[:5]
    x, y = xy_distorted[..., 0], xy_distorted[..., 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xc = x * radial + p1 * (2 * x * y) + p2 * (r2 + 2 * x * x)
    yc = y * radial + p2 * (2 * x * y) + p1 * (r2 + 2 * y * y)
    return np.stack([xc, yc], axis=-1)


def rotate_android_distortion_to_upright(kappa: tuple[float, ...]) -> tuple[float, ...]:
    """Re-express Android distortion coefficients from the array frame A in the upright frame C.

    Radial terms do not care about the 90 degree turn; the tangential pair swaps with a sign:
    with x_A = y_C and y_A = -x_C, p1_C = p2_A and p2_C = -p1_A.
    """
    k1, k2, k3, p1, p2 = (list(kappa) + [0.0] * 5)[:5]
    return (k1, k2, k3, p2, -p1)


def rotate_android_distortion_to_array(kappa_upright: tuple[float, ...]) -> tuple[float, ...]:
    k1, k2, k3, p1c, p2c = (list(kappa_upright) + [0.0] * 5)[:5]
    return (k1, k2, k3, -p2c, p1c)


def opencv_from_android_distortion(kappa: tuple[float, ...], max_radius: float = 1.0,
                                   grid: int = 41) -> tuple[tuple[float, ...], float]:
    """OpenCV coefficients (k1, k2, p1, p2, k3) approximating the inverse of Android's model.

    OpenCV's distortion is linear in its coefficients once the undistorted point is known, so sampling
    distorted points, correcting them with Android's polynomial and solving least squares gives the
    OpenCV model of the same lens. Returns the coefficients and the worst residual (normalised units).
    """
    u = np.linspace(-max_radius, max_radius, grid)
    xd = np.stack(np.meshgrid(u, u), axis=-1).reshape(-1, 2)
    xu = android_undistort_points(xd, kappa)
    x, y = xu[:, 0], xu[:, 1]
    r2 = x * x + y * y
    # distorted - undistorted = x*(k1 r2 + k2 r4 + k3 r6) + tangential terms
    ax = np.stack([x * r2, x * r2 * r2, 2 * x * y, r2 + 2 * x * x, x * r2 ** 3], axis=1)
    ay = np.stack([y * r2, y * r2 * r2, r2 + 2 * y * y, 2 * x * y, y * r2 ** 3], axis=1)
    a = np.concatenate([ax, ay])
    b = np.concatenate([xd[:, 0] - x, xd[:, 1] - y])
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    residual = float(np.max(np.abs(a @ coef - b)))
    k1, k2, p1, p2, k3 = (float(c) for c in coef)
    return (k1, k2, p1, p2, k3), residual


# --- intrinsics --------------------------------------------------------------------------------------

def intrinsics_array_to_upright(calib: tuple[float, ...],
                                array_size: tuple[int, int]) -> tuple[float, float, float, float]:
    """[fx, fy, cx, cy, s] of the landscape array -> (fx, fy, cx, cy) of the upright portrait photo."""
    fx, fy, cx, cy = (float(v) for v in calib[:4])
    _, array_h = array_size
    return (fy, fx, (array_h - 1) - cy, cx)


def intrinsics_upright_to_array(fx: float, fy: float, cx: float, cy: float,
                                upright_size: tuple[int, int]) -> list[float]:
    upright_w, _ = upright_size
    return [fy, fx, cy, (upright_w - 1) - cx, 0.0]


# --- capture.json ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CaptureCamera:
    """One camera's characteristics from capture.json, converted to the upright photo frame."""

    intrinsics: Intrinsics | None  # at the photo's upright resolution (SENSOR_INFO_PIXEL_ARRAY_SIZE)
    fy_px: float | None
    rotation_c_from_d: np.ndarray | None  # device frame -> this camera's upright frame
    position_m: np.ndarray | None  # optical centre in the device frame, relative to the primary camera
    distortion_android_upright: tuple[float, ...] | None
    array_size: tuple[int, int] | None  # landscape (long, short)
    physical_size_mm: tuple[float, float] | None


@dataclass(frozen=True)
class Capture:
    main: CaptureCamera
    ultrawide: CaptureCamera
    gravity_device: np.ndarray | None  # accelerometer reading, m/s^2, device frame
    source_path: str

    def rotation_main_from_ultrawide(self) -> np.ndarray | None:
        if self.main.rotation_c_from_d is None or self.ultrawide.rotation_c_from_d is None:
            return None
        return self.main.rotation_c_from_d @ self.ultrawide.rotation_c_from_d.T

    def baseline_mm(self) -> tuple[float, float, float] | None:
        """Ultra-wide optical centre in the main camera's upright frame, mm."""
        m, u = self.main, self.ultrawide
        if m.position_m is None or u.position_m is None:
            return None
        r = m.rotation_c_from_d if m.rotation_c_from_d is not None else R_C_FROM_D_IDEAL
        b = 1000.0 * r @ (u.position_m - m.position_m)
        return (float(b[0]), float(b[1]), float(b[2]))

    def gravity_main(self) -> np.ndarray | None:
        """Unit 'down' direction in the main camera's upright frame.

        An accelerometer at rest reads the reaction to gravity (+9.81 along device 'up'), so down is minus it.
        """
        if self.gravity_device is None:
            return None
        r = self.main.rotation_c_from_d if self.main.rotation_c_from_d is not None else R_C_FROM_D_IDEAL
        down = -(r @ self.gravity_device)
        return down / np.linalg.norm(down)


def camera_dict(intr: Intrinsics, rotation_c_from_d: np.ndarray, position_m: np.ndarray,
                distortion_android_upright: tuple[float, ...], pixel_size_um: float, focal_mm: float) -> dict:
    """The Camera2 characteristics of one camera whose upright photo has intrinsics `intr`."""
    upright = (intr.width_px, intr.height_px)
    r_a_from_d = R_A_FROM_C @ rotation_c_from_d
    array_size = [intr.height_px, intr.width_px]
    return {
        "LENS_INTRINSIC_CALIBRATION": intrinsics_upright_to_array(intr.focal_px, intr.focal_px, intr.cx_px,
                                                                  intr.cy_px, upright),
        "LENS_POSE_ROTATION": list(matrix_to_quat(r_a_from_d)),
        "LENS_POSE_TRANSLATION": [float(v) for v in position_m],
        "LENS_POSE_REFERENCE": "PRIMARY_CAMERA",
        "LENS_DISTORTION": list(rotate_android_distortion_to_array(distortion_android_upright)),
        "LENS_INFO_AVAILABLE_FOCAL_LENGTHS": [focal_mm],
        "SENSOR_INFO_PIXEL_ARRAY_SIZE": array_size,
        "SENSOR_INFO_PRE_CORRECTION_ACTIVE_ARRAY_SIZE": [0, 0, *array_size],
        "SENSOR_INFO_PHYSICAL_SIZE": [n * pixel_size_um / 1000.0 for n in array_size],
        "SENSOR_ORIENTATION": 90,
    }


def capture_dict(main: dict, ultrawide: dict, gravity_device: np.ndarray | None) -> dict:
    out = {"format": "applepheno-capture/1", "cameras": {"main": main, "ultrawide": ultrawide}}
    if gravity_device is not None:
        out["gravity"] = [float(v) for v in gravity_device]
    return out


def _floats(node: dict, key: str, n: int, path: str, cam: str) -> tuple[float, ...] | None:
    if key not in node or node[key] is None:
        return None
    value = node[key]
    if not (isinstance(value, list) and len(value) >= n and all(isinstance(v, (int, float)) for v in value)):
        raise UserError(f"{path}: cameras.{cam}.{key} must be a list of {n} numbers")
    return tuple(float(v) for v in value)


def _camera(node: object, path: str, cam: str) -> CaptureCamera:
    if not isinstance(node, dict):
        raise UserError(f"{path}: missing 'cameras.{cam}'")
    calib = _floats(node, "LENS_INTRINSIC_CALIBRATION", 4, path, cam)
    size = _floats(node, "SENSOR_INFO_PIXEL_ARRAY_SIZE", 2, path, cam)
    quat = _floats(node, "LENS_POSE_ROTATION", 4, path, cam)
    trans = _floats(node, "LENS_POSE_TRANSLATION", 3, path, cam)
    dist = _floats(node, "LENS_DISTORTION", 5, path, cam)
    phys = _floats(node, "SENSOR_INFO_PHYSICAL_SIZE", 2, path, cam)
    array_size = (int(size[0]), int(size[1])) if size else None
    intr, fy = None, None
    if calib and array_size:
        fx_u, fy_u, cx_u, cy_u = intrinsics_array_to_upright(calib, array_size)
        intr = Intrinsics(fx_u, cx_u, cy_u, array_size[1], array_size[0])
        fy = fy_u
    elif calib:
        raise UserError(f"{path}: cameras.{cam} has LENS_INTRINSIC_CALIBRATION "
                        "but no SENSOR_INFO_PIXEL_ARRAY_SIZE")
    rot = R_A_FROM_C.T @ quat_to_matrix(quat) if quat else None
    return CaptureCamera(
        intrinsics=intr,
        fy_px=fy,
        rotation_c_from_d=rot,
        position_m=np.array(trans) if trans else None,
        distortion_android_upright=rotate_android_distortion_to_upright(dist) if dist else None,
        array_size=array_size,
        physical_size_mm=(phys[0], phys[1]) if phys else None,
    )


def load_capture(path: str | Path) -> Capture:
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("cameras"), dict):
        raise UserError(f"{path}: missing 'cameras' with 'main' and 'ultrawide'")
    grav = raw.get("gravity")
    if grav is not None and not (isinstance(grav, list) and len(grav) == 3):
        raise UserError(f"{path}: 'gravity' must be [x, y, z] in m/s^2 (device frame)")
    return Capture(
        main=_camera(raw["cameras"].get("main"), str(path), "main"),
        ultrawide=_camera(raw["cameras"].get("ultrawide"), str(path), "ultrawide"),
        gravity_device=np.array(grav, dtype=float) if grav is not None else None,
        source_path=str(path),
    )
