"""Calibration and posture studies on simulator phone units (issue 7, must-shows (a), (b) and the pitch check).

Units: each of --units phone units has one module rotation (up to --misalign-deg per axis) and one
ultra-wide distortion (`sim pairs --unit-seed`). For each unit the script renders a far-scene capture
(`sim calibration-scene`), calibrates from it (`applepheno calibrate`), then renders --trees-per-unit orchard
pairs twice: with the unit's module as it is, and with the module exactly aligned (the same trees, light and
phone placement). Every pair is measured with the simulator's true boxes, so the detector is out of the
comparison, under these rectifications:

    aligned     the aligned module, capture.json                       (the reference)
    (a)         the misaligned module, capture.json
    (b)         no metadata: the unit's far-scene calibration + per-pair self-calibration
    calib-only  no metadata: the unit's calibration alone
    (c)         no metadata, no calibration: per-pair self-calibration alone
    nominal     no metadata, nothing: the profile's nominal geometry (what the paper's recipe does)

Pitch: --pitch renders trees at 0 and at --pitch-deg degrees of phone pitch (distance 4.5-5.5 m so both fit),
and compares tree-height MAPE with capture.json's gravity.

    python -m applepheno.bench.unit_calibration --units 4 --trees-per-unit 5 --seed 9301 --out runs/calib_study
    python -m applepheno.bench.unit_calibration --pitch --trees 20 --seed 9401 --out runs/pitch_study
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from applepheno.device.capture.profiles import load_profile
from applepheno.device.detect.oracle import OracleDetector
from applepheno.device.measure import results as res
from applepheno.device.measure.evaluate import PHENOTYPES, evaluate
from applepheno.device.measure.phenotypes import MeasureOptions
from applepheno.device.pipeline import PipelineOptions, run_pair
from applepheno.device.stereo import calibration as cal
from applepheno.device.stereo import rotation as relrot
from applepheno.sim.calibration_scene import make_calibration_capture
from applepheno.sim.pairs import make_pair
from applepheno.sim.scene import Knobs, unit_knobs


def study_options(**kw) -> PipelineOptions:
    """The runtime's options, with the graft read from its box: these studies feed true boxes, which have no slack."""
    return PipelineOptions(measure=MeasureOptions(graft_width="box"), **kw)


CONDITIONS = ("aligned", "(a) capture.json", "(b) calib + self-cal", "calib only", "(c) self-cal only", "nominal")


def _render(profile, seed: int, index: int, root: Path, knobs: Knobs, scale: float) -> Path:
    folder = root / f"tree_{index:04d}"
    if not (folder / "truth.json").exists():  # resumable: a pair is complete once its truth.json is written
        make_pair(profile, seed, index, root, scale, knobs, True, False)
    return folder


def _measure(pairs: list[Path], out_csv: Path, opts: PipelineOptions | Callable[[Path], PipelineOptions],
             desc: str) -> dict:
    """Table 3 of the pairs measured with true boxes; `opts` may depend on the pair (its unit's calibration)."""
    rows, fruits, depth_err, rects = [], [], [], []
    for pair in tqdm(pairs, desc=desc, unit="tree", disable=not sys.stderr.isatty()):
        pair_opts = opts(pair) if callable(opts) else opts
        result = run_pair(pair, OracleDetector(pair / "truth.json", all_trees=True), pair_opts).as_dict()
        rows.append(res.tree_row(pair.name, result))
        fruits.extend(res.fruit_rows(pair.name, result))
        rects.append(result["rectification"])
        truth = json.loads((pair / "truth.json").read_text())
        z_true = truth["tree"]["graft_center_mm"][2]
        z = result["phenotypes"]["tree_depth_mm"]
        depth_err.append(math.nan if z is None else z / z_true - 1.0)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    res.write_tables(out_csv, rows, fruits)
    report = evaluate(out_csv, pairs[0].parent)
    report["depth_err"] = np.array(depth_err)
    report["rectifications"] = rects
    return report


def _mape_row(name: str, report: dict, ref: dict | None) -> str:
    cells = []
    for key, _ in PHENOTYPES:
        m = report["table"][key].mape_pct
        d = "" if ref is None else f" ({m - ref['table'][key].mape_pct:+.2f})"
        cells.append(f"{m:6.2f}{d:>9}")
    err = report["depth_err"]
    dep = f"{100 * np.nanmedian(np.abs(err)):.2f}" if np.isfinite(err).any() else "-"
    return f"| {name} | " + " | ".join(cells) + f" | {dep} | {int(np.isfinite(err).sum())}/{len(err)} |"


def _table(reports: dict[str, dict]) -> str:
    head = "| rectification | " + " | ".join(label for _, label in PHENOTYPES) + \
        " | trunk depth err, median % | trees with depth |"
    lines = [head, "|" + "---|" * (len(PHENOTYPES) + 3)]
    ref = reports.get("aligned")
    for name, rep in reports.items():
        lines.append(_mape_row(name, rep, None if name == "aligned" else ref))
    return "\n".join(lines)


