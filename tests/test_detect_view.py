"""A landscape photo is detected by its centre, cut to the portrait frame (device/detect/view.py)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from applepheno.device.detect.detector import load_detector
from applepheno.device.detect.view import centre_columns, detect_view

REPO = Path(__file__).resolve().parents[1]
SIDECAR = REPO / "models" / "yolov5s-apple.yaml"
DEMO_MAIN = sorted(REPO.glob("demo/pairs/*/main.jpg"))[0]


def test_centre_columns():
    assert centre_columns(960, 1280) == (280, 1000)  # 720 = 960 x 3/4, in the middle
    assert centre_columns(1280, 960) == (0, 960)  # portrait: the whole width
    assert centre_columns(100, 70) == (0, 70)


@pytest.fixture(scope="module")
def detector():
    return load_detector(SIDECAR, backend="onnxruntime", threads=2)


def test_a_landscape_frame_is_detected_by_its_portrait_centre(detector):
    # Mutation caught: the whole landscape frame letterboxed (view "whole", or the crop's offset left out): the
    # same upright tree, set in the middle of a wider frame, would not give its portrait boxes back.
    portrait = cv2.imread(str(DEMO_MAIN), cv2.IMREAD_REDUCED_COLOR_4)
    k = min(portrait.shape[0] // 4, portrait.shape[1] // 3)
    h, band = 4 * k, 3 * k
    portrait = np.ascontiguousarray(portrait[:h, :band])  # exactly the portrait frame's aspect
    wide = np.full((h, 2 * band, 3), 114, np.uint8)
    x0 = centre_columns(h, 2 * band)[0]
    wide[:, x0:x0 + band] = portrait
    ref = detector(portrait)
    assert len(ref) >= 5
    got = detect_view(detector, wide, "centre")
    assert len(got) == len(ref)
    for a, b in zip(sorted(got, key=lambda d: d.box), sorted(ref, key=lambda d: d.box)):
        assert a.name == b.name
        assert np.allclose(a.box, (b.box[0] + x0, b.box[1], b.box[2] + x0, b.box[3]), atol=1e-3)
    whole = detect_view(detector, wide, "whole")
    shifted = sorted((d.name, round(d.box[0] - x0), round(d.box[1])) for d in whole)
    assert shifted != sorted((d.name, round(d.box[0]), round(d.box[1])) for d in ref)


def test_a_portrait_frame_and_a_box_oracle_are_shown_everything(detector):
    portrait = cv2.imread(str(DEMO_MAIN), cv2.IMREAD_REDUCED_COLOR_8)
    assert [d.box for d in detect_view(detector, portrait)] == [d.box for d in detector(portrait)]

    seen = []

    def oracle(image):  # knows its boxes without reading pixels, as the simulator's true boxes do
        seen.append(image.shape)
        return []

    detect_view(oracle, np.zeros((960, 1280, 3), np.uint8))
    assert seen == [(960, 1280, 3)]
    with pytest.raises(ValueError):
        detect_view(oracle, portrait, "left")
