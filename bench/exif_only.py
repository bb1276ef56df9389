"""A phone without a profile (issue 20, item 5): EXIF-only intrinsics, the focal ratio from the features.

Renders default-style simulator trees of one phone unit (`sim pairs --unit-seed`: one module rotation and
ultra-wide distortion for all, capture.json written) and a far-scene calibration capture of the same unit
(`sim calibration-scene`), then measures the trees with the shipped detector:

    A  profiled                the real EXIF (profile by Make/Model) and capture.json: default options
    H  profiled, no gravity    as A with capture.json's accelerometer reading left out: the runs below have
                               no gravity either (EXIF has none), and tree height is measured along gravity
                               when it is known (docs/experiments.md, "Calibration and posture")
    B  profiled, calibrated    --no-capture --calib (far scene, profile) --self-calibrate
    C  EXIF-only, calibrated   Make/Model hidden, no capture.json, --baseline-mm, --calib (the far scene with
                               its Make/Model hidden too: rotation, distortion and the focal ratio from it)
                               --self-calibrate
    D  profiled, per pair      --no-capture --self-calibrate: every angle from the pair itself
    E  EXIF-only, per pair     as C without --calib: the focal ratio and every angle from the pair itself
    F  EXIF-only, per pair,    as E with the ultra-wide's FocalLengthIn35mmFilm one millimetre longer (17 mm
       35 mm + 1               for the Realme's 15.7: its pixel focal 8 % long, more than any rounding): the
                               rounding must not decide whether a pair is measured
    G  EXIF-only, plain        Make/Model hidden, --baseline-mm, nothing estimated (what happened before)

C - A is the must-show (issue 20): a phone without a profile and one calibration capture, against the
profile and capture.json; C - H the same without the posture that only capture.json carries; C - B what
the missing profile costs when both have the same calibration. E - D is what EXIF-only intrinsics cost
when the rotation comes from the pair alone, whose weakly observed angle dominates both
(docs/experiments.md, "Calibration and posture").

    .venv/bin/python -m applepheno.bench.exif_only --trees 30 --seed 9501 --scale 0.5 --out runs/exif_only \
        --save bench/results/exif_only.txt

Make/Model (and the 35 mm value for F) are rewritten inside the JPEG's APP1 segment; the compressed pixels
are copied byte for byte, so every run sees the same pixels.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from applepheno.device.capture.profiles import load_profile
from applepheno.device.measure.evaluate import PHENOTYPES, evaluate

REPO = Path(__file__).resolve().parents[1]
TAG_MAKE, TAG_MODEL, TAG_EXIF_IFD, TAG_FOCAL_35 = 0x010F, 0x0110, 0x8769, 0xA405
PHOTOS = ("main.jpg", "ultrawide.jpg")


def rewrite_exif(path: str | Path, out: str | Path | None = None, make: str | None = None, model: str | None = None,
                 focal_35mm: int | None = None) -> Path:
    """Copy a JPEG with EXIF Make/Model (and FocalLengthIn35mmFilm) replaced, the entropy-coded pixels as they
    were: only the APP1 Exif segment is rebuilt. Written to a temporary name, then renamed."""
    path = Path(path)
    out = Path(out) if out is not None else path
    data = path.read_bytes()
    if data[:2] != b"\xff\xd8":
        raise ValueError(f"{path}: not a JPEG (no SOI marker)")
    pos = 2
    while pos + 4 <= len(data) and data[pos] == 0xFF and data[pos + 1] not in (0xDA, 0xD9):
        length = struct.unpack(">H", data[pos + 2:pos + 4])[0]
        seg = data[pos + 4:pos + 2 + length]
        if data[pos + 1] == 0xE1 and seg.startswith(b"Exif\x00\x00"):
            exif = Image.Exif()
            exif.load(seg)
            if make is not None:
                exif[TAG_MAKE] = make
            if model is not None:
                exif[TAG_MODEL] = model
            if focal_35mm is not None:
                exif.get_ifd(TAG_EXIF_IFD)[TAG_FOCAL_35] = int(focal_35mm)
            new = exif.tobytes()
            body = data[:pos] + b"\xff\xe1" + struct.pack(">H", len(new) + 2) + new + data[pos + 2 + length:]
            tmp = out.with_name(out.name + ".tmp")
            tmp.write_bytes(body)
            os.replace(tmp, out)
            return out
        pos += 2 + length
    raise ValueError(f"{path}: no EXIF (APP1) segment before the image data")


def exif_only_copy(src: Path, dst: Path, make: str = "Acme", model: str = "Phone X1",
                   uw_35mm_delta: int = 0) -> None:
    """A pair folder as a phone without a profile would give it: other Make/Model, no capture.json."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in PHOTOS:
        f35 = None
        if name == "ultrawide.jpg" and uw_35mm_delta:
            f35 = int(Image.open(src / name).getexif().get_ifd(TAG_EXIF_IFD)[TAG_FOCAL_35]) + uw_35mm_delta
        rewrite_exif(src / name, dst / name, make, model, f35)
    shutil.copy2(src / "truth.json", dst / "truth.json")  # for the evaluation only; measure never opens it


