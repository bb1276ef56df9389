"""`applepheno bench`: detection against the paper's 190 ms, int8, the whole tree, decode, simulator, accuracy.

Writes <out>/latest.json and <out>/latest.md and prints the Markdown. `--only SECTION` (repeatable) reruns
some sections and keeps the others' figures from the previous latest.json, each tagged with its own command
and time. Everything the benchmarks generate (exports, renders, int8 models) is cached in --cache.
"""

from __future__ import annotations

import argparse
import functools
import json
import shlex
import sys
import time
import traceback
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from applepheno.errors import UserError

REPO = Path(__file__).resolve().parents[1]
SECTIONS = ("floor", "detect", "int8", "decode", "tree", "sim", "accuracy")
TIMED = ("floor", "detect", "decode", "tree", "sim")  # sections whose figures a busy machine distorts
SIZES = [(640, 640), (640, 480)]  # (H, W); 640x480 is the photos' portrait 3:4; plus the shipped model's own
INT8_SIZE = (640, 480)  # issue 5's int8 speed target; the accuracy check runs at the model's own input
CALIB_SEED, VAL_SEED, PAIR_SEED = 9001, 9002, 1


@dataclass(frozen=True)
class Settings:
    runs: int  # timed detector runs per round
    rounds: int
    warmup: int
    call_runs: int
    sgemm_sizes: tuple[int, ...]
    sgemm_repeats: int
    phones: tuple[str, ...]
    tree_runs: int
    tree_warmup: int
    decode_runs: int
    calib_images: int
    map_limit: int | None
    sim_repeats: int

    @staticmethod
    def make(quick: bool) -> Settings:
        from applepheno.bench.whole_tree import PHONES

        if quick:
            return Settings(5, 2, 1, 3, (1024, 2048), 2, PHONES[:1], 1, 0, 2, 8, 10, 1)
        return Settings(12, 2, 3, 5, (2048, 3072, 4096), 3, PHONES, 3, 1, 5, 32, None, 3)


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "results",
                        help="folder for latest.json and latest.md (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="few runs, one phone: checks the harness, not figures")
    parser.add_argument("--only", action="append", metavar="SECTION",
                        help=f"run only these sections ({', '.join(SECTIONS)}); repeat or comma-separate")
    parser.add_argument("--threads", type=int, default=2, help="threads per detector (default: %(default)s)")
    parser.add_argument("--cache", type=Path, default=REPO / "runs" / "bench-cache",
                        help="exports, rendered pairs and int8 models (default: %(default)s)")
    parser.add_argument("--checkpoint", type=Path, help="weights to export (default: models/yolov5s-apple.pt if "
                        "present, else random weights)")
    parser.add_argument("--omp-wait", choices=["passive", "active"],
                        help="OMP_WAIT_POLICY for the detector processes (default: the library's own; passive "
                             "helps ncnn a lot on a shared, busy machine)")
    parser.add_argument("--max-config-s", type=float, default=25.0,
                        help="stop timing one detector process after this many seconds once 3 runs are done, so "
                             "a very busy machine cannot stretch the run past its budget (default: %(default)s)")
    parser.add_argument("--tree-backend", choices=["ncnn", "onnxruntime", "opencv"], default="onnxruntime",
                        help="detector backend inside the whole-tree runs (default: %(default)s)")
    parser.add_argument("--val-data", type=Path, default=REPO / "data" / "sim300" / "data.yaml",
                        help="dataset whose val split scores fp32 vs int8 (default: %(default)s; rendered if absent)")
    parser.add_argument("--accuracy-csv", type=Path, default=REPO / "runs" / "accuracy" / "results.csv",
                        help="`applepheno measure` output of the accuracy run (default: %(default)s)")
    parser.add_argument("--accuracy-truth", type=Path,
                        help="truth folder for --accuracy-csv (default: the *_evaluation.json beside it)")
    parser.set_defaults(func=run)


def _sections(only: list[str] | None) -> list[str]:
    if not only:
        return list(SECTIONS)
    wanted = [s.strip() for item in only for s in item.split(",") if s.strip()]
    bad = [s for s in wanted if s not in SECTIONS]
    if bad:
        raise UserError(f"--only {','.join(bad)}: unknown section; choose from {', '.join(SECTIONS)}")
    return [s for s in SECTIONS if s in wanted]


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _sim(args: list[str], log=_log, timeout_s: float = 900.0) -> None:
    import subprocess

    cmd = [sys.executable, "-m", "applepheno", "sim", *args]
    log(f"bench: applepheno sim {' '.join(args)}")
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    if run.returncode != 0:
        tail = " | ".join((run.stderr or run.stdout).strip().splitlines()[-3:])
        raise UserError(f"applepheno sim {args[0]} failed (exit {run.returncode}): {tail}")


