"""Trees per minute of one batch run three ways: 1 local worker, 2 local workers, a 2-worker Dask LocalCluster.

    python -m applepheno.bench.batch_speed --pairs runs/batch20 --rounds 3 --out bench/results/batch_speed.txt

The pairs come from `applepheno sim pairs --trees 20 --out runs/batch20` (full-resolution Realme GT Neo2).
Each round runs the three ways one after the other on the same pairs into fresh folders (so a busy machine
weighs on all three alike); the figures are the medians over rounds. The Dask cluster is started before the
clock starts, as a campaign's cluster would already be running, and its workers restarted before each run,
so each way loads its detectors on the clock (the pool also starts its processes on it).
The results.csv of every run must be byte-identical: the bench fails otherwise. Workers import the code
afresh, so on a tree that others edit, run it from a clone (PYTHONPATH to a checkout whose applepheno/ links
device/, bench/, sim/ ...), as bench/results/batch_speed.txt says it was.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from applepheno.bench.harness import OtherLoad, machine_info
from applepheno.device import batch
from applepheno.device.capture.pair import find_pairs

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "models" / "yolov5s-apple.yaml"
WAYS = ("1 local worker", "2 local workers", "Dask LocalCluster, 2 workers")


def _one_run(way: str, items, out_csv: Path, scheduler: str | None) -> tuple[float, float, batch.BatchSummary]:
    if way == WAYS[0]:
        settings, kw = batch.BatchSettings(model=str(MODEL), threads=2), {"workers": 1}
    elif way == WAYS[1]:
        settings, kw = batch.BatchSettings(model=str(MODEL), threads=1), {"workers": 2}
    else:
        settings, kw = batch.BatchSettings(model=str(MODEL), threads=1), {"dask": scheduler}
    if way == WAYS[0]:
        batch._LOCAL.tools = None  # load the detector on the clock, as the other two ways do
    t0 = time.perf_counter()
    first: list[float] = []

    def stamp(outcome: dict) -> None:
        if not first:
            first.append(time.perf_counter() - t0)

    summary = batch.run_batch(items, settings, out_csv, progress=False, on_outcome=stamp, **kw)
    return time.perf_counter() - t0, first[0], summary


def _flags() -> list[str]:
    from applepheno.device.detect.cpu import ISA_FLAGS, cpu_flags

    return cpu_flags(("fma", *ISA_FLAGS))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=Path, default=REPO / "runs" / "batch20")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    from distributed import Client, LocalCluster

    items = batch.unique_names(find_pairs(args.pairs), lambda p: p.name)
    if not items:
        print(f"{args.pairs}: no pairs; render them with `applepheno sim pairs --trees 20 --out {args.pairs}`",
              file=sys.stderr)
        return 2
    walls: dict[str, list[float]] = {w: [] for w in WAYS}
    firsts: dict[str, list[float]] = {w: [] for w in WAYS}
    per_tree: dict[str, list[float]] = {w: [] for w in WAYS}
    rss: dict[str, float] = {w: 0.0 for w in WAYS}
    loads: list[float] = []
    csv_bytes: set[bytes] = set()
    code0 = batch.runtime_sha256()  # a tree edited under the bench changes results: say so
    tmp = Path(tempfile.mkdtemp(prefix="batch_speed_"))
    try:
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                          silence_logs=logging.ERROR) as cluster:
            for r in range(args.rounds):
                for way in WAYS:
                    if way == WAYS[2]:
                        # fresh worker processes (off the clock): each run loads its detectors on the clock
                        with Client(cluster) as client:
                            client.restart()
                    out_csv = tmp / f"r{r}_{WAYS.index(way)}" / "results.csv"
                    with OtherLoad() as load:
                        wall, t_first, s = _one_run(way, items, out_csv, cluster.scheduler_address)
                    loads.append(load.cores)
                    if s.measured + s.unmeasured != len(items):
                        raise SystemExit(f"{way}: {s.line()}")
                    walls[way].append(wall)
                    firsts[way].append(t_first)
                    per_tree[way].extend(s.worker_seconds)
                    rss[way] = max(rss[way], s.peak_worker_rss_mb)
                    csv_bytes.add(out_csv.read_bytes())
                    print(f"round {r + 1} {way}: {wall:.1f} s, {s.line()}", file=sys.stderr)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    info = machine_info()
    n = len(items)
    med = {w: statistics.median(walls[w]) for w in WAYS}
    # after the first tree: the start-up (process spawn for the pool, detector loads for all) left out
    steady = {w: statistics.median(a - b for a, b in zip(walls[w], firsts[w])) for w in WAYS}
    lines = [
        f"batch speed: {n} pairs from {args.pairs} (full-resolution Realme GT Neo2 renders), "
        f"{args.rounds} rounds, medians",
        f"CPU: {info['cpu']}, {info['usable_cores']} usable cores, ISA flags: {' '.join(_flags())}",
        f"other processes kept {statistics.median(loads):.2f} cores busy (median over runs; max {max(loads):.2f}): "
        "the machine is shared, so every figure runs high",
        "",
        f"{'way':<32}{'wall s':>9}{'trees/min':>11}{'1st tree s':>12}{'after 1st s':>13}{'s/tree (worker)':>17}"
        f"{'peak RSS MiB/worker':>21}",
    ]
    for w in WAYS:
        lines.append(f"{w:<32}{med[w]:>9.1f}{n / med[w] * 60:>11.1f}{statistics.median(firsts[w]):>12.1f}"
                     f"{steady[w]:>13.1f}{statistics.median(per_tree[w]):>17.2f}"
                     f"{rss[w]:>21.0f}")
    overhead = (med[WAYS[2]] - med[WAYS[1]]) / med[WAYS[1]] * 100
    overhead_steady = (steady[WAYS[2]] - steady[WAYS[1]]) / steady[WAYS[1]] * 100
    lines += [
        "",
        f"Dask overhead against the local pool: {overhead:+.1f} % of the pool's wall time; "
        f"{overhead_steady:+.1f} % after each one's first tree (start-up left out)",
        f"speed-up of 2 local workers over 1: {med[WAYS[0]] / med[WAYS[1]]:.2f}x",
        f"results.csv byte-identical across all {len(WAYS) * args.rounds} runs: {len(csv_bytes) == 1}",
        "1 local worker: the detector on 2 threads in this process; 2 workers: 1 thread each. RSS of the "
        "1-worker way is this bench process (Dask client included); of the others, the worker processes.",
        f"code measured: {Path(batch.__file__).parent} (measuring code sha256 {batch.runtime_sha256()[:12]}, "
        f"unchanged during the bench: {batch.runtime_sha256() == code0})",
        "command: python -m applepheno.bench.batch_speed " + " ".join(argv if argv is not None else sys.argv[1:]),
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        from applepheno.device.measure.results import write_atomic

        write_atomic(args.out, text)
    return 0 if len(csv_bytes) == 1 else 1


if __name__ == "__main__":
    sys.exit(main())