def _run(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode not in (0, 1):  # 1: some pair unmeasured, which the table counts
        sys.stderr.write(proc.stdout + proc.stderr)
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}")
    return time.perf_counter() - t0


def _trees(csv: Path) -> dict[str, dict]:
    folder = csv.with_name(csv.stem + "_trees")
    return {p.stem: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}


def _cpu() -> str:
    name, flags = platform.processor() or "unknown CPU", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    isa = [f.upper() for f in ("avx2", "fma", "avx512f", "avx512_vnni", "amx_tile") if f in flags]
    return f"{name}, {os.cpu_count()} cores, {'+'.join(isa) or 'no AVX2'}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trees", type=int, default=30)
    ap.add_argument("--seed", type=int, default=9501)
    ap.add_argument("--scale", type=float, default=0.5, help="simulator resolution factor of the trees")
    ap.add_argument("--calib-scale", type=float, default=1.0, help="... and of the far-scene capture")
    ap.add_argument("--unit-seed", type=int, default=None, help="the phone unit (default: --seed)")
    ap.add_argument("--phone", default="realme-gt-neo2")
    ap.add_argument("--out", default="runs/exif_only")
    ap.add_argument("--model", default=str(REPO / "models" / "yolov5s-apple.yaml"))
    ap.add_argument("--backend", default="onnxruntime")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--save", default=None, help="also write the report to this file")
    ap.add_argument("--runs", default="AHBCDEFGI", help="which runs, by letter (default: all)")
    args = ap.parse_args(argv)

    out = Path(args.out)
    unit = args.seed if args.unit_seed is None else args.unit_seed
    exe = [sys.executable, "-m", "applepheno.cli"]
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    prof = load_profile(args.phone)
    baseline_mm = float(np.linalg.norm(prof.baseline_mm))
    pairs = out / "pairs"
    if not (pairs / f"tree_{args.trees:04d}" / "truth.json").exists():
        shutil.rmtree(pairs, ignore_errors=True)
        t = _run(exe + ["sim", "pairs", "--phone", args.phone, "--trees", str(args.trees), "--seed", str(args.seed),
                        "--scale", str(args.scale), "--unit-seed", str(unit), "--out", str(pairs),
                        "--workers", str(args.workers)])
        print(f"rendered {args.trees} trees in {t:.0f} s", flush=True)
    far = out / "far"
    if not (far / "truth.json").exists():
        _run(exe + ["sim", "calibration-scene", "--phone", args.phone, "--unit-seed", str(unit), "--seed",
                    str(args.seed), "--scale", str(args.calib_scale), "--out", str(far)])
    exif_only_copy(far, out / "far_exif_only")
    folders = sorted(p for p in pairs.iterdir() if (p / "truth.json").exists())[:args.trees]
    for name, delta in (("exif_only", 0), ("exif_only_35mm", 1)):
        for f in folders:
            exif_only_copy(f, out / name / f.name, uw_35mm_delta=delta)
    for f in folders:  # H: capture.json without its gravity reading
        dst = out / "no_gravity" / f.name
        dst.mkdir(parents=True, exist_ok=True)
        for name in PHOTOS + ("truth.json",):
            shutil.copy2(f / name, dst / name)
        capture = json.loads((f / "capture.json").read_text())
        capture.pop("gravity", None)
        (dst / "capture.json").write_text(json.dumps(capture, indent=1))
    calib_p, calib_x = out / "calib_profiled.yaml", out / "calib_exif_only.yaml"
    _run(exe + ["calibrate", str(far), "--out", str(calib_p)])
    _run(exe + ["calibrate", str(out / "far_exif_only"), "--baseline-mm", str(baseline_mm), "--out", str(calib_x)])

    measure = exe + ["measure", "--model", args.model, "--backend", args.backend]
    exif = ["--baseline-mm", str(baseline_mm)]
    runs = {
        "A profiled, capture.json": (pairs, []),
        "H profiled, capture.json without gravity": (out / "no_gravity", []),
        "B profiled, --calib far scene, --self-cal": (pairs, ["--no-capture", "--calib", str(calib_p),
                                                              "--self-calibrate"]),
        "C EXIF-only, --calib far scene, --self-cal": (out / "exif_only",
                                                       exif + ["--calib", str(calib_x), "--self-calibrate"]),
        "D profiled, --self-cal per pair": (pairs, ["--no-capture", "--self-calibrate"]),
        "E EXIF-only, --self-cal per pair": (out / "exif_only", exif + ["--self-calibrate"]),
        "F EXIF-only, per pair, uw 35 mm + 1": (out / "exif_only_35mm", exif + ["--self-calibrate"]),
        "G EXIF-only, nothing estimated": (out / "exif_only", exif),
        "I as C, height not along the ground's down": (out / "exif_only", exif + ["--calib", str(calib_x),
                                                                           "--self-calibrate", "--no-ground-posture"]),
    }
    runs = {k: v for k, v in runs.items() if k[0] in args.runs.upper()}
    reports, trees, secs = {}, {}, {}
    for label, (root, extra) in runs.items():
        csv = out / "results" / f"{label[0]}.csv"
        secs[label] = _run(measure + [str(root), "--out", str(csv)] + extra)
        trees[label] = _trees(csv)
        reports[label] = evaluate(csv, root)
        print(f"{label}: {secs[label]:.0f} s", flush=True)

    say(f"# EXIF-only mode, issue 20 item 5: {len(folders)} trees of phone unit {unit}, {args.phone}, seed "
        f"{args.seed}, scale {args.scale} (far scene {args.calib_scale}), {Path(args.model).name} ({args.backend})")
    say(f"# {_cpu()}")
    say(f"# python -m applepheno.bench.exif_only --trees {args.trees} --seed {args.seed} --scale {args.scale} "
        f"--calib-scale {args.calib_scale} --out {args.out}")
    for path in (calib_p, calib_x):
        scale = (yaml.safe_load(path.read_text()) or {}).get("ultrawide_focal_scale")
        say(f"# {path.name}: ultra-wide focal scale {scale['value']:.6f} +- {scale['sigma']:.6f}" if scale
            else f"# {path.name}: no focal scale (the profile's focals)")
    say()
    if "A profiled, capture.json" not in trees:
        raise SystemExit("--runs must include A, the profiled run everything is compared with")
    profile_vfsf = {n: tr["virtual_camera"]["vfsf"] for n, tr in trees["A profiled, capture.json"].items()}
    rendered = {}
    for f in folders:
        cam = json.loads((f / "truth.json").read_text())["camera"]
        rendered[f.name] = cam["main"]["focal_px"] / cam["ultrawide"]["focal_px"]
    dev = [abs(profile_vfsf[n] / v - 1) * 100 for n, v in rendered.items() if n in profile_vfsf]
    say(f"VFSF (main / ultra-wide pixel focal): the profile's is {np.median(list(profile_vfsf.values())):.4f}, "
        f"max {max(dev):.4f} % from the rendered one")
    say(f"{'run':<44}{'estimated':>10}{'median |err| %':>16}{'max |err| %':>13}   vs the profile's, per tree")
    for label in runs:
        if label[0] not in "CEFG":
            continue
        errs = []
        for n, tr in trees[label].items():
            if n in profile_vfsf and (label.startswith("G") or "vfsf_source" in tr["virtual_camera"]):
                errs.append(abs(tr["virtual_camera"]["vfsf"] / profile_vfsf[n] - 1) * 100)
        est = "EXIF 35 mm" if label.startswith("G") else f"{len(errs)}/{len(folders)}"
        med = f"{np.median(errs):.3f}" if errs else "-"
        mx = f"{np.max(errs):.3f}" if errs else "-"
        say(f"{label:<44}{est:>10}{med:>16}{mx:>13}")
    say()
    short = {"trunk_diameter": "trunk", "tree_height": "height", "ground_diameter": "ground",
             "fruit_horizontal": "fruit H", "fruit_vertical": "fruit V"}
    say("MAPE % (n measured) per phenotype; trees with all three tree-level phenotypes; seconds for the run")
    say(f"{'run':<44}" + "".join(f"{short[k]:>14}" for k, _ in PHENOTYPES) + f"{'all 3':>8}{'s':>6}")
    for label, rep in reports.items():
        full = sum(all(tr["phenotypes"][k]["value_mm"] is not None for k in
                       ("trunk_diameter", "ground_diameter", "tree_height")) for tr in trees[label].values())
        cells = "".join(f"{rep['table'][k].mape_pct:>8.2f} ({rep['table'][k].n:>3})" for k, _ in PHENOTYPES)
        say(f"{label:<44}{cells}{full:>5}/{len(folders):<2}{secs[label]:>6.0f}")
    by_letter = {label[0]: label for label in reports}
    for a, b in ("CA", "CH", "CB", "ED", "FE", "CI"):
        if a not in by_letter or b not in by_letter:
            continue
        ra, rb = reports[by_letter[a]]["table"], reports[by_letter[b]]["table"]
        say(f"{a + ' - ' + b:<44}" + "".join(f"{ra[k].mape_pct - rb[k].mape_pct:>+14.2f}" for k, _ in PHENOTYPES))
    for label, tr in trees.items():  # the ground plane's posture against the accelerometer's, where both exist
        ang = [t["phenotypes"]["tree_height"].get("ground_posture", {}).get("angle_to_capture_gravity_deg")
               for t in tr.values()]
        ang = [a for a in ang if a is not None]
        if ang:
            say(f"{label[0]}: ground-plane 'down' vs capture.json's gravity, {len(ang)} trees: median "
                f"{np.median(ang):.2f} deg, 90th percentile {np.percentile(ang, 90):.2f}, max {max(ang):.2f}")
    if args.save:
        save = Path(args.save)
        save.parent.mkdir(parents=True, exist_ok=True)
        tmp = save.with_name(save.name + ".tmp")
        tmp.write_text("\n".join(lines) + "\n")
        os.replace(tmp, save)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
