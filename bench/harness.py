"""Timing utilities: warm-up, repeated runs, median / p90, and a fresh subprocess per measurement.

A measurement that reports peak memory or depends on thread settings runs in its own Python process:
`run_isolated("module:function", kwargs)` starts `python -m applepheno.bench.harness`, which imports the
function, calls it with the JSON kwargs and prints its JSON result with the child's own peak RSS
(VmHWM), so one measurement's allocations never count in another's.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from applepheno.device.detect.cpu import cpu_flags, cpu_model
from applepheno.errors import UserError

RESULT_MARK = "@@applepheno-bench-result@@"
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) with linear interpolation between order statistics (numpy's default)."""
    if not len(values):
        raise ValueError("percentile of no values")
    if not 0 <= q <= 100:
        raise ValueError(f"percentile q={q} outside 0..100")
    xs = sorted(float(v) for v in values)
    pos = (len(xs) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def median(values: Sequence[float]) -> float:
    return percentile(values, 50.0)


@dataclass
class Timing:
    """Wall-clock times of repeated runs (after `warmup` untimed ones), ms."""

    runs_ms: list[float]
    warmup: int = 0

    @property
    def n(self) -> int:
        return len(self.runs_ms)

    @property
    def median_ms(self) -> float:
        return median(self.runs_ms)

    @property
    def p90_ms(self) -> float:
        return percentile(self.runs_ms, 90.0)

    @property
    def min_ms(self) -> float:
        return min(self.runs_ms)

    def as_dict(self) -> dict:
        return {"median_ms": round(self.median_ms, 3), "p90_ms": round(self.p90_ms, 3),
                "min_ms": round(self.min_ms, 3), "runs": self.n, "warmup": self.warmup,
                "runs_ms": [round(t, 3) for t in self.runs_ms]}


def time_call(fn: Callable[[], object], runs: int = 20, warmup: int = 3, max_s: float | None = None,
              min_runs: int = 3) -> Timing:
    """Call fn `warmup` times untimed, then `runs` times, each timed with perf_counter.

    `max_s` bounds the timed phase on a machine so busy that `runs` would take too long: timing stops
    once max_s has passed and at least min_runs are done (Timing.n says how many were).
    """
    if runs < 1:
        raise ValueError("runs must be >= 1")
    for _ in range(warmup):
        fn()
    times = []
    start = time.perf_counter()
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000.0)
        if max_s is not None and len(times) >= min_runs and time.perf_counter() - start > max_s:
            break
    return Timing(times, warmup)


def peak_rss_mib() -> float:
    """This process's peak resident set so far, MiB.

    Linux: VmHWM of /proc/self/status, the high-water mark of this program's own address space. Not
    ru_maxrss: the kernel carries that across fork + exec, so a child started by a big parent would
    report the parent's peak.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kib / 1024.0 if sys.platform.startswith("linux") else kib / 2**20


def thread_env(threads: int, omp_wait: str | None = None) -> dict[str, str]:
    """Environment that pins the BLAS/OpenMP pools of a child process to `threads`.

    omp_wait "passive" makes OpenMP threads (ncnn's libgomp) sleep at barriers instead of spinning: a few
    percent slower on an idle machine, several times faster when other processes share the cores.
    """
    env = dict(os.environ)
    for k in THREAD_ENV:
        env[k] = str(int(threads))
    env.pop("OMP_WAIT_POLICY", None)
    if omp_wait:
        env["OMP_WAIT_POLICY"] = omp_wait.upper()
    return env


@dataclass
class Isolated:
    result: dict
    peak_rss_mib: float
    wall_s: float
    command: list[str] = field(default_factory=list)


def run_isolated(target: str, kwargs: dict | None = None, threads: int | None = None,
                 timeout_s: float = 600.0, omp_wait: str | None = None) -> Isolated:
    """Run `module:function(**kwargs)` in a fresh interpreter; its return value must be JSON-able."""
    cmd = [sys.executable, "-m", "applepheno.bench.harness", target, json.dumps(kwargs or {})]
    env = thread_env(threads, omp_wait) if threads else None
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"{target}: timed out after {timeout_s:.0f} s") from exc
    wall = time.perf_counter() - t0
    payload = None
    for line in proc.stdout.splitlines():
        if line.startswith(RESULT_MARK):
            payload = json.loads(line[len(RESULT_MARK):])
    if proc.returncode != 0 or payload is None:
        tail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-4:])
        raise RuntimeError(f"{target} failed (exit {proc.returncode}): {tail}")
    if "error" in payload:
        raise UserError(payload["error"])
    return Isolated(payload["result"], payload["peak_rss_mib"], wall, cmd[:3] + [target])


def _child(target: str, kwargs_json: str) -> int:
    module, _, name = target.partition(":")
    fn = getattr(importlib.import_module(module), name)
    try:
        result = fn(**json.loads(kwargs_json))
        payload = {"result": result, "peak_rss_mib": round(peak_rss_mib(), 1)}
    except UserError as exc:
        payload = {"error": str(exc), "peak_rss_mib": round(peak_rss_mib(), 1)}
    sys.stdout.write("\n" + RESULT_MARK + json.dumps(payload) + "\n")
    sys.stdout.flush()
    return 0


# ---------------------------------------------------------------------------------------------- machine
def machine_info() -> dict:
    """What every figure is tagged with: the CPU, how many cores this process may use, the load, versions."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 1
    versions = {"python": platform.python_version()}
    for mod in ("numpy", "cv2", "onnxruntime", "ncnn", "onnx"):
        try:
            versions[mod] = getattr(importlib.import_module(mod), "__version__", "?")
        except ImportError:
            versions[mod] = None
    return {"cpu": cpu_model(), "logical_cores": os.cpu_count(), "usable_cores": usable,
            "cpu_flags": cpu_flags(), "kernel": platform.release(), "loadavg": list(os.getloadavg()),
            "versions": versions}


def _system_busy_s() -> float:
    """CPU seconds all processes have spent busy since boot (/proc/stat, every core)."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    ticks = [int(v) for v in fields]
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)  # idle + iowait
    guest = sum(ticks[8:10]) if len(ticks) > 9 else 0  # already counted in user/nice
    return (sum(ticks) - idle - guest) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


class OtherLoad:
    """How many cores other processes kept busy while a section ran: the noise on its timings.

    system-wide busy CPU time minus this process tree's (children count once reaped), over the wall time.
    """

    def __enter__(self) -> OtherLoad:
        self.t0, self.sys0, self.own0 = time.perf_counter(), _system_busy_s(), _own_cpu_s()
        self.cores = self.own_cpu_s = 0.0
        return self

    def __exit__(self, *exc) -> None:
        wall = max(time.perf_counter() - self.t0, 1e-6)
        self.own_cpu_s = _own_cpu_s() - self.own0
        other = (_system_busy_s() - self.sys0) - self.own_cpu_s
        self.cores = max(other, 0.0) / wall


def load_note(other_cores: float, cores: int) -> str | None:
    """A warning when other processes competed for the cores (timings then run high)."""
    if other_cores > 0.25:
        return (f"machine busy: other processes used {other_cores:.2f} of {cores} cores during this section; "
                "timings are inflated, rerun `make bench` on a quiet machine")
    return None


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print("usage: python -m applepheno.bench.harness module:function '{json kwargs}'", file=sys.stderr)
        sys.exit(2)
    sys.exit(_child(sys.argv[1], sys.argv[2]))
