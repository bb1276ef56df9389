"""A far-scene calibration capture: one phone unit photographing a landscape from a lookout.

Everything in view is hundreds of metres away or more (a valley floor well below the camera, the far slope
of the valley, sky and clouds), so the two photos differ by the unit's module rotation and the ultra-wide's
distortion only, plus a parallax of a few hundredths of a pixel. That is what `applepheno calibrate` needs
to pin the rotation about the axis perpendicular to the baseline, which orchard pairs cannot (issue 7).

The capture is written like a recorded pair (main.jpg, ultrawide.jpg with EXIF, optional capture.json) plus
truth.json holding the rendered rotation, distortion and the nearest and median scene distance.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from applepheno.device.capture.profiles import PhoneProfile
from applepheno.sim.cameras import misalignment
from applepheno.sim.pairs import RenderedPair, pair_scene, render_photos, write_pair
from applepheno.sim.scene import Knobs, Scene

LOOKOUT_HEIGHT_MM = 250_000.0  # camera above the valley floor
TEXEL_PX = 3.0  # background texels, in ultra-wide pixels at the far slope: the coarser camera must see them


def far_scene(profile: PhoneProfile, seed: int, knobs: Knobs, distance_m: float = 1200.0) -> Scene:
    """The orchard scene of `seed` emptied of every near object and moved to a lookout above a valley."""
    knobs = replace(knobs, pitch_deg=0.0 if knobs.pitch_deg is None else knobs.pitch_deg, aim_to_fit=False)
    scene = pair_scene(profile, [int(seed), 0xFA5], knobs)
    d_mm = float(distance_m) * 1000.0
    scene.trees, scene.posts, scene.wires, scene.extra_fruits = [], [], [], []
    scene.ground_y_mm = LOOKOUT_HEIGHT_MM
    scene.hedge_z_mm = d_mm
    scene.hedge_top_mm = LOOKOUT_HEIGHT_MM + 0.35 * d_mm  # the far slope rises ~20 degrees above the horizon
    scene.row_z_mm = 0.5 * d_mm
    scene.texel_scale = TEXEL_PX * d_mm / (9.0 * profile.ultrawide.focal_px)
    scene.landscape = True
    scene.objects = [("background", -1, 0), ("wire", -1, 0)]
    return scene


def render_far_pair(profile: PhoneProfile, scene: Scene, scale: float = 1.0) -> RenderedPair:
    pair = render_photos(profile, scene, scale)
    rig, main, uw, frame_main = scene.rig, pair.main_cam, pair.uw_cam, pair.frame_main
    m = misalignment(rig)
    finite = frame_main.depth[frame_main.depth < 1e8]
    truth = {
        "format": "applepheno-sim-calibration/1",
        "kind": "far scene",
        "seed": scene.seed,
        "phone": profile.name,
        "scale": scale,
        "nearest_m": float(finite.min() / 1000.0) if finite.size else math.inf,
        "median_m": float(np.median(frame_main.depth) / 1000.0),
        "sky_fraction": float(np.mean(frame_main.depth >= 1e8)),
        "camera": {
            "pitch_deg": rig.pitch_deg, "roll_deg": rig.roll_deg,
            "misalign_deg": list(rig.misalign_deg),
            "rotation_uw_from_main": m.tolist(),
            "rotation_main_from_uw": m.T.tolist(),
            "main": {"focal_px": main.focal_px, "width_px": main.width_px, "height_px": main.height_px},
            "ultrawide": {"focal_px": uw.focal_px, "width_px": uw.width_px, "height_px": uw.height_px},
        },
        "knobs": {"unit_misalign_deg": scene.knobs.unit_misalign_deg,
                  "unit_distortion_android": scene.knobs.unit_distortion_android,
                  "drawn": {"uw_distortion_android_upright": list(rig.uw_distortion_android)}},
    }
    pair.truth = truth
    return pair


def make_calibration_capture(profile: PhoneProfile, seed: int, out_dir: Path, scale: float, knobs: Knobs,
                             capture_json: bool = False, sensor_orientation: bool = False,
                             distance_m: float = 1200.0) -> Path:
    pair = render_far_pair(profile, far_scene(profile, seed, knobs, distance_m), scale)
    write_pair(pair, out_dir, capture_json, sensor_orientation)
    return out_dir
