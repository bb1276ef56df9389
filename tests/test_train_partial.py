"""Partly labelled images (data.yaml `partial_labels`): which classes an image covers, the loss that does not
call an unlabelled class background, validation that neither credits nor blames it, and the mixed set builder."""

import numpy as np
import pytest
import torch
import yaml

from applepheno.errors import UserError
from applepheno.train.data import YoloDataset, collate, label_path, load_data_config, read_labels
from applepheno.train.loss import YoloLoss
from applepheno.train.mix import build_mix, window
from applepheno.train.model import Model
from applepheno.train.toydata import make_toy_dataset
from applepheno.train.train import DEFAULT_HYP, TrainConfig, load_hyp, train
from applepheno.train.val import NmsSettings, make_loader, predictions

pytestmark = pytest.mark.usefixtures("one_torch_thread")
FRUIT, GRAFT, TRUNK, TREE = range(4)


def _partial_yaml(tmp_path, entry):
    yaml_path = make_toy_dataset(tmp_path / "toy", n_train=3, n_val=2, size_px=64, seed=3)
    cfg = yaml.safe_load(yaml_path.read_text())
    cfg["partial_labels"] = entry
    yaml_path.write_text(yaml.safe_dump(cfg))
    return yaml_path


def test_partial_labels_mark_only_their_folder(tmp_path):
    cfg = load_data_config(_partial_yaml(tmp_path, {"images/val": ["fruit", 2]}))
    ds = YoloDataset(cfg.val, cfg.nc, 64, cache=False, partial=cfg.partial)
    assert ds.labelled.tolist() == [[True, False, True, False]] * 2
    train = YoloDataset(cfg.train, cfg.nc, 64, cache=False, partial=cfg.partial)
    assert train.labelled.all()
    _, _, paths = collate([ds[1], ds[0]])
    assert ds.labelled_mask(paths).tolist() == [[True, False, True, False]] * 2
    with pytest.raises(UserError, match="unknown class 'apple'"):
        load_data_config(_partial_yaml(tmp_path / "b", {"images/val": ["apple"]}))
    with pytest.raises(UserError, match="mosaic"):
        YoloDataset(cfg.val, cfg.nc, 64, augment=True, hyp={"mosaic": 1.0}, cache=False, partial=cfg.partial)


def test_a_folder_of_symlinks_is_named_where_the_links_are(tmp_path):
    yaml_path = make_toy_dataset(tmp_path / "src", n_train=2, n_val=1, size_px=64, seed=1)
    src = load_data_config(yaml_path)
    link_dir = tmp_path / "mix" / "images" / "train" / "real"
    link_dir.mkdir(parents=True)
    for f in src.train:
        (link_dir / f.name).symlink_to(f)
    (tmp_path / "mix" / "data.yaml").write_text(yaml.safe_dump({
        "path": str(tmp_path / "mix"), "train": "images/train", "val": "images/train",
        "names": ["fruit", "graft", "trunk", "whole_tree"], "partial_labels": {"images/train/real": ["fruit"]}}))
    cfg = load_data_config(tmp_path / "mix")
    ds = YoloDataset(cfg.train, cfg.nc, 64, cache=False, partial=cfg.partial)
    assert ds.labelled.tolist() == [[True, False, False, False]] * 2


def _one_cell_maps(model, cls_logits):
    """Head maps of a 128 px input that are background everywhere except one confident P4 cell."""
    with torch.no_grad():
        raw = [torch.full_like(r, -6.0) for r in model(torch.zeros(1, 3, 128, 128))]
    p = raw[1].view(1, 3, 9, 8, 8)
    p[0, 0, 4, 3, 3] = 6.0  # objectness of anchor 0, cell (3, 3)
    p[0, 0, 5:, 3, 3] = torch.tensor(cls_logits)
    return raw


@pytest.fixture(scope="module")
def tiny():
    torch.manual_seed(0)
    model = Model(nc=4, variant="n", verbose=False)
    return model, YoloLoss(model.anchors_grid, 4, load_hyp(DEFAULT_HYP), imgsz=128)


