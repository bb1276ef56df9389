"""Batches at orchard scale with real parts: a Dask LocalCluster of 2 worker processes, a local process pool,
workers and whole runs killed with SIGKILL, and honest counts for a pair that gives no phenotype."""

import csv
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from applepheno.cli import main
from applepheno.device import batch
from applepheno.device.capture.profiles import load_profile
from applepheno.sim.pairs import make_pair
from applepheno.sim.scene import Knobs

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "yolov5s-apple.yaml"
N_PAIRS = 3


@pytest.fixture(scope="module")
def pairs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pairs")
    for i in range(1, N_PAIRS + 1):
        make_pair(load_profile("realme-gt-neo2"), 91, i, out, 0.25, Knobs(), True, False)
    return out


@pytest.fixture(scope="module")
def cluster():
    """One LocalCluster of 2 worker processes (1 thread each) for the Dask tests: starting one costs seconds."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.CRITICAL) as c:
        yield c


@pytest.fixture(scope="module")
def reference(pairs, tmp_path_factory) -> Path:
    """The batch measured in this process, one tree after the other: what every other way must reproduce."""
    out = tmp_path_factory.mktemp("ref") / "results.csv"
    assert main(["measure", str(pairs), "--out", str(out), "--model", str(MODEL),
                 "--overlay", str(out.parent / "overlay")]) == 0
    return out


def _rows(csv_path: Path) -> list[dict]:
    with open(csv_path, newline="") as f:
        return list(csv.DictReader(f))


def _json_without_timings(path: Path) -> dict:
    d = json.loads(path.read_text())
    d.pop("timings_ms")
    return d


def _same_outputs(a: Path, b: Path) -> None:
    """results.csv and the fruit table byte for byte, per-tree JSON apart from timings, overlays byte for byte."""
    assert a.read_bytes() == b.read_bytes()
    assert (a.parent / "results_fruits.csv").read_bytes() == (b.parent / "results_fruits.csv").read_bytes()
    ja, jb = sorted((a.parent / "results_trees").glob("*.json")), sorted((b.parent / "results_trees").glob("*.json"))
    assert [p.name for p in ja] == [p.name for p in jb] and len(ja) == N_PAIRS
    for pa, pb in zip(ja, jb):
        assert _json_without_timings(pa) == _json_without_timings(pb), pa.name
    oa, ob = sorted((a.parent / "overlay").glob("*.jpg")), sorted((b.parent / "overlay").glob("*.jpg"))
    assert [p.name for p in oa] == [p.name for p in ob] and len(oa) == N_PAIRS
    for pa, pb in zip(oa, ob):
        assert pa.read_bytes() == pb.read_bytes(), pa.name


def _no_partial_files(out: Path) -> None:
    leftovers = [p for p in out.parent.rglob("*") if p.is_file() and p.name.startswith(".")]
    assert not leftovers, leftovers
    for p in (out.parent / "results_trees").glob("*.json"):
        json.loads(p.read_text())  # every record whole


def test_reference_rows_sorted_and_stamped(reference):
    rows = _rows(reference)
    assert [r["tree"] for r in rows] == sorted(r["tree"] for r in rows) and len(rows) == N_PAIRS
    assert all(r["status"] == "ok" for r in rows)
    manifest = json.loads((reference.parent / "results_manifest.json").read_text())
    record = json.loads((reference.parent / "results_trees" / f"{rows[0]['tree']}.json").read_text())
    assert record["batch"]["fingerprint"] == manifest["fingerprint"]
    assert record["batch"]["model_sha256"] == manifest["model_sha256"] and len(manifest["model_sha256"]) == 64


def test_dask_local_cluster_gives_identical_outputs(pairs, reference, cluster, tmp_path, capsys):
    out = tmp_path / "results.csv"
    rc = main(["measure", str(pairs), "--out", str(out), "--model", str(MODEL), "--overlay",
               str(tmp_path / "overlay"), "--dask", cluster.scheduler_address])
    assert rc == 0
    assert f"{N_PAIRS} of {N_PAIRS} trees measured, 0 unmeasured, 0 failed" in capsys.readouterr().out
    _same_outputs(reference, out)


def test_local_pool_with_a_killed_worker_finishes_the_set(pairs, reference, tmp_path):
    out = tmp_path / "results.csv"
    settings = batch.BatchSettings(model=str(MODEL), threads=1, overlay=True)
    killed = []

    def kill_first_worker(outcome: dict) -> None:
        if not killed:
            killed.append(outcome["pid"])
            os.kill(outcome["pid"], signal.SIGKILL)

    items = batch.unique_names(sorted(pairs.glob("tree_*")), lambda p: p.name)
    summary = batch.run_batch(items, settings, out, workers=2, overlay_dir=tmp_path / "overlay", progress=False,
                              on_outcome=kill_first_worker)
    assert killed and killed[0] != os.getpid()
    assert summary.measured == N_PAIRS and summary.failed == 0 and summary.not_run == 0
    _same_outputs(reference, out)
    _no_partial_files(out)


def test_dask_worker_killed_mid_batch(pairs, reference, cluster, tmp_path):
    out = tmp_path / "results.csv"
    settings = batch.BatchSettings(model=str(MODEL), threads=1, overlay=True)
    items = batch.unique_names(sorted(pairs.glob("tree_*")), lambda p: p.name)
    killed = []

    def kill_a_worker(outcome: dict) -> None:
        if not killed:
            killed.append(outcome["pid"])
            os.kill(outcome["pid"], signal.SIGKILL)  # its nanny starts a new one; the scheduler resends its tasks

    summary = batch.run_batch(items, settings, out, dask=cluster.scheduler_address,
                              overlay_dir=tmp_path / "overlay", progress=False, on_outcome=kill_a_worker)
    assert killed
    assert summary.measured == N_PAIRS and summary.failed == 0
    _same_outputs(reference, out)


def test_killed_run_resumes_to_the_complete_set(pairs, reference, tmp_path):
    """SIGKILL to the whole run (driver and workers) once a tree is recorded; the rerun measures only the rest."""
    out = tmp_path / "results.csv"
    cmd = [sys.executable, "-m", "applepheno", "measure", str(pairs), "--out", str(out), "--model", str(MODEL),
           "--overlay", str(tmp_path / "overlay"), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if list((out.parent / "results_trees").glob("*.json")):
                break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done_before = sorted(p.stem for p in (out.parent / "results_trees").glob("*.json"))
    assert 1 <= len(done_before) < N_PAIRS, "the kill came too late to test a resume"
    for p in (out.parent / "results_trees").glob("*.json"):
        json.loads(p.read_text())  # whole records only, even killed mid-batch
    if out.exists():  # a checkpoint may or may not have been written: either way it holds whole rows
        assert all(r["status"] for r in _rows(out))

    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    # (a file of device/'s measuring code edited between the two runs would rightly make the rerun redo all)
    assert f"{N_PAIRS} of {N_PAIRS} trees measured ({len(done_before)} by an earlier run)" in rerun.stdout, \
        (done_before, rerun.stdout)
    rows = _rows(out)
    assert len(rows) == len({r["tree"] for r in rows}) == N_PAIRS  # every tree exactly once
    _same_outputs(reference, out)
    _no_partial_files(out)


def test_rerun_skips_same_settings_and_redoes_changed_ones(pairs, reference, tmp_path, capsys):
    out = tmp_path / "results.csv"
    shutil.copytree(reference.parent, tmp_path, dirs_exist_ok=True)
    one = sorted(pairs.glob("tree_*"))[0]
    args = ["measure", str(one), "--out", str(out), "--model", str(MODEL), "--overlay", str(tmp_path / "overlay")]
    assert main(args) == 0
    assert "1 of 1 trees measured (1 by an earlier run)" in capsys.readouterr().out
    assert main(args + ["--force"]) == 0
    assert "1 of 1 trees measured, 0 unmeasured" in capsys.readouterr().out
    assert main(args + ["--conf", "0.3"]) == 0  # another option: another fingerprint, measured again
    assert "1 of 1 trees measured, 0 unmeasured" in capsys.readouterr().out
    record = json.loads((tmp_path / "results_trees" / f"{one.name}.json").read_text())
    assert record["batch"]["options"]["conf"] == 0.3


def test_pair_of_two_scenes_is_unmeasured_not_measured(pairs, tmp_path, capsys):
    good = sorted(pairs.glob("tree_*"))
    mismatched = tmp_path / "in" / "mismatched"
    mismatched.mkdir(parents=True)
    shutil.copy(good[0] / "main.jpg", mismatched / "main.jpg")
    shutil.copy(good[1] / "ultrawide.jpg", mismatched / "ultrawide.jpg")
    shutil.copytree(good[2], tmp_path / "in" / "good")
    out = tmp_path / "results.csv"
    rc = main(["measure", str(tmp_path / "in"), "--out", str(out), "--model", str(MODEL)])
    printed = capsys.readouterr()
    assert rc == 1  # not every tree measured: the exit code says so
    assert "1 of 2 trees measured, 1 unmeasured, 0 failed" in printed.out
    assert "mismatched: every match rejected" in printed.err
    rows = {r["tree"]: r for r in _rows(out)}
    assert rows["mismatched"]["status"] == "unmeasured" and rows["good"]["status"] == "ok"
    assert json.loads((tmp_path / "results_trees" / "mismatched.json").read_text())["status"] == "unmeasured"


def test_two_pairs_of_one_name_are_refused(pairs, tmp_path, capsys):
    for sub in ("a", "b"):
        shutil.copytree(sorted(pairs.glob("tree_*"))[0], tmp_path / sub / "tree_x")
    rc = main(["measure", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "r.csv"),
               "--model", str(MODEL)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "tree_x" in err


def test_cli_row_refinements_reach_the_pipeline():
    """--tree-top stereo-edge and --tree-base stereo-pixels are the stereo ends with their rows refined."""
    plain = batch.pipeline_options(batch.BatchSettings(model=str(MODEL)))
    assert (plain.refine_base, plain.measure.tree_top, plain.measure.top_fine) == (False, "stereo", "")
    refined = batch.pipeline_options(batch.BatchSettings(model=str(MODEL), tree_top="stereo-edge",
                                                         tree_base="stereo-pixels"))
    assert (refined.refine_base, refined.measure.tree_top, refined.measure.top_fine) == (True, "stereo", "edge")
    assert refined.measure.tree_base == "stereo"
    boxes = batch.pipeline_options(batch.BatchSettings(model=str(MODEL), tree_top="box", tree_base="box"))
    assert (boxes.refine_base, boxes.measure.tree_top, boxes.measure.tree_base) == (False, "box", "box")
