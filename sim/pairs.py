"""Recorded pairs: main.jpg + ultrawide.jpg with the phone's EXIF, capture.json and truth.json.

One scene per tree folder, rendered through both cameras of a phone profile. Files are written to a
temporary name and moved into place (os.replace), so an interrupted run never leaves half a JPEG.
"""

from __future__ import annotations

import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from PIL.TiffImagePlugin import IFDRational

from applepheno.device.capture import camera2
from applepheno.device.capture.orientation import photo_turn
from applepheno.device.capture.profiles import CameraSpec, PhoneProfile
from applepheno.sim import sensor
from applepheno.sim.cameras import ViewCamera, make_cameras, misalignment, scaled_spec
from applepheno.sim.randomise import RANDOM, draw_style, style_rng
from applepheno.sim.render import render
from applepheno.sim.scene import Knobs, Scene, make_scene, style_knobs
from applepheno.sim.shading import Frame
from applepheno.sim.styles import DEFAULT, Style, get_style
from applepheno.sim.truth import scene_truth

# EXIF tags (TIFF/EXIF 2.32 numbers).
TAG_MAKE, TAG_MODEL, TAG_ORIENTATION, TAG_SOFTWARE, TAG_DATETIME = 0x010F, 0x0110, 0x0112, 0x0131, 0x0132
TAG_EXIF_IFD = 0x8769
TAG_EXPOSURE, TAG_FNUMBER, TAG_ISO, TAG_DT_ORIGINAL, TAG_DT_DIGITIZED = 0x829A, 0x829D, 0x8827, 0x9003, 0x9004
TAG_FOCAL, TAG_FOCAL_35, TAG_WIDTH, TAG_HEIGHT, TAG_SUBSEC = 0x920A, 0xA405, 0xA002, 0xA003, 0x9291


@dataclass
class RenderedPair:
    scene: Scene
    profile: PhoneProfile
    scale: float
    main_cam: ViewCamera
    uw_cam: ViewCamera
    main_rgb: np.ndarray  # upright, after the sensor
    uw_rgb: np.ndarray
    frame_main: Frame
    frame_uw: Frame
    truth: dict
    uw_scale: float | None = None  # the ultra-wide's own scale; None: `scale`

    @property
    def ultrawide_scale(self) -> float:
        return self.scale if self.uw_scale is None else self.uw_scale


def vfov_half_deg(spec: CameraSpec, landscape: bool = False) -> float:
    """Half the vertical field of view of the upright photo (in landscape: the sensor's short side)."""
    return math.degrees(math.atan2((spec.width_px if landscape else spec.height_px) / 2.0, spec.focal_px))


def pair_scene(profile: PhoneProfile, seed: int | list[int], knobs: Knobs | None = None,
               distance_mm: float | None = None, style: str | Style = DEFAULT) -> Scene:
    """The scene of one pair. Without knobs, the style's (its camera distance range included)."""
    style = get_style(style)
    knobs = knobs or style_knobs(style)
    rng = np.random.default_rng(seed)
    fit = vfov_half_deg(profile.main, knobs.landscape is not None or knobs.fit_landscape)
    return make_scene(rng, knobs, seed=seed, vfov_half_deg=fit, distance_mm=distance_mm, style=style)


def render_photos(profile: PhoneProfile, scene: Scene, scale: float = 1.0,
                  uw_scale: float | None = None) -> RenderedPair:
    """Both photos of one scene, with the realism knobs of the scene applied; `truth` left empty."""
    rig = scene.rig
    main, uw = make_cameras(profile, rig, scale, uw_scale)
    frame_main = render(scene, main)
    blur = scene.knobs.lens_blur_px
    main_rgb = sensor.add_noise(sensor.lens_blur(frame_main.rgb, blur), rig.noise_sigma, rig.noise_seed)

    kappa = rig.uw_distortion_android
    if sensor.has_distortion(kappa):
        pad = sensor.distortion_padding(uw, kappa)
        frame_uw = render(scene, uw.padded(*pad))
        uw_rgb = sensor.distort(frame_uw.rgb, uw, pad, kappa)
    else:
        frame_uw = render(scene, uw)
        uw_rgb = frame_uw.rgb
    uw_rgb = sensor.ultrawide_tone(sensor.lens_blur(uw_rgb, blur), rig, scene.knobs.uw_vignetting)
    uw_rgb = sensor.add_noise(uw_rgb, rig.noise_sigma * 1.6, rig.noise_seed + 1)
    return RenderedPair(scene, profile, scale, main, uw, main_rgb, uw_rgb, frame_main, frame_uw, {}, uw_scale)