def test_an_unlabelled_class_is_not_trained_as_background(tiny):
    model, loss = tiny
    no_targets = torch.zeros((0, 6))
    fruit_only = torch.tensor([[True, False, False, False]])
    reads_trunk = _one_cell_maps(model, [-6.0, -6.0, 6.0, -6.0])
    full = loss(reads_trunk, no_targets)[1][1].item()
    partial = loss(reads_trunk, no_targets, fruit_only)[1][1].item()
    # the confident trunk cell dominates the full loss; on a fruit-only image it costs (almost) nothing
    assert partial < 0.2 * full
    # a confident cell that reads as fruit is a false fruit there: its weight is the full image's 1
    reads_fruit = _one_cell_maps(model, [6.0, -6.0, -6.0, -6.0])
    p = reads_fruit[1].view(1, 3, 9, 8, 8).permute(0, 1, 3, 4, 2)
    weight = loss.background_weight(p, fruit_only)
    assert weight[0, 0, 3, 3].item() > 0.99
    # cells with no class preference count by the labelled classes' share of the belief (1 of 4 here)
    assert weight[0, 1, 0, 0].item() == pytest.approx(0.25, abs=1e-4)
    assert loss(reads_fruit, no_targets, fruit_only)[1][1].item() > 5 * partial
    # a fully labelled image is the plain loss, bit for bit
    everything = torch.ones((1, 4), dtype=torch.bool)
    assert torch.equal(loss(reads_trunk, no_targets, everything)[1], loss(reads_trunk, no_targets)[1])


def test_a_labelled_box_stays_a_positive_on_a_partial_image(tiny):
    model, loss = tiny
    reads_trunk = _one_cell_maps(model, [-6.0, -6.0, 6.0, -6.0])
    # a fruit target on the confident cell: it is trained towards fruit (class loss) whatever it reads as
    target = torch.tensor([[0, FRUIT, 3.5 / 8, 3.5 / 8, 0.1, 0.12]])
    fruit_only = torch.tensor([[True, False, False, False]])
    parts_partial = loss(reads_trunk, target, fruit_only)[1].tolist()
    parts_full = loss(reads_trunk, target)[1].tolist()
    assert parts_partial[2] == pytest.approx(parts_full[2]) and parts_partial[2] > 0
    assert parts_partial[0] == pytest.approx(parts_full[0])


def test_validation_drops_detections_of_uncovered_classes(tmp_path):
    cfg = load_data_config(_partial_yaml(tmp_path, {"images/val": ["fruit"]}))
    torch.manual_seed(1)
    model = Model(nc=4, variant="n", verbose=False).eval()
    nms = NmsSettings(conf_thres=0.0001, trunk_stack=None)
    full = make_loader(cfg.val, cfg.nc, 64, 2)
    part = make_loader(cfg.val, cfg.nc, 64, 2, partial=cfg.partial)
    dets_full = np.concatenate([d for _, _, pairs in predictions(model, full, torch.device("cpu"), nms)
                                for d, _ in pairs])
    dets_part = np.concatenate([d for _, _, pairs in predictions(model, part, torch.device("cpu"), nms)
                                for d, _ in pairs])
    assert (dets_full[:, 5] != FRUIT).any()  # an untrained model guesses every class
    assert len(dets_part) and (dets_part[:, 5] == FRUIT).all()
    assert len(dets_part) == int((dets_full[:, 5] == FRUIT).sum())


