"""`applepheno sim`: recorded pairs, training datasets and a preview sheet from the synthetic orchard."""

from __future__ import annotations

import argparse
import multiprocessing as mp
from pathlib import Path

from tqdm import tqdm

from applepheno.device.capture.profiles import load_profile
from applepheno.errors import UserError
from applepheno.sim.scene import Knobs
from applepheno.sim.styles import STYLES, get_style


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {v}")
    return v


def _knobs(args: argparse.Namespace) -> Knobs:
    from applepheno.sim.scene import style_knobs

    # The style's own camera distance range, unless --distance says otherwise.
    name = getattr(args, "style", "default")
    k = style_knobs(get_style("default" if name == "random" else name))
    if args.misalign_deg is not None:
        if args.misalign_deg < 0:
            raise UserError(f"--misalign-deg: must be >= 0, got {args.misalign_deg}")
        k.misalign_max_deg = args.misalign_deg
    if args.distance is not None:
        lo, hi = (v * 1000.0 for v in args.distance)
        if not 500 <= lo <= hi <= 20000:
            raise UserError(f"--distance: need 0.5 <= MIN <= MAX <= 20 (m), got {args.distance}")
        k.distance_range_mm = (lo, hi)
    if args.ideal:
        ideal = Knobs.ideal()
        ideal.distance_range_mm = k.distance_range_mm
        k = ideal
    if getattr(args, "pitch_deg", None) is not None:
        if not -30.0 <= args.pitch_deg <= 30.0:
            raise UserError(f"--pitch-deg: must be within +-30, got {args.pitch_deg}")
        k.pitch_deg = args.pitch_deg
    if getattr(args, "landscape", None) is not None:
        k.landscape = args.landscape
    if getattr(args, "fit_landscape", False):
        k.fit_landscape = True
    if getattr(args, "unit_seed", None) is not None:
        from applepheno.sim.scene import unit_knobs

        k = unit_knobs(k, args.unit_seed)
    return k


def _pair_job(job: tuple) -> str:
    from applepheno.sim.pairs import make_pair

    phone, seed, index, out, scale, knobs, capture_json, sensor_orientation, style, uw_scale = job
    return str(make_pair(load_profile(phone), seed, index, Path(out), scale, knobs, capture_json,
                         sensor_orientation, style, uw_scale))


def cmd_pairs(args: argparse.Namespace) -> int:
    load_profile(args.phone)  # fail early on an unknown phone
    if args.trees < 1:
        raise UserError(f"--trees: must be at least 1, got {args.trees}")
    knobs = _knobs(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(args.phone, args.seed, i, str(out), args.scale, knobs, not args.no_capture_json,
             args.sensor_orientation, args.style, args.uw_scale) for i in range(1, args.trees + 1)]
    bar = tqdm(total=len(jobs), desc="sim pairs", unit="tree")
    if args.workers > 1:
        with mp.get_context("spawn").Pool(args.workers) as pool:
            for _ in pool.imap_unordered(_pair_job, jobs):
                bar.update()
    else:
        for job in jobs:
            _pair_job(job)
            bar.update()
    bar.close()
    print(f"wrote {len(jobs)} pairs to {out}")
    return 0


def cmd_calibration_scene(args: argparse.Namespace) -> int:
    from applepheno.sim.calibration_scene import make_calibration_capture

    profile = load_profile(args.phone)
    if not 100.0 <= args.distance_m <= 20000.0:
        raise UserError(f"--distance-m: must be within 100-20000 m, got {args.distance_m}")
    out = make_calibration_capture(profile, args.seed, Path(args.out), args.scale, _knobs(args),
                                   capture_json=args.capture_json, sensor_orientation=args.sensor_orientation,
                                   distance_m=args.distance_m)
    print(f"wrote a far-scene calibration capture of unit {args.unit_seed} to {out}")
    return 0


def cmd_dataset(args: argparse.Namespace) -> int:
    from applepheno.sim.dataset import write_dataset

    if args.images < 1:
        raise UserError(f"--images: must be at least 1, got {args.images}")
    if args.imgsz < 64:
        raise UserError(f"--imgsz: must be at least 64, got {args.imgsz}")
    path = write_dataset(Path(args.out), args.images, args.seed, args.imgsz, args.workers, style=args.style)
    print(f"wrote {args.images} images; dataset description {path}")
    return 0


def cmd_preview(args: argparse.Namespace) -> int:
    from applepheno.sim.preview import write_preview
    from applepheno.sim.randomise import RANDOM

    # "random" stays a name: each of its scenes draws its own look (sim/randomise.py)
    styles = [name.strip() if name.strip() == RANDOM else get_style(name.strip()) for name in args.style.split(",")]
    path = write_preview(Path(args.out), args.scenes, args.seed, args.width, styles)
    print(f"wrote {path}")
    return 0


STYLE_HELP = ("look of the orchard (docs/sim_styles.md): default (what the detector is trained on), or heldout "
              "(the out-of-distribution test look: never train or tune on it)")