def render_pair(profile: PhoneProfile, scene: Scene, scale: float = 1.0,
                uw_scale: float | None = None) -> RenderedPair:
    """Both photos of one orchard scene and its truth (the target tree's phenotypes, labels, cameras)."""
    pair = render_photos(profile, scene, scale, uw_scale)
    pair.truth = scene_truth(scene, profile.name, pair.main_cam, pair.uw_cam, pair.frame_main, pair.frame_uw, scale)
    if uw_scale is not None:
        pair.truth["uw_scale"] = uw_scale
    return pair


# --- files ------------------------------------------------------------------------------------------------

def exif_bytes(profile: PhoneProfile, spec: CameraSpec, width_px: int, height_px: int, orientation: int,
               datetime: str, exposure_s: float, iso: int) -> bytes:
    """EXIF as the phone writes it: Make/Model from the profile, the lens focal length and its 35 mm value."""
    exif = Image.Exif()
    exif[TAG_MAKE] = profile.make
    exif[TAG_MODEL] = profile.models[0]
    exif[TAG_ORIENTATION] = orientation
    exif[TAG_SOFTWARE] = "applepheno sim"
    exif[TAG_DATETIME] = datetime
    ifd = exif.get_ifd(TAG_EXIF_IFD)
    ifd[TAG_EXPOSURE] = IFDRational(1, max(1, round(1.0 / exposure_s)))
    ifd[TAG_FNUMBER] = IFDRational(18, 10)
    ifd[TAG_ISO] = iso
    ifd[TAG_DT_ORIGINAL] = datetime
    ifd[TAG_DT_DIGITIZED] = datetime
    ifd[TAG_FOCAL] = IFDRational(round(spec.focal_mm * 1000), 1000)
    ifd[TAG_FOCAL_35] = int(round(spec.focal_35mm))
    ifd[TAG_WIDTH] = width_px
    ifd[TAG_HEIGHT] = height_px
    return exif.tobytes()


# EXIF Orientation of a photo whose pixels are the phone's portrait frame (upright in portrait), stored as is
# or as the sensor array (the portrait frame turned counter-clockwise), by how the phone was held.
ORIENTATION_TAGS = {None: (1, 6), "left": (8, 1), "right": (6, 3)}


def encode_jpeg(rgb_portrait: np.ndarray, profile: PhoneProfile, spec: CameraSpec, datetime: str, quality: int,
                sensor_orientation: bool, exposure_s: float, iso: int, landscape: str | None = None) -> bytes:
    """JPEG bytes of the portrait-frame render; with sensor_orientation the pixels are the landscape array.

    The tag makes the picture upright as the phone was held: in portrait 1 (or 6 for the sensor array).
    """
    as_is, as_sensor = ORIENTATION_TAGS[landscape]
    if sensor_orientation:
        # Orientation 6 = show rotated 90 degrees clockwise, so store the upright image turned counter-clockwise.
        pixels = np.ascontiguousarray(np.rot90(rgb_portrait, k=1))
        orientation = as_sensor
    else:
        pixels = rgb_portrait
        orientation = as_is
    h, w = pixels.shape[:2]
    exif = exif_bytes(profile, spec, w, h, orientation, datetime, exposure_s, iso)
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, "JPEG", quality=int(quality), exif=exif, subsampling=2)
    return buf.getvalue()


def capture_dict(pair: RenderedPair) -> dict:
    """capture.json content through camera2's writer: poses, intrinsics, the distortion rendered, gravity."""
    prof, rig = pair.profile, pair.scene.rig
    r_ideal = camera2.R_C_FROM_D_IDEAL
    main_spec = scaled_spec(prof.main, pair.scale)
    uw_spec = scaled_spec(prof.ultrawide, pair.ultrawide_scale)
    main = camera2.camera_dict(pair.main_cam.intrinsics, r_ideal, np.zeros(3), (0.0,) * 5,
                               main_spec.pixel_size_um, main_spec.focal_mm)
    r_uw = misalignment(rig) @ r_ideal
    pos_uw = r_ideal.T @ (np.asarray(prof.baseline_mm, dtype=float) / 1000.0)
    uw = camera2.camera_dict(pair.uw_cam.intrinsics, r_uw, pos_uw, tuple(rig.uw_distortion_android),
                             uw_spec.pixel_size_um, uw_spec.focal_mm)
    down = pair.main_cam.dir_to_cam(np.array([0.0, 1.0, 0.0]))
    gravity = -9.80665 * (r_ideal.T @ down)
    return camera2.capture_dict(main, uw, gravity)


def atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _add_seconds(stamp: str, seconds: int) -> str:
    date, clock = stamp.split(" ")
    h, m, s = (int(v) for v in clock.split(":"))
    total = min(h * 3600 + m * 60 + s + seconds, 86399)
    return f"{date} {total // 3600:02d}:{total // 60 % 60:02d}:{total % 60:02d}"


