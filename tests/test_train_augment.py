"""The paper's offline augmentation: box geometry under rotation, the three operations, the split."""

import csv

import cv2
import numpy as np
import pytest

from applepheno.train.augment import (
    adjust_brightness,
    equalize_contrast,
    materialise_paper_dataset,
    rotate_image_and_boxes,
)
from applepheno.train.data import label_path, load_data_config, read_labels
from applepheno.train.toydata import make_toy_dataset


@pytest.mark.parametrize("angle", [-30.0, -12.5, 7.0, 30.0])
def test_rotated_box_encloses_the_rotated_object(angle):
    img = np.zeros((240, 320, 3), np.uint8)
    box = np.array([[120.0, 70.0, 190.0, 110.0]])  # a filled rectangle, its box is the object's outline
    cv2.rectangle(img, (120, 70), (189, 109), (255, 255, 255), -1)
    rotated, boxes, keep = rotate_image_and_boxes(img, box, angle)
    assert keep.all()
    ys, xs = np.nonzero(rotated[:, :, 0] > 127)
    x1, y1, x2, y2 = boxes[0]
    # every pixel of the rotated object lies in the new box (1 px for the pixel grid)...
    assert xs.min() >= x1 - 1 and xs.max() <= x2 + 1 and ys.min() >= y1 - 1 and ys.max() <= y2 + 1
    # ...and the box is tight: its sides touch the object
    assert abs(xs.min() - x1) <= 2 and abs(xs.max() + 1 - x2) <= 2
    assert abs(ys.min() - y1) <= 2 and abs(ys.max() + 1 - y2) <= 2
    # the enclosing box of a rectangle rotated by t is (w|cos t| + h|sin t|) wide
    t = np.radians(angle)
    assert x2 - x1 == pytest.approx(70 * abs(np.cos(t)) + 40 * abs(np.sin(t)), abs=1e-6)


def test_box_rotated_out_of_the_image_is_dropped():
    img = np.zeros((100, 100, 3), np.uint8)
    _, boxes, keep = rotate_image_and_boxes(img, np.array([[0.0, 0.0, 8.0, 8.0], [40, 40, 60, 60]]), 30.0)
    assert keep.tolist() == [False, True]


def test_brightness_and_contrast():
    rng = np.random.default_rng(0)
    img = rng.integers(60, 120, (50, 60, 3), dtype=np.uint8)
    assert adjust_brightness(img, 0.65).mean() == pytest.approx(img.mean() * 0.65, rel=0.01)
    assert (adjust_brightness(np.full_like(img, 250), 1.2) == 255).all()
    eq = equalize_contrast(img)
    assert eq.shape == img.shape and eq.std() > 1.5 * img.std()  # the narrow histogram got spread


def test_paper_split_from_originals(tmp_path):
    src = make_toy_dataset(tmp_path / "orig", n_train=9, n_val=3, size_px=96, seed=3)
    out = materialise_paper_dataset(src, tmp_path / "paper", seed=0)
    cfg = load_data_config(out)
    # 12 originals -> 9 train + 27 augmented copies; 3 validation originals; their 9 copies held out
    assert (len(cfg.train), len(cfg.val)) == (36, 3)
    assert len(list((tmp_path / "paper" / "images" / "val_aug").iterdir())) == 9
    train_stems = {p.stem.split("_")[0] for p in cfg.train}
    val_stems = {p.stem for p in cfg.val}
    assert not train_stems & val_stems  # no copy of a validation image trains
    with open(tmp_path / "paper" / "manifest.csv") as f:
        rows = list(csv.DictReader(f))
    ops = [r["op"] for r in rows]
    assert ops.count("original") == 12 and ops.count("bright") == ops.count("rot") == ops.count("contrast") == 12
    for r in rows:
        if r["op"] == "bright":
            assert 0.65 <= float(r["param"]) <= 1.2
        if r["op"] == "rot":
            assert -30 <= float(r["param"]) <= 30
    # brightness and contrast keep the labels; every image has a label file
    for p in cfg.train:
        assert label_path(p).exists()
    some = next(p for p in cfg.train if p.stem.endswith("_bright"))
    orig = some.with_name(some.stem.replace("_bright", "") + some.suffix)
    assert np.array_equal(read_labels(label_path(some), 4), read_labels(label_path(orig), 4))