DATASET_STYLE_HELP = STYLE_HELP[:-1] + "), or random (a look per image drawn from its seed, for training)"


def register(parser: argparse.ArgumentParser) -> None:
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
    sub = parser.add_subparsers(dest="sim_command", metavar="SIMCOMMAND")

    p = sub.add_parser("pairs", help="recorded phone pairs with EXIF, capture.json and truth.json")
    p.add_argument("--phone", default="realme-gt-neo2", help="phone profile name or YAML path")
    p.add_argument("--trees", type=int, default=1, help="number of trees (one folder each)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder (gets tree_0001/, tree_0002/, ...)")
    p.add_argument("--scale", type=_positive_float, default=1.0,
                   help="linear resolution factor (0.25 = quarter-size, binned pixels)")
    p.add_argument("--uw-scale", type=_positive_float, default=None,
                   help="the ultra-wide's own factor (default: --scale); --scale 0.5 --uw-scale 1 is a phone that "
                        "bins its main photo to 16 MP and keeps the ultra-wide at full size")
    p.add_argument("--no-capture-json", action="store_true", help="leave capture.json out")
    p.add_argument("--sensor-orientation", action="store_true",
                   help="store landscape sensor pixels with EXIF Orientation 6, as phones do")
    p.add_argument("--misalign-deg", type=float, default=None,
                   help="max ultra-wide module rotation per axis, degrees (default 0.3; 0 = aligned)")
    p.add_argument("--distance", type=float, nargs=2, metavar=("MIN_M", "MAX_M"), default=None,
                   help="camera-to-tree distance range in m (default 2 3.5)")
    p.add_argument("--ideal", action="store_true",
                   help="no realism knobs: pinhole, aligned, level, no motion, no noise")
    p.add_argument("--unit-seed", type=int, default=None, metavar="U",
                   help="one phone unit: the module rotation and ultra-wide distortion are drawn once from U and "
                        "shared by every pair (and by `sim calibration-scene --unit-seed U`)")
    p.add_argument("--pitch-deg", type=float, default=None,
                   help="the phone's exact pitch in degrees (up positive) instead of aiming at the tree top")
    p.add_argument("--landscape", choices=["left", "right"], default=None,
                   help="hold the phone in landscape, its top to the left or right (default: portrait)")
    p.add_argument("--fit-landscape", action="store_true",
                   help="stand where a landscape photo would (the portrait twin of a --landscape pair)")
    p.add_argument("--style", choices=[*STYLES, "random"], default="default",
                   help=STYLE_HELP[:-1] + "), or random (a look per tree drawn from its seed: tuning pairs)")
    p.add_argument("--workers", type=int, default=1)
    p.set_defaults(func=cmd_pairs)

    c = sub.add_parser("calibration-scene",
                       help="a far-scene capture of one phone unit (a valley from a lookout) for `calibrate`")
    c.add_argument("--phone", default="realme-gt-neo2", help="phone profile name or YAML path")
    c.add_argument("--unit-seed", type=int, required=True, metavar="U",
                   help="the phone unit (as in `sim pairs --unit-seed U`)")
    c.add_argument("--seed", type=int, default=0, help="the landscape and light")
    c.add_argument("--out", required=True, help="output folder (main.jpg, ultrawide.jpg, truth.json)")
    c.add_argument("--scale", type=_positive_float, default=1.0, help="linear resolution factor")
    c.add_argument("--distance-m", type=float, default=1200.0, help="distance of the far slope (default 1200)")
    c.add_argument("--misalign-deg", type=float, default=None,
                   help="max module rotation per axis the unit is drawn from, degrees (default 0.3)")
    c.add_argument("--capture-json", action="store_true",
                   help="also write capture.json (calibration is meant for phones without it)")
    c.add_argument("--sensor-orientation", action="store_true",
                   help="store landscape sensor pixels with EXIF Orientation 6, as phones do")
    c.set_defaults(func=cmd_calibration_scene, distance=None, ideal=False, pitch_deg=None)

    d = sub.add_parser("dataset", help="labelled training images (Ultralytics YOLO format)")
    d.add_argument("--images", type=int, default=300)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", required=True)
    d.add_argument("--imgsz", type=int, default=640, help="long side of each image, px")
    d.add_argument("--style", choices=[*STYLES, "random"], default="default", help=DATASET_STYLE_HELP)
    d.add_argument("--workers", type=int, default=1)
    d.set_defaults(func=cmd_dataset)

    v = sub.add_parser("preview", help="contact sheet of a few scenes with labels and truth")
    v.add_argument("--out", default="docs/img/sim_preview.png")
    v.add_argument("--scenes", type=int, default=4)
    v.add_argument("--seed", type=int, default=7)
    v.add_argument("--width", type=int, default=360, help="width of each scene tile, px")
    v.add_argument("--style", default="default",
                   help="look of the orchard, or several separated by commas (one row each): "
                        f"{', '.join([*STYLES, 'random'])} (random: training images, a look per scene)")
    v.set_defaults(func=cmd_preview)
