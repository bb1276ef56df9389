"""Dataset reading, letterbox and the online augmentation options."""

import cv2
import numpy as np
import pytest

from applepheno.errors import UserError
from applepheno.train.data import YoloDataset, collate, input_shape, label_path, letterbox, load_data_config
from applepheno.train.toydata import make_toy_dataset


def test_label_path_rule(tmp_path):
    img = tmp_path / "images" / "train" / "a.b.jpg"
    assert label_path(img) == tmp_path / "labels" / "train" / "a.b.txt"


def test_letterbox_keeps_aspect_and_centres():
    img = np.zeros((100, 200, 3), np.uint8)
    out, r, (px, py) = letterbox(img, 64)
    assert out.shape == (64, 64, 3) and r == pytest.approx(0.32) and (px, py) == (0, 16)
    assert (out[:16] == 114).all() and (out[16:48] == 0).all()


def test_bad_datasets_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="no data.yaml"):
        load_data_config(tmp_path)
    (tmp_path / "data.yaml").write_text("names: [a]\ntrain: images/train\nval: images/val\n")
    with pytest.raises(UserError, match="does not exist"):
        load_data_config(tmp_path)
    (tmp_path / "images" / "train").mkdir(parents=True)
    (tmp_path / "images" / "val").mkdir(parents=True)
    with pytest.raises(UserError, match="holds no images"):
        load_data_config(tmp_path)


def test_samples_and_collate(tmp_path):
    cfg = load_data_config(make_toy_dataset(tmp_path, n_train=3, n_val=1, size_px=96, seed=2))
    ds = YoloDataset(cfg.train, cfg.nc, imgsz=64)
    img, lab, _ = ds[0]
    assert img.shape == (3, 64, 64) and lab.shape[1] == 6
    imgs, targets, paths = collate([ds[0], ds[1], ds[2]])
    assert imgs.shape == (3, 3, 64, 64) and len(paths) == 3
    assert targets[:, 0].tolist() == sorted(targets[:, 0].tolist()) and set(targets[:, 0].tolist()) <= {0, 1, 2}
    # the labels, scaled from 96 to 64 px, are the file's normalised values (square images: no padding)
    raw = np.loadtxt(label_path(cfg.train[0]), ndmin=2)
    assert np.allclose(lab[:, 1:].numpy(), raw, atol=1e-5)


def test_online_flip_and_mosaic_keep_boxes_on_their_objects(tmp_path):
    cfg = load_data_config(make_toy_dataset(tmp_path, n_train=4, n_val=1, size_px=64, seed=4))
    plain = YoloDataset(cfg.train, cfg.nc, 64)
    flipped = YoloDataset(cfg.train, cfg.nc, 64, augment=True, hyp={"fliplr": 1.0})
    for i in range(4):
        (a, la, _), (b, lb, _) = plain[i], flipped[i]
        assert np.array_equal(a.numpy()[:, :, ::-1], b.numpy())
        assert np.allclose(lb[:, 2].numpy(), 1 - la[:, 2].numpy(), atol=1e-6)
    mosaic = YoloDataset(cfg.train, cfg.nc, 64, augment=True, hyp={"mosaic": 1.0}, seed=3)
    img, lab, _ = mosaic[0]
    assert img.shape == (3, 64, 64) and len(lab) > 0
    xywh = lab[:, 2:].numpy()
    assert (xywh[:, :2] - xywh[:, 2:] / 2 >= -1e-6).all() and (xywh[:, :2] + xywh[:, 2:] / 2 <= 1 + 1e-6).all()
    # each box centre sits on a shape (the toy background is grey noise, shapes are saturated colours)
    hsv_sat = img.numpy().max(0).astype(int) - img.numpy().min(0).astype(int)
    for x, y, _, _ in xywh:
        assert hsv_sat[min(int(y * 64), 63), min(int(x * 64), 63)] > 60


def test_rect_input_keeps_the_photo_aspect_and_its_labels(tmp_path):
    # portrait 3:4 photos: the rect input is 64 x 48 (no padding), labels normalised to that rectangle
    root = tmp_path / "ds"
    for sub in ("images/train", "labels/train", "images/val", "labels/val"):
        (root / sub).mkdir(parents=True)
    rng = np.random.default_rng(5)
    img = rng.integers(0, 60, (128, 96, 3), dtype=np.uint8)
    img[20:60, 10:40] = (0, 0, 255)  # one red object, x 10-40 of 96, y 20-60 of 128
    cv2.imwrite(str(root / "images/train/a.png"), img)
    cv2.imwrite(str(root / "images/val/a.png"), img)
    row = f"0 {25 / 96:.6f} {40 / 128:.6f} {30 / 96:.6f} {40 / 128:.6f}\n"
    (root / "labels/train/a.txt").write_text(row)
    (root / "labels/val/a.txt").write_text(row)
    (root / "data.yaml").write_text(f"path: {root}\ntrain: images/train\nval: images/val\nnames: [a]\n")
    cfg = load_data_config(root)
    assert input_shape(64, False) == (64, 64)
    shape = input_shape(64, True, cfg.train[0], stride=16)
    assert shape == (64, 48)
    ds = YoloDataset(cfg.train, cfg.nc, 64, shape=shape)
    x, lab, _ = ds[0]
    assert x.shape == (3, 64, 48)
    assert np.allclose(lab[0, 2:].numpy(), [float(v) for v in row.split()[1:]], atol=1e-5)
    # the box, mapped to input px, covers the red patch (RGB: red is channel 0)
    cx, cy, w, h = lab[0, 2:].numpy() * np.array([48, 64, 48, 64])
    red = x.numpy()[0].astype(int) - x.numpy()[2].astype(int) > 100
    ys, xs = np.nonzero(red)
    assert abs(xs.min() - (cx - w / 2)) <= 1 and abs(xs.max() + 1 - (cx + w / 2)) <= 1
    assert abs(ys.min() - (cy - h / 2)) <= 1 and abs(ys.max() + 1 - (cy + h / 2)) <= 1
    # a horizontal flip mirrors x about the rectangle's own width
    flipped = YoloDataset(cfg.train, cfg.nc, 64, augment=True, hyp={"fliplr": 1.0}, shape=shape)[0]
    assert flipped[0].shape == (3, 64, 48)
    assert np.allclose(flipped[1][0, 2].numpy(), 1 - lab[0, 2].numpy(), atol=1e-6)
    with pytest.raises(UserError, match="mosaic needs a square"):
        YoloDataset(cfg.train, cfg.nc, 64, augment=True, hyp={"mosaic": 1.0}, shape=shape)
    with pytest.raises(UserError, match="long side"):
        YoloDataset(cfg.train, cfg.nc, 64, shape=(32, 32))
