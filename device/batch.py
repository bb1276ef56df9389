"""Batches of pairs: in this process, on a pool of local processes, or on an existing Dask cluster; resumable.

The same function (`measure_item`) measures one pair wherever it runs and hands back the result, the overlay's
JPEG bytes and the worker's peak memory; only the driver writes files, each to a temporary name and then renamed,
so a crash, a kill or a lost worker leaves whole files or none. A tree's JSON is its commit record: it carries a
fingerprint of the model files, the calibration file and the options, and a rerun over the same output skips
the trees whose JSON has the current fingerprint. results.csv is rebuilt from those records, sorted by tree
name, when a run resumes, every `checkpoint_s` while it runs and at the end, so it is the same file however the
work was spread and a killed run loses only the trees in flight.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from applepheno import __version__
from applepheno.device.measure import results as res
from applepheno.errors import UserError

if TYPE_CHECKING:
    from applepheno.device.pipeline import PipelineOptions

Item = Path | tuple[str, str]


@dataclass(frozen=True)
class BatchSettings:
    """Everything a worker needs to measure a pair, picklable, the same on every worker."""

    model: str
    backend: str = "ncnn"
    int8: str | None = None
    threads: int = 2  # detector threads per worker: they do not change the results
    conf: float = 0.25
    nms: str | None = None
    trunk_stack: str = "raw"
    mode: str = "fast"
    trunk_method: str = "box-solve"
    tree_depth: str = "trunk"
    tree_top: str = "stereo"
    tree_base: str = "stereo"
    depth_check: bool = True
    graft_width: str = "narrower"
    ground_posture: bool = True
    centre_stem: bool = True
    fruit_size: str = "outline"
    calib: str | None = None
    self_calibrate: bool = False
    use_capture: bool = True
    phone: str | None = None
    baseline_mm: float | None = None
    overlay: bool = False

    def result_options(self) -> dict:
        """The settings that can change a result (threads and whether an overlay is drawn cannot)."""
        d = asdict(self)
        for k in ("threads", "overlay", "model", "int8", "calib"):
            d.pop(k)
        return d


def _sha256(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode() + b"\0")
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def model_files(model: str | Path) -> list[Path]:
    """The sidecar and the weight files it names that exist (the fp32 .bin may be left out of a checkout)."""
    import yaml

    from applepheno.device.detect.detector import find_sidecar

    side = find_sidecar(model)
    meta = yaml.safe_load(side.read_text()) or {}
    files = meta.get("files") or {}
    named = sorted({side.parent / str(v) for v in files.values()} if isinstance(files, dict) else set())
    return [side] + [p for p in named if p.is_file()]


MEASURING_CODE = ("capture", "stereo", "detect", "measure", "pipeline.py", "geometry.py")  # under device/


def runtime_sha256() -> str:
    """A hash of the code that measures (device/'s stages, not its CLI, batch or report): a change there can
    change every result, and the package version is not bumped for each one."""
    root = Path(__file__).resolve().parent
    files = [root / part for part in MEASURING_CODE if part.endswith(".py")]
    files += [f for part in MEASURING_CODE if not part.endswith(".py") for f in (root / part).rglob("*.py")]
    h = hashlib.sha256()
    for p in sorted(files):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def fingerprint(settings: BatchSettings) -> dict:
    """What decides a tree's result, with one hash over all of it: same fingerprint, same result."""
    model = settings.int8 or settings.model
    fp = {
        "applepheno": __version__,
        "runtime_sha256": runtime_sha256(),
        "model_sha256": _sha256(model_files(model)),
        "calibration_sha256": _sha256([Path(settings.calib)]) if settings.calib else None,
        # a profile given as a YAML path: its content decides the geometry, not its name
        "phone_sha256": _sha256([Path(settings.phone)]) if settings.phone and Path(settings.phone).is_file() else None,
        "options": settings.result_options(),
    }
    fp["fingerprint"] = hashlib.sha256(json.dumps(fp, sort_keys=True).encode()).hexdigest()[:16]
    return fp


# --- the worker side -------------------------------------------------------------------------------------------

_LOCAL = threading.local()  # one detector per worker thread: a Dask worker may run several tasks at once


def pipeline_options(settings: BatchSettings) -> PipelineOptions:
    """The pipeline's options for these settings (the CLI's --tree-top stereo-edge and --tree-base stereo-pixels
    are the stereo top and base with their rows refined)."""
    from applepheno.device.measure.phenotypes import MeasureOptions
    from applepheno.device.measure.target import AGREE_RANGE
    from applepheno.device.pipeline import PipelineOptions

    calibration = None
    if settings.calib:
        from applepheno.device.stereo.calibration import load_calibration

        calibration = load_calibration(settings.calib)
    return PipelineOptions(mode=settings.mode, use_capture=settings.use_capture, calibration=calibration,
                           self_calibrate=settings.self_calibrate,
                           target_agree_range=AGREE_RANGE if settings.depth_check else None,
                           ground_posture=settings.ground_posture, centre_stem=settings.centre_stem,
                           one_stem=settings.centre_stem, refine_base=settings.tree_base == "stereo-pixels",
                           measure=MeasureOptions(trunk_method=settings.trunk_method, tree_depth=settings.tree_depth,
                                                  graft_width=settings.graft_width,
                                                  tree_top=settings.tree_top.removesuffix("-edge"),
                                                  top_fine="edge" if settings.tree_top == "stereo-edge" else "",
                                                  tree_base=settings.tree_base.removesuffix("-pixels"),
                                                  fruit_size=settings.fruit_size))


def worker_tools(settings: BatchSettings):
    """The detector and pipeline options for these settings, built once per worker (thread) and kept."""
    cached = getattr(_LOCAL, "tools", None)
    if cached is not None and cached[0] == settings:
        return cached[1], cached[2]
    from applepheno.device.detect.detector import load_detector

    if settings.int8:
        from applepheno.device.detect.int8 import load_int8_detector

        detector = load_int8_detector(settings.int8, threads=settings.threads, conf_thres=settings.conf)
    else:
        detector = load_detector(settings.model, backend=settings.backend, threads=settings.threads,
                                 conf_thres=settings.conf)
    if settings.nms is not None:
        detector.merge_nms = settings.nms == "merge"
    if settings.trunk_stack == "retile":
        from applepheno.device.detect.trunk_stack import TrunkStackSettings

        # One box per section: the alternative lattices only help validation's ranking.
        detector.trunk_stack = TrunkStackSettings(alternate=0.0)
    opts = pipeline_options(settings)
    _LOCAL.tools = (settings, detector, opts)
    return detector, opts


def _peak_rss_mb() -> float:
    """This process's peak resident memory. VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the parent
    through fork and exec, so a spawned worker would report its parent's peak."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def _overlay_jpeg(result, d: dict) -> bytes:
    import cv2

    from applepheno.device.capture.pair import load_images
    from applepheno.device.measure.overlay import draw_overlay

    main_img, _, main_dec, _ = load_images(result.pair, main_reduce=4, uw_reduce=8)
    scale = main_dec.focal_px / result.pair.main.intrinsics.focal_px
    ok, buf = cv2.imencode(".jpg", draw_overlay(main_img, d, scale), [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:
        raise OSError("could not encode the overlay")
    return buf.tobytes()


def measure_item(settings: BatchSettings, name: str, item: Item, stamp: dict) -> dict:
    """Measure one pair; never raises for a bad pair: the outcome says what went wrong."""
    from applepheno.device.pipeline import run_pair

    t0 = time.perf_counter()
    out: dict = {"tree": name, "status": "failed", "result": None, "error": "", "overlay": None}
    try:
        detector, opts = worker_tools(settings)
        result = run_pair(item, detector, opts, phone=settings.phone, baseline_mm=settings.baseline_mm)
        d = result.as_dict()
        d["status"] = res.tree_status(d)
        d["batch"] = stamp
        overlay = _overlay_jpeg(result, d) if settings.overlay else None  # a failed overlay fails the tree
        out.update(result=d, status=d["status"], overlay=overlay)
    except UserError as exc:
        out["error"] = str(exc)
    except MemoryError:
        out["error"] = "out of memory measuring this pair"
    except Exception as exc:  # noqa: BLE001 - a batch goes on past a bad item and reports it
        out["error"] = f"unexpected {type(exc).__name__}: {exc}"
    if out["status"] == "failed":
        out["result"], out["overlay"] = None, None
    out["seconds"] = time.perf_counter() - t0
    out["peak_rss_mb"] = _peak_rss_mb()
    out["pid"] = os.getpid()
    return out


# --- the driver side -------------------------------------------------------------------------------------------

@dataclass
class BatchSummary:
    trees: int = 0
    measured: int = 0  # status ok, this run or an earlier one
    resumed: int = 0  # of those, skipped because an earlier run measured them with the same fingerprint
    unmeasured: int = 0  # measured without error but no phenotype came out
    failed: int = 0
    not_run: int = 0  # left when the run stopped (interrupted, or every retry of a lost worker failed)
    seconds: float = 0.0
    peak_worker_rss_mb: float = 0.0
    worker_seconds: list[float] = field(default_factory=list)
    rows: list[dict] = field(default_factory=list)

    def line(self) -> str:
        parts = [f"{self.measured} of {self.trees} trees measured"]
        if self.resumed:
            parts[0] += f" ({self.resumed} by an earlier run)"
        parts += [f"{self.unmeasured} unmeasured", f"{self.failed} failed"]
        if self.not_run:
            parts.append(f"{self.not_run} not run")
        return ", ".join(parts)

    @property
    def ok(self) -> bool:
        return self.measured == self.trees


def unique_names(items: list[Item], name_of: Callable[[Item], str]) -> list[tuple[str, Item]]:
    """(name, item) sorted by name; two pairs of one name would overwrite each other's files, so refuse."""
    seen: dict[str, Item] = {}
    for it in items:
        n = name_of(it)
        if n in seen:
            raise UserError(f"{it}: a second pair named {n!r} (the first is {seen[n]}); tree names must be unique")
        seen[n] = it
    return sorted(seen.items())


def _done_record(out_csv: Path, name: str, fp: str, overlay_dir: Path | None) -> dict | None:
    path = res.json_dir(out_csv) / f"{name}.json"
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if (d.get("batch") or {}).get("fingerprint") != fp:
        return None
    if overlay_dir is not None and not (overlay_dir / f"{name}.jpg").is_file():
        return None
    return d


class _Tables:
    """The rows of results.csv and *_fruits.csv, kept in memory and written in name order."""

    def __init__(self, out_csv: Path, order: list[str]):
        self.out_csv, self.order = out_csv, order
        self.rows: dict[str, dict] = {}
        self.fruits: dict[str, list[dict]] = {}

    def add(self, name: str, d: dict | None, error: str = "") -> None:
        self.rows[name] = res.tree_row(name, d, error)
        self.fruits[name] = res.fruit_rows(name, d) if d is not None else []

    def write(self) -> None:
        names = [n for n in self.order if n in self.rows]
        res.write_tables(self.out_csv, [self.rows[n] for n in names], [f for n in names for f in self.fruits[n]])


def _local_outcomes(settings, todo, stamp) -> Iterator[dict]:
    for name, item in todo:
        yield measure_item(settings, name, item, stamp)


def _pool_outcomes(settings, todo, stamp, workers: int, max_restarts: int = 2) -> Iterator[dict]:
    """A pool of `workers` processes; a pool whose worker died is replaced and the unfinished trees resent."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    left = dict(todo)
    restarts = 0
    while left:
        # spawn: a fresh interpreter per worker, no forked copies of the driver's threads or detector
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
        try:
            futures = {pool.submit(measure_item, settings, n, it, stamp): n for n, it in left.items()}
            for fut in as_completed(futures):
                out = fut.result()
                left.pop(out["tree"], None)
                yield out
        except BrokenProcessPool:
            restarts += 1
            print(f"applepheno measure: a worker process died; {len(left)} trees to resend "
                  f"(restart {restarts} of {max_restarts})", file=sys.stderr)
            if restarts > max_restarts:
                for n in sorted(left):
                    yield {"tree": n, "status": "failed", "result": None, "overlay": None,
                           "error": "worker process died measuring this batch (lost worker)"}
                return
        finally:
            # on an interrupt the queued trees are dropped, not measured first
            pool.shutdown(wait=True, cancel_futures=True)


def _dask_outcomes(settings, todo, stamp, address: str) -> Iterator[dict]:
    """The same tasks on an existing Dask distributed scheduler; it reruns a lost worker's tasks itself."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise UserError("--dask needs the distributed package: pip install 'dask[distributed]'") from None
    try:
        client = Client(address, timeout=30)
    except OSError as exc:
        raise UserError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
    try:
        futures = client.map(measure_item, [settings] * len(todo), [n for n, _ in todo], [it for _, it in todo],
                             [stamp] * len(todo), pure=False,
                             key=[f"applepheno-measure-{n}-{stamp['fingerprint']}" for n, _ in todo])
        names = {f.key: n for f, (n, _) in zip(futures, todo)}
        for fut in as_completed(futures):
            try:
                out = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after the scheduler's retries
                out = {"tree": names[fut.key], "status": "failed", "result": None, "overlay": None,
                       "error": f"dask task lost ({type(exc).__name__}: {exc})"}
            fut.release()
            yield out
    finally:
        client.close()


def run_batch(items: list[tuple[str, Item]], settings: BatchSettings, out_csv: Path, *, workers: int = 1,
              dask: str | None = None, force: bool = False, overlay_dir: Path | None = None,
              progress: bool = True, checkpoint_s: float = 30.0,
              on_outcome: Callable[[dict], None] | None = None) -> BatchSummary:
    """Measure `items` (sorted, uniquely named) into `out_csv` and its folders; see the module docstring."""
    t_start = time.perf_counter()
    _drop_stale_temporaries(out_csv, overlay_dir)
    stamp = fingerprint(settings)
    fp = stamp["fingerprint"]
    order = [n for n, _ in items]
    tables = _Tables(out_csv, order)
    summary = BatchSummary(trees=len(items))
    todo: list[tuple[str, Item]] = []
    for name, item in items:
        d = None if force else _done_record(out_csv, name, fp, overlay_dir)
        if d is None:
            todo.append((name, item))
            continue
        tables.add(name, d)
        summary.resumed += d["status"] == "ok"
        _count(summary, d["status"])
    res.write_atomic(res.manifest_path(out_csv), json.dumps(
        {**stamp, "overlay_dir": str(overlay_dir) if overlay_dir else None, "trees": len(items)}, indent=1))
    if tables.rows:
        tables.write()  # a resumed run: the CSV holds the earlier run's trees before any new one

    if dask:
        outcomes = _dask_outcomes(settings, todo, stamp, dask)
    elif workers > 1 and len(todo) > 1:
        outcomes = _pool_outcomes(settings, todo, stamp, min(workers, len(todo)))
    else:
        outcomes = _local_outcomes(settings, todo, stamp)
    bar = _Progress(len(items), len(items) - len(todo), progress)
    last_write = time.monotonic()
    try:
        for out in outcomes:
            _commit(out, out_csv, overlay_dir, tables)
            _count(summary, out["status"])
            if "seconds" in out:
                summary.worker_seconds.append(out["seconds"])
                summary.peak_worker_rss_mb = max(summary.peak_worker_rss_mb, out.get("peak_rss_mb", 0.0))
            bar.update(summary)
            if on_outcome is not None:
                on_outcome(out)
            if time.monotonic() - last_write > checkpoint_s:
                tables.write()
                last_write = time.monotonic()
    finally:
        bar.close()
        tables.write()
    summary.not_run = summary.trees - summary.measured - summary.unmeasured - summary.failed
    summary.seconds = time.perf_counter() - t_start
    summary.rows = [tables.rows[n] for n in order if n in tables.rows]
    return summary


def _drop_stale_temporaries(out_csv: Path, overlay_dir: Path | None) -> None:
    """A run killed mid-write leaves its temporary file (never the target): remove those of this output."""
    stems = (out_csv.name, res.fruits_csv_path(out_csv).name, res.manifest_path(out_csv).name)
    found = [p for p in out_csv.parent.glob(".*") if p.name[1:].startswith(stems)]
    for folder in (res.json_dir(out_csv), overlay_dir):
        if folder is not None and folder.is_dir():
            found += [p for p in folder.glob(".*") if p.suffix not in (".json", ".jpg")]
    for p in found:
        if p.is_file():
            p.unlink(missing_ok=True)


def _count(summary: BatchSummary, status: str) -> None:
    if status == "ok":
        summary.measured += 1
    elif status == "unmeasured":
        summary.unmeasured += 1
    else:
        summary.failed += 1


def _commit(out: dict, out_csv: Path, overlay_dir: Path | None, tables: _Tables) -> None:
    """Overlay first, then the JSON: a tree counts as done only once both are in place."""
    name = out["tree"]
    if out["status"] == "failed":
        print(f"applepheno measure: {name}: {out['error']}", file=sys.stderr)
        # an earlier run's record under other settings must not stand in for this run's failure
        (res.json_dir(out_csv) / f"{name}.json").unlink(missing_ok=True)
        if overlay_dir is not None:
            (overlay_dir / f"{name}.jpg").unlink(missing_ok=True)
        tables.add(name, None, out["error"])
        return
    d = out["result"]
    if overlay_dir is not None and out.get("overlay") is not None:
        res.write_atomic_bytes(overlay_dir / f"{name}.jpg", out["overlay"])
    res.write_tree_json(out_csv, name, d)
    for flag in d["flags"]:
        print(f"applepheno measure: {name}: {flag}", file=sys.stderr)
    tables.add(name, d)


class _Progress:
    """tqdm on a terminal; elsewhere (a cluster job's log) one line a minute with the same figures."""

    def __init__(self, total: int, initial: int, enabled: bool, every_s: float = 60.0):
        from tqdm import tqdm

        self.total, self.initial, self.every_s = total, initial, every_s
        self.t0 = self.t_last = time.monotonic()
        self.tty = enabled and sys.stderr.isatty()
        self.log = enabled and not self.tty and total - initial > 1
        self.bar = tqdm(total=total, initial=initial, desc="measuring", unit="tree", disable=not self.tty,
                        dynamic_ncols=True)

    def update(self, s: BatchSummary) -> None:
        done = s.measured + s.unmeasured + s.failed
        remaining = self.total - done
        self.bar.update(1)
        self.bar.set_postfix(ok=s.measured, unmeasured=s.unmeasured, failed=s.failed, left=remaining, refresh=False)
        now = time.monotonic()
        if self.log and (now - self.t_last >= self.every_s) and remaining:
            rate = (done - self.initial) / max(now - self.t0, 1e-9) * 60
            eta = remaining / rate if rate > 0 else float("inf")
            print(f"applepheno measure: progress: {done} done ({s.failed} failed, {s.unmeasured} unmeasured), "
                  f"{remaining} remaining, {rate:.1f} trees/min, ETA {eta:.1f} min", file=sys.stderr)
            self.t_last = now

    def close(self) -> None:
        self.bar.close()
