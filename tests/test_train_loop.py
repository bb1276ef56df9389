"""The training CLI end to end on a tiny synthetic set: outputs, a kill and --resume, `applepheno val`."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest
import torch

from applepheno.cli import main
from applepheno.train.model import load_checkpoint
from applepheno.train.toydata import make_toy_dataset
from applepheno.train.train import RESULT_COLUMNS, append_result

FAST = ["--imgsz", "64", "--variant", "n", "--workers", "0", "--batch", "2", "--no-cache"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def epochs_in(results_csv: Path) -> list[int]:
    with open(results_csv) as f:
        return [int(r["epoch"]) for r in csv.DictReader(f)]


def test_missing_data_yaml_is_a_one_line_user_error(tmp_path, capsys):
    assert main(["train", "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no data.yaml" in err and str(tmp_path) in err


def test_train_outputs_then_val_cli(tmp_path, capsys):
    data = make_toy_dataset(tmp_path / "toy", n_train=4, n_val=2, size_px=64, seed=0).parent
    rc = main(["train", "--data", str(data), "--epochs", "2", *FAST, "--project", str(tmp_path / "runs"),
               "--name", "a"])
    assert rc == 0
    run = tmp_path / "runs" / "a"
    for f in ("results.csv", "results.png", "PR_curve.png", "val_best.txt", "args.yaml", "weights/last.pt"):
        assert (run / f).is_file(), f
    assert epochs_in(run / "results.csv") == [0, 1]
    with open(run / "results.csv") as f:
        rows = list(csv.DictReader(f))
    # the per-class AP@0.5 columns average to the overall mAP@0.5 (classes without labels are nan and left out)
    for r in rows:
        aps = [float(r[f"AP_0.5/{n}"]) for n in ("fruit", "graft", "trunk", "whole_tree")]
        aps = [a for a in aps if a == a]
        assert aps and abs(sum(aps) / len(aps) - float(r["metrics/mAP_0.5"])) < 1e-4
    best = torch.load(run / "weights" / "best.pt", weights_only=True)
    assert best["optimizer"] is None and best["names"] == ["fruit", "graft", "trunk", "whole_tree"]
    assert next(iter(best["state_dict"].values())).dtype == torch.float16
    last = torch.load(run / "weights" / "last.pt", weights_only=True)
    assert last["epoch"] == 1 and last["optimizer"] is not None and last["ema"]["updates"] >= 1
    assert set(last) >= {"model_yaml", "state_dict", "names", "imgsz", "epoch", "best_fitness", "optimizer",
                         "ema", "train_args"}
    assert load_checkpoint(run / "weights" / "best.pt").imgsz == 64
    capsys.readouterr()
    assert main(["val", "--weights", str(run / "weights" / "best.pt"), "--data", str(data)]) == 0
    out = capsys.readouterr().out
    assert "AP50-95" in out and "NMS: conf>0.001, IoU 0.6" in out
    # the same name again gets a fresh numbered folder instead of overwriting
    assert main(["train", "--data", str(data), "--epochs", "1", *FAST, "--project", str(tmp_path / "runs"),
                 "--name", "a"]) == 0
    assert (tmp_path / "runs" / "a2" / "weights" / "last.pt").is_file()


def test_rect_training_records_its_input_and_validates_at_it(tmp_path, capsys):
    data = make_toy_dataset(tmp_path / "toy", n_train=2, n_val=1, size_px=128, seed=1).parent
    for img in (data / "images").rglob("*.png"):  # make the photos portrait 3:4
        cv2.imwrite(str(img), cv2.resize(cv2.imread(str(img)), (96, 128)))
    rect = ["--imgsz", "128", "--variant", "n", "--workers", "0", "--batch", "2", "--no-cache", "--rect"]
    assert main(["train", "--data", str(data), "--epochs", "1", *rect, "--project", str(tmp_path / "runs"),
                 "--name", "r"]) == 0
    assert "input 128x96 (HxW)" in capsys.readouterr().out
    best = tmp_path / "runs" / "r" / "weights" / "best.pt"
    assert torch.load(best, weights_only=True)["input_hw"] == [128, 96]
    assert load_checkpoint(best).input_hw == (128, 96)
    assert main(["train", "--data", str(data), "--epochs", "1", *rect, "--hyp-set", "mosaic=1",
                 "--project", str(tmp_path / "runs"), "--name", "m"]) == 2
    assert "mosaic needs a square" in capsys.readouterr().err


def test_killed_run_resumes_without_gaps_or_repeats(tmp_path):
    data = make_toy_dataset(tmp_path / "toy", n_train=4, n_val=2, size_px=64, seed=1).parent
    run = tmp_path / "runs" / "k"
    cmd = [sys.executable, "-m", "applepheno", "train", "--data", str(data), "--epochs", "8", *FAST,
           "--project", str(tmp_path / "runs"), "--name", "k"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if (run / "results.csv").exists() and len(epochs_in(run / "results.csv")) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (run / "weights" / "last.pt").is_file()
    done = torch.load(run / "weights" / "last.pt", weights_only=True)["epoch"]
    assert done < 7, "the run finished before it could be killed"
    assert main(["train", "--resume", str(run / "weights" / "last.pt")]) == 0
    assert epochs_in(run / "results.csv") == list(range(8))
    assert torch.load(run / "weights" / "last.pt", weights_only=True)["epoch"] == 7


def test_mixed_precision_choice():
    from applepheno.errors import UserError
    from applepheno.train.train import autocast_dtype, cpu_has_native_bf16

    cpu = torch.device("cpu")
    assert autocast_dtype("off", cpu) is None
    assert autocast_dtype("bf16", cpu) is torch.bfloat16
    # auto on a CPU: bf16 only where the CPU computes it natively, else plain fp32 (emulated bf16 is slower)
    assert autocast_dtype("auto", cpu) is (torch.bfloat16 if cpu_has_native_bf16() else None)
    assert autocast_dtype("auto", torch.device("cuda", 0)) is torch.float16
    with pytest.raises(UserError, match="needs CUDA"):
        autocast_dtype("fp16", cpu)
    with pytest.raises(UserError, match="expected auto"):
        autocast_dtype("fp8", cpu)


def test_bf16_channels_last_step_matches_fp32_closely():
    """The CPU fast path (bf16 autocast, channels-last) computes the same loss as plain fp32, to bf16 precision."""
    from applepheno.train.loss import YoloLoss
    from applepheno.train.model import Model
    from applepheno.train.train import DEFAULT_HYP, load_hyp

    torch.manual_seed(0)
    model = Model(None, nc=4, variant="n", verbose=False).eval()
    hyp = load_hyp(str(DEFAULT_HYP), {})
    loss_fn = YoloLoss(model.anchors_grid, 4, hyp, 128)
    x = torch.rand(2, 3, 128, 128)
    targets = torch.tensor([[0, 0, 0.5, 0.5, 0.2, 0.3], [1, 2, 0.3, 0.6, 0.1, 0.5]])
    with torch.no_grad():
        ref, _ = loss_fn([r.float() for r in model(x)], targets)
    fast = model.to(memory_format=torch.channels_last)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        raw = fast(x.contiguous(memory_format=torch.channels_last))
    got, _ = loss_fn([r.float() for r in raw], targets)
    assert abs(got.item() / ref.item() - 1.0) < 0.03


def test_results_csv_of_an_older_run_keeps_its_width_on_resume(tmp_path):
    path = tmp_path / "results.csv"
    old = [0.0] * len(RESULT_COLUMNS)
    append_result(path, old, RESULT_COLUMNS)  # a run from before the per-class columns
    append_result(path, [1, *old[1:], 0.5, 0.25], RESULT_COLUMNS + ["AP_0.5/a", "AP_0.5/b"])
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert [len(r) for r in rows] == [len(RESULT_COLUMNS)] * 3 and rows[2][0] == "1"


def test_anchor_scale_reaches_the_checkpoint(tmp_path):
    from applepheno.train.model import resolve_yaml

    data = make_toy_dataset(tmp_path / "toy", n_train=2, n_val=1, size_px=64, seed=0).parent
    assert main(["train", "--data", str(data), "--epochs", "1", *FAST, "--project", str(tmp_path / "runs"),
                 "--name", "s", "--anchor-scale", "2"]) == 0
    ckpt = torch.load(tmp_path / "runs" / "s" / "weights" / "last.pt", weights_only=True)
    assert ckpt["model_yaml"]["anchors"] == [[2 * a for a in row] for row in resolve_yaml(None)["anchors"]]