def study_units(args: argparse.Namespace) -> dict:
    profile = load_profile(args.phone)
    out = Path(args.out)
    base = Knobs(misalign_max_deg=args.misalign_deg)
    mis_pairs, ref_pairs, calibs, angle_errs = [], [], {}, []
    index = 0
    for u in range(1, args.units + 1):
        uk = unit_knobs(base, args.seed * 100 + u)
        far = out / "far" / f"unit_{u}"
        if not (far / "truth.json").exists():
            make_calibration_capture(profile, args.seed + u, far, args.scale, uk)
        cap, _ = cal.capture_from_pair(far, args.phone, None, True, relrot.EstimateOptions())
        calib = cal.calibrate([cap], phone=profile.name)
        cal.save_calibration(calib, out / "far" / f"unit_{u}.yaml")
        r_true = np.array(json.loads((far / "truth.json").read_text())["camera"]["rotation_main_from_uw"])
        w = np.degrees(cv2.Rodrigues(calib.rotation_main_from_uw @ r_true.T)[0].ravel())
        angle_errs.append(w)
        print(f"unit {u}: module {np.round(uk.unit_misalign_deg, 3).tolist()} deg; far-scene calibration error "
              f"x {w[0]:+.4f} y {w[1]:+.4f} z {w[2]:+.4f} deg, offset {calib.disparity_offset_px:+.3f} px")
        aligned = replace(uk, unit_misalign_deg=(0.0, 0.0, 0.0))
        for _ in range(args.trees_per_unit):
            index += 1
            for root, knobs, dest in ((out / "misaligned", uk, mis_pairs), (out / "aligned", aligned, ref_pairs)):
                dest.append(_render(profile, args.seed, index, root, knobs, args.scale))
            calibs[mis_pairs[-1]] = calib
    reports: dict[str, dict] = {}
    reports["aligned"] = _measure(ref_pairs, out / "results" / "aligned.csv", study_options(), "aligned")
    reports["(a) capture.json"] = _measure(mis_pairs, out / "results" / "a.csv", study_options(), "(a)")
    for name, tag, kw in (("(b) calib + self-cal", "b", {"self_calibrate": True}), ("calib only", "calib", {})):
        def unit_opts(pair: Path, kw: dict = kw) -> PipelineOptions:
            return study_options(use_capture=False, calibration=calibs[pair], **kw)

        reports[name] = _measure(mis_pairs, out / "results" / f"{tag}.csv", unit_opts, tag)
    reports["(c) self-cal only"] = _measure(mis_pairs, out / "results" / "c.csv",
                                            study_options(use_capture=False, self_calibrate=True), "(c)")
    reports["nominal"] = _measure(mis_pairs, out / "results" / "nominal.csv", study_options(use_capture=False),
                                  "nominal")
    errs = np.abs(np.array(angle_errs))
    print(f"\nfar-scene calibration, |error| per axis over {args.units} units (deg): "
          f"median x {np.median(errs[:, 0]):.4f} y {np.median(errs[:, 1]):.4f} z {np.median(errs[:, 2]):.4f}; "
          f"max {errs.max():.4f}")
    print(f"MAPE % (difference to the aligned module); {len(mis_pairs)} trees, {args.units} units, "
          f"misalignment up to {args.misalign_deg} deg per axis, scale {args.scale}, true boxes\n")
    print(_table(reports))
    return reports


def study_pitch(args: argparse.Namespace) -> dict:
    profile = load_profile(args.phone)
    out = Path(args.out)
    reports = {}
    for pitch in (0.0, args.pitch_deg):
        knobs = Knobs(pitch_deg=pitch, distance_range_mm=(4500.0, 5500.0))
        root = out / f"pitch_{pitch:g}"
        pairs = [_render(profile, args.seed, i, root, knobs, args.scale) for i in range(1, args.trees + 1)]
        reports[f"pitch {pitch:g} deg"] = _measure(pairs, out / "results" / f"pitch_{pitch:g}.csv",
                                                   study_options(), f"pitch {pitch:g}")
    print(f"\nphone pitch study: {args.trees} trees at 4.5-5.5 m, capture.json gravity, true boxes, "
          f"scale {args.scale}\n")
    print(_table(reports).replace("| rectification |", "| phone pitch |"))
    return reports


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="work folder (renders are reused when present)")
    p.add_argument("--phone", default="realme-gt-neo2")
    p.add_argument("--seed", type=int, default=9301)
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--units", type=int, default=4)
    p.add_argument("--trees-per-unit", type=int, default=5)
    p.add_argument("--misalign-deg", type=float, default=0.5)
    p.add_argument("--pitch", action="store_true", help="the pitch study instead of the unit study")
    p.add_argument("--pitch-deg", type=float, default=10.0)
    p.add_argument("--trees", type=int, default=20, help="trees of the pitch study")
    a = p.parse_args(argv)
    if a.pitch:
        study_pitch(a)
    else:
        study_units(a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