def test_window_keeps_the_deployed_scale_and_drops_the_tree():
    labels = np.array([[TREE, 0.5, 0.5, 0.5, 0.8],
                       [FRUIT, 0.5, 0.4, 0.02, 0.015],  # inside any window centred near the tree's middle
                       [TRUNK, 0.5, 0.85, 0.03, 0.1]], np.float32)
    (x0, y0), rows = window(labels, (960, 1280), 640, TREE, np.random.default_rng(0))
    assert 0 <= x0 <= 320 and 0 <= y0 <= 640
    assert TREE not in rows[:, 0]
    fruit = rows[rows[:, 0] == FRUIT]
    if len(fruit):  # same size in px as in the photo: no resampling
        assert fruit[0, 3] * 640 == pytest.approx(0.02 * 960, abs=0.01)
        assert fruit[0, 1] * 640 + x0 == pytest.approx(0.5 * 960, abs=0.01)
    # a box mostly outside the window is dropped, not kept as a sliver
    edge = np.array([[TREE, 0.5, 0.5, 1.0, 1.0], [FRUIT, 0.5, 0.5, 0.02, 0.015]], np.float32)
    for seed in range(20):
        (x0, y0), rows = window(edge, (960, 1280), 640, TREE, np.random.default_rng(seed))
        cx, cy = 480 - x0, 640 - y0
        inside = 0 < cx < 640 and 0 < cy < 640
        assert len(rows) == (1 if inside else 0) or (abs(cx) < 10 or abs(cx - 640) < 10
                                                     or abs(cy) < 10 or abs(cy - 640) < 10)


def test_build_mix_sources_and_partial_labels(tmp_path):
    sim = make_toy_dataset(tmp_path / "sim", n_train=6, n_val=2, size_px=160, seed=5)
    real = make_toy_dataset(tmp_path / "real", n_train=3, n_val=2, size_px=96, seed=6, nc=1)
    cfg = yaml.safe_load(real.read_text())
    cfg["names"] = ["apple"]
    real.write_text(yaml.safe_dump(cfg))
    data_yaml = build_mix(sim.parent, real.parent, tmp_path / "mix", tile_px=96, seed=0, progress=False)
    mix = load_data_config(data_yaml)
    sources = sorted(p.parent.name for p in mix.train)
    assert sources.count("real") == 3 and sources.count("sim_tile") == 3 and sources.count("sim_view") == 3
    ds = YoloDataset(mix.train, mix.nc, 96, cache=False, partial=mix.partial)
    for f, row in zip(ds.files, ds.labelled):
        expect = {"real": [1, 0, 0, 0], "sim_tile": [1, 1, 1, 0], "sim_view": [1, 1, 1, 1]}[f.parent.name]
        assert row.astype(int).tolist() == expect
    real_labels = [read_labels(label_path(f), mix.nc) for f in mix.train if f.parent.name == "real"]
    assert all((lab[:, 0] == FRUIT).all() for lab in real_labels)
    # two looks mixed: every image of both, none overwritten though their file names repeat
    sim2 = make_toy_dataset(tmp_path / "sim2", n_train=4, n_val=2, size_px=160, seed=7)
    both = load_data_config(build_mix([sim.parent, sim2.parent], real.parent, tmp_path / "mix3", tile_px=96,
                                      seed=0, progress=False))
    kinds = sorted(p.parent.name for p in both.train)
    assert kinds.count("sim_tile") == 5 and kinds.count("sim_view") == 5 and len(both.val) == 2 + 2 + 2
    assert {p.name.split("_")[0] for p in both.train if p.parent.name != "real"} == {"sim", "sim2"}
    other = yaml.safe_load(sim2.read_text())
    other["names"] = ["fruit", "graft", "trunk", "tree"]
    sim2.write_text(yaml.safe_dump(other))
    with pytest.raises(UserError, match="differ"):
        build_mix([sim.parent, sim2.parent], real.parent, tmp_path / "mix4", tile_px=96, progress=False)
    # a held-out look is refused, as sim/dataset.py marks it, by the mix and by training
    cfg = yaml.safe_load(sim.read_text())
    cfg["applepheno"] = {"style": "heldout", "for_training": False}
    sim.write_text(yaml.safe_dump(cfg))
    with pytest.raises(UserError, match="for_training: false"):
        build_mix(sim.parent, real.parent, tmp_path / "mix2", tile_px=96, progress=False)
    with pytest.raises(UserError, match="style heldout"):
        train(TrainConfig(data=str(sim), epochs=1, imgsz=64, project=str(tmp_path / "runs"), workers=0))
