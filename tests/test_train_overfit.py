"""A few hundred SGD steps on two synthetic images must fit them: mAP@0.5 > 0.9 on those images."""

import pytest
import torch

from applepheno.train.data import YoloDataset, batch_to_float, collate, load_data_config
from applepheno.train.loss import YoloLoss
from applepheno.train.model import Model
from applepheno.train.toydata import make_toy_dataset
from applepheno.train.train import DEFAULT_HYP, load_hyp, make_optimizer
from applepheno.train.val import evaluate, make_loader

IMGSZ = 128


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_overfit_two_images(tmp_path):
    torch.manual_seed(0)
    cfg = load_data_config(make_toy_dataset(tmp_path / "toy", n_train=2, size_px=IMGSZ, seed=1,
                                            objects=(2, 3), same_val=True))
    ds = YoloDataset(cfg.train, cfg.nc, IMGSZ)
    imgs, targets, _ = collate([ds[0], ds[1]])
    assert len(targets) >= 4
    model = Model(nc=cfg.nc, variant="n", names=cfg.names, verbose=False)
    hyp = load_hyp(DEFAULT_HYP)
    loss_fn = YoloLoss(model.anchors_grid, cfg.nc, hyp, IMGSZ)
    opt = make_optimizer(model, hyp, hyp["weight_decay"])
    x = batch_to_float(imgs, torch.device("cpu"))
    loader = make_loader(cfg.val, cfg.nc, IMGSZ, batch=2)
    model.train()
    first = None
    for _ in range(300):
        loss, _ = loss_fn(model(x), targets)
        first = first if first is not None else loss.item()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
    metrics, _ = evaluate(model, loader, torch.device("cpu"))
    assert loss.item() < 0.3 * first
    assert metrics.map50 > 0.9, metrics.ap50
    assert metrics.mr > 0.9