def _sim_images(cache: Path, name: str, n: int, seed: int) -> Path:
    """A cached `applepheno sim dataset` folder of n images."""
    out = cache / f"{name}-n{n}-seed{seed}"
    if not (out / "data.yaml").is_file():
        _sim(["dataset", "--images", str(n), "--seed", str(seed), "--out", str(out)])
    return out


# ---------------------------------------------------------------------------------------------- sections
class Bench:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.s = Settings.make(args.quick)
        self.cache = Path(args.cache)
        self._models = None
        self._int8: dict[str, dict] = {}

    @property
    def models(self):
        if self._models is None:
            from applepheno.bench.models import prepare_models

            self._models = {m.size_label: m for m in prepare_models(self.cache, self.sizes,
                                                                    checkpoint=self.args.checkpoint, log=_log)}
        return self._models

    @functools.cached_property
    def own_size(self) -> str:
        """The input the device runs the benchmarked weights at (640x480 for random weights)."""
        from applepheno.bench.models import own_input_hw

        hw = own_input_hw(self.args.checkpoint) or (640, 480)
        if hw[0] == hw[1]:  # trained square: the device letterboxes a 3:4 photo; 3:4 is the fair input
            hw = (hw[0], hw[0] * 3 // 4 // 32 * 32)
        return f"{hw[0]}x{hw[1]}"

    @property
    def sizes(self) -> list[tuple[int, int]]:
        own = tuple(int(v) for v in self.own_size.split("x"))
        return SIZES + ([own] if own not in SIZES else [])

    def model_info(self) -> dict:
        first = next(iter(self.models.values()))
        return {"weights": first.weights, "random_weights": first.random_weights, "own_size": self.own_size,
                "files": {k: m.as_dict() for k, m in self.models.items()}}

    def int8_sizes(self) -> list[str]:
        return list(dict.fromkeys([f"{INT8_SIZE[0]}x{INT8_SIZE[1]}", self.own_size]))

    def int8(self, size: str | None = None) -> dict:
        """Quantize the export at `size` (default: the model's own input) once, cached beside the export."""
        size = size or self.own_size
        if size not in self._int8:
            from applepheno.bench.harness import run_isolated

            m = self.models[size]
            n = self.s.calib_images
            out_dir = Path(m.ours).parent / f"int8-calib{n}"
            try:
                folder = _sim_images(self.cache, "calib", n, CALIB_SEED)
                images, source = sorted(folder.rglob("*.jpg"))[:n], f"simulator: {folder}"
            except UserError as exc:
                real = REPO.parent / "shared" / "data" / "apples" / "images"
                images, source = sorted(real.glob("*.jpg"))[:n], f"REAL photos {real} (simulator failed: {exc})"
            side = out_dir / (Path(m.onnx).stem + ".int8.yaml")
            if not side.is_file():
                _log(f"bench: quantizing {m.onnx} to int8 on {len(images)} calibration images")
                side = Path(run_isolated("applepheno.bench.quantize:_quantize_child",
                                         {"sidecar_yaml": m.ours, "calib_images": [str(p) for p in images],
                                          "out_dir": str(out_dir)}, threads=self.args.threads).result)
            import yaml

            meta = yaml.safe_load(side.read_text())
            self._int8[size] = {"sidecar": str(side), "onnx": str(side.parent / meta["files"]["onnx"]),
                                "quantization": meta.get("quantization", {}),
                                "calibration_images": meta.get("quantization", {}).get("calibration_images"),
                                "calibration_source": source, "size": size}
        return self._int8[size]

    def floor(self) -> dict:
        from applepheno.bench.floor import FLOP_CONVENTION, floor_ms, measure_sgemm, onnx_macs

        sg = measure_sgemm(self.args.threads, self.s.sgemm_sizes, self.s.sgemm_repeats)
        flops = {sz: onnx_macs(m.onnx) for sz, m in self.models.items()}
        return {"sgemm": sg, "convention": FLOP_CONVENTION, "model_flops": flops,
                "floor_ms": {sz: round(floor_ms(v["flops"], sg["gflops"]), 2) for sz, v in flops.items()}}

    def detect(self, floor_section: dict | None) -> dict:
        from applepheno.bench.detection import DetectConfig, add_ratios, bench_image, run_rounds
        from applepheno.device.detect.detector import find_sidecar, read_spec

        configs = []
        for sz, m in self.models.items():
            spec = read_spec(find_sidecar(m.ours))
            configs += [DetectConfig("ncnn (our files)", "ncnn", m.ours, sz, spec.files["ncnn_bin"]),
                        DetectConfig("onnxruntime fp32", "onnxruntime", m.ours, sz, spec.files["onnx"]),
                        DetectConfig("opencv dnn fp32", "opencv", m.ours, sz, spec.files["onnx"])]
            if m.pnnx:
                configs.append(DetectConfig("ncnn (pnnx files)", "ncnn", m.pnnx, sz, f"pnnx/{Path(m.pnnx).stem}.bin"))
        for size in self.int8_sizes():
            try:
                q = self.int8(size)
                configs.append(DetectConfig("onnxruntime int8", "onnxruntime", q["sidecar"], q["size"],
                                            Path(q["onnx"]).name))
            except Exception as exc:  # noqa: BLE001 - the fp32 figures stand without int8
                _log(f"bench: int8 model at {size} unavailable: {exc}")
        rows = run_rounds(configs, self.args.threads, self.s.runs, self.s.warmup, self.s.rounds, self.s.call_runs,
                          max_s=self.args.max_config_s, omp_wait=self.args.omp_wait, log=_log)
        add_ratios(rows, (floor_section or {}).get("floor_ms", {}))
        return {"rows": rows, "ours_vs_pnnx": self.ours_vs_pnnx(), "threads": self.args.threads,
                "runs_per_round": self.s.runs, "rounds": self.s.rounds, "warmup": self.s.warmup,
                "omp_wait_policy": self.args.omp_wait or "library default", "max_config_s": self.args.max_config_s,
                "image": bench_image(), "ncnn_options": "fp16 storage/arithmetic on (the device default), vulkan off",
                "model": self.model_info()}

    def ours_vs_pnnx(self) -> dict:
        """Our NCNN files against pnnx's, runs interleaved in one process (bench/detect_speed.py, the export
        engineers' measurement): the fairest ratio of the two on a machine whose load drifts."""
        import importlib.util

        from applepheno.bench.harness import run_isolated

        if importlib.util.find_spec("applepheno.bench.detect_speed") is None:
            return {"not_run": "bench/detect_speed.py not present"}
        model_dir = Path(next(iter(self.models.values())).ours).parents[1]
        try:
            iso = run_isolated("applepheno.bench.detect_speed:measure_detect_speed",
                               {"model_dir": str(model_dir), "sizes": [list(hw) for hw in SIZES],
                                "runs": self.s.runs, "threads": self.args.threads},
                               threads=self.args.threads, omp_wait=self.args.omp_wait)
        except Exception as exc:  # noqa: BLE001 - the rounds above still compare the two
            return {"not_run": f"failed: {exc}"}
        return {**iso.result, "peak_rss_mib": iso.peak_rss_mib, "model_dir": str(model_dir),
                "omp_wait_policy": self.args.omp_wait or "library default"}

    def int8_accuracy(self) -> dict:
        from applepheno.bench.detector_map import detector_map50

        q = self.int8()
        m = self.models[q["size"]]
        data, split = self.args.val_data, "val"
        if not data.is_file():  # no training set here: all of a fresh simulator set (seed unused in training)
            data, split = _sim_images(self.cache, "val", 40, VAL_SEED) / "data.yaml", "train+val"
        fp32 = detector_map50(m.ours, "onnxruntime", data, split, self.args.threads, self.s.map_limit)
        i8 = detector_map50(q["sidecar"], "onnxruntime", data, split, self.args.threads, self.s.map_limit)
        drop = (fp32["map50"] - i8["map50"]) * 100.0
        from applepheno.bench.quantize import record_accuracy

        offered = record_accuracy(q["sidecar"], fp32["map50"], i8["map50"], f"{data}:{split}",
                                  random_weights=m.random_weights)
        return {**q, "accuracy": {"fp32": fp32, "int8": i8, "drop_points": round(drop, 3), "data": f"{data} ({split})",
                                  "offered": offered, "random_weights": m.random_weights}}

    def pair(self, phone: str) -> Path:
        from applepheno.bench.whole_tree import ensure_pair

        return ensure_pair(self.cache, phone, PAIR_SEED, log=_log)

    def decode(self) -> dict:
        from applepheno.bench.jpeg_decode import measure_decode

        return measure_decode(self.pair("realme-gt-neo2") / "main.jpg", self.s.decode_runs, 1)

    def tree(self) -> dict:
        from applepheno.bench.whole_tree import measure_tree

        m = self.models[self.own_size]
        phones = {}
        for phone in self.s.phones:
            try:
                phones[phone] = measure_tree(self.pair(phone), m.ours, self.args.tree_backend, self.args.threads,
                                             self.s.tree_runs, self.s.tree_warmup, truth_boxes=m.random_weights)
                _log(f"bench: tree {phone}: {phones[phone]['stages']['total']['median_ms']:.0f} ms, "
                     f"{phones[phone]['peak_rss_mib']:.0f} MiB")
            except Exception as exc:  # noqa: BLE001 - one phone failing must not lose the others
                phones[phone] = {"error": str(exc)}
                _log(f"bench: tree {phone}: {exc}")
        return {"phones": phones, "runs": self.s.tree_runs, "warmup": self.s.tree_warmup,
                "detector": f"{self.args.tree_backend}, {self.args.threads} threads, {m.ours}",
                "boxes": ("the simulator's labels: a random-weight network finds nothing, so it is run and timed "
                          "but its boxes are replaced so that match and measure see a real tree's objects")
                if m.random_weights else "the detector's"}

    def sim(self) -> dict:
        import importlib.util

        from applepheno.bench.harness import run_isolated

        if importlib.util.find_spec("applepheno.bench.sim_speed") is None:  # the simulator engineers' file
            return {"not_run": "bench/sim_speed.py (measure_sim_speed) not present"}

        iso = run_isolated("applepheno.bench.sim_speed:measure_sim_speed", {"repeats": self.s.sim_repeats},
                           threads=1)
        return {"result": iso.result, "peak_rss_mib": iso.peak_rss_mib, "threads": 1}

    def accuracy(self) -> dict:
        from applepheno.device.measure.evaluate import PHENOTYPES, Errors, evaluate, format_table3, report_json

        csv = self.args.accuracy_csv
        if not csv.is_file():
            return {"not_run": f"{csv} not found (the device accuracy run: `applepheno measure ... --out {csv}` "
                               "then `applepheno evaluate`)"}
        if self.args.accuracy_truth:
            report = evaluate(csv, self.args.accuracy_truth)
            source = f"{csv} against {self.args.accuracy_truth}"
        else:
            js = csv.with_name(csv.stem + "_evaluation.json")
            if not js.is_file():
                return {"not_run": f"{js} not found (run `applepheno evaluate {csv} --truth DIR`, or pass "
                                   "--accuracy-truth)"}
            raw = json.loads(js.read_text())
            report = {**raw, "table": {k: Errors(**v) for k, v in raw["table"].items()}}
            source = str(js)
        made = datetime.fromtimestamp(csv.stat().st_mtime, timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        js = report_json(report)
        return {"table3": format_table3(report), "source": f"{source} (results written {made})",
                "trees": report["trees"], "phenotypes": [[k, title] for k, title in PHENOTYPES],
                "ours": js["table"], "paper": js["paper_table3"],
                "fruit_recall": report.get("fruit_recall"), "fruit_precision": report.get("fruit_precision")}


def run(args: argparse.Namespace) -> int:
    from applepheno.bench.harness import OtherLoad, load_note, machine_info
    from applepheno.bench.report import markdown, write_report

    sections = _sections(args.only)
    command = "applepheno bench " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["bench"] \
        else "applepheno bench"
    prev = args.out / "latest.json"
    results = json.loads(prev.read_text()) if args.only and prev.is_file() else {}
    machine = machine_info()
    cores = machine["usable_cores"]
    results.update({"generated_utc": _now(), "command": command, "quick": bool(args.quick), "threads": args.threads,
                    "machine": machine})
    b = Bench(args)
    t_all = time.perf_counter()
    for name in sections:
        _log(f"bench: section {name}")
        t0 = time.perf_counter()
        with OtherLoad() as load:
            try:
                if name == "floor":
                    sec = b.floor()
                elif name == "detect":
                    sec = b.detect(results.get("floor"))
                elif name == "int8":
                    sec = b.int8_accuracy()
                else:
                    sec = getattr(b, name)()
            except Exception as exc:  # noqa: BLE001 - a failed section is reported, the rest still run
                if not isinstance(exc, UserError):
                    traceback.print_exc()
                sec = {"not_run": f"failed: {exc}"}
        sec["meta"] = {"command": command, "generated_utc": _now(), "wall_s": round(time.perf_counter() - t0, 1),
                       "other_load_cores": round(load.cores, 2), "own_cpu_s": round(load.own_cpu_s, 1),
                       "quick": bool(args.quick),
                       "note": load_note(load.cores, cores) if name in TIMED else None}
        results[name] = sec
    if b._models is not None:
        results["model"] = b.model_info()
    results["wall_s"] = round(time.perf_counter() - t_all, 1)
    js, md = write_report(results, args.out)
    print(markdown(json.loads(js.read_text())))
    _log(f"bench: {results['wall_s']:.0f} s; wrote {js} and {md}")
    return 0


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