def write_pair(pair: RenderedPair, out_dir: Path, capture_json: bool = True, sensor_orientation: bool = False) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    prof, rig = pair.profile, pair.scene.rig
    main_spec = scaled_spec(prof.main, pair.scale)
    uw_spec = scaled_spec(prof.ultrawide, pair.ultrawide_scale)
    exposure = 1.0 / 250.0 if pair.scene.light.sunny else 1.0 / 100.0
    # The ultra-wide photo is taken a moment after the main one (the paper replays touches).
    uw_time = _add_seconds(rig.datetime, 1)
    landscape = pair.scene.knobs.landscape
    main_jpg = encode_jpeg(pair.main_rgb, prof, main_spec, rig.datetime, rig.jpeg_quality, sensor_orientation,
                           exposure, 100, landscape)
    uw_jpg = encode_jpeg(pair.uw_rgb, prof, uw_spec, uw_time, rig.jpeg_quality, sensor_orientation,
                         exposure, 160, landscape)
    atomic_write(out_dir / "main.jpg", main_jpg)
    atomic_write(out_dir / "ultrawide.jpg", uw_jpg)
    if capture_json:
        atomic_write(out_dir / "capture.json", json.dumps(capture_dict(pair), indent=1).encode())
    truth = dict(pair.truth)
    if landscape is not None:
        truth = truth_in_upright(truth, ORIENTATION_TAGS[landscape][0], main_spec.width_px, main_spec.height_px)
    truth["files"] = {"sensor_orientation": sensor_orientation, "capture_json": capture_json,
                      "datetime_main": rig.datetime, "datetime_ultrawide": uw_time, "landscape": landscape}
    atomic_write(out_dir / "truth.json", json.dumps(truth, indent=1).encode())


# truth.json's entries in the main camera frame (3-vectors) and in main-image pixels, by key
CAMERA_VECTORS = ("center_mm", "graft_center_mm", "trunk_base_mm", "axis_main", "trunk_axis_main",
                  "gravity_down_main")
CAMERA_ROTATIONS = ("rotation_uw_from_main", "rotation_main_from_uw")


def truth_in_upright(truth: dict, orientation: int, width_px: int, height_px: int) -> dict:
    """truth.json moved from the phone's portrait frame to the upright landscape photo: boxes, points, camera
    vectors and rotations, the main camera's size and principal point, and the trunk's image inclination."""
    turn = photo_turn(width_px, height_px, orientation)
    w2, h2 = turn.size(width_px, height_px)

    def point(xy):
        return list(turn.point_px(float(xy[0]), float(xy[1]), width_px, height_px))

    def box(b):
        (xa, ya), (xb, yb) = point(b[:2]), point(b[2:])
        return [min(xa, xb), min(ya, yb), max(xa, xb), max(ya, yb)]

    def walk(node, key=""):
        if isinstance(node, dict):
            return {k: walk(v, k) for k, v in node.items()}
        if node is None:
            return None
        if key == "box" or key.endswith("box_px"):
            return box(node)
        if key.endswith("center_px"):
            return point(node)
        if key in CAMERA_VECTORS:
            return [float(v) for v in turn.vector(node)]
        if key in CAMERA_ROTATIONS:
            return turn.rotation(np.asarray(node)).tolist()
        if key == "image_inclination_deg" and turn.swaps_axes:
            return 90.0 - float(node)  # measured against the portrait frame's vertical, now the horizontal
        if isinstance(node, list):
            return [walk(v, key) for v in node]
        return node

    out = walk(truth)
    main = out["camera"]["main"]
    main["cx_px"], main["cy_px"] = point((main["cx_px"], main["cy_px"]))
    main["width_px"], main["height_px"] = w2, h2
    out["units"] = truth["units"] + f"; taken {turn.name}: all of it in the upright landscape photo's axes"
    return out


def tree_seed(seed: int, index: int) -> list[int]:
    """Seed of tree folder `index` (1-based) in a run with --seed `seed`: independent streams per tree."""
    return [int(seed), int(index)]


def make_pair(profile: PhoneProfile, seed: int, index: int, out_root: Path, scale: float, knobs: Knobs,
              capture_json: bool, sensor_orientation: bool, style: str | Style = DEFAULT,
              uw_scale: float | None = None) -> Path:
    """Render and write tree folder `index`. `knobs` are used as given: style_knobs() gives a style's.

    `style="random"` draws each tree's look from its own seed (sim/randomise.py), with that look's camera
    distance, tilt, blur, noise and JPEG quality over `knobs`: tuning pairs in a look the shipped detector
    was never trained on, without touching the held-out look.
    """
    if isinstance(style, str) and style == RANDOM:
        style = draw_style(style_rng(tree_seed(seed, index)))
        knobs = style_knobs(style, knobs)
    scene = pair_scene(profile, tree_seed(seed, index), knobs, style=style)
    pair = render_pair(profile, scene, scale, uw_scale)
    out = out_root / f"tree_{index:04d}"
    write_pair(pair, out, capture_json, sensor_orientation)
    return out
