"""Dataset reading, letterbox and the online augmentation options."""

import numpy as np
import pytest

from applepheno.errors import UserError
from applepheno.train.data import YoloDataset, collate, label_path, letterbox, load_data_config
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
