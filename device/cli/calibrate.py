"""`applepheno calibrate CAPTURE... --phone NAME --out calib.yaml`: a phone unit's camera-pair calibration.

Give one or more recorded pairs (folders with main.jpg + ultrawide.jpg) of the same phone: at least one of
a far scene (a view over open land, a few hundred metres or more) pins all three angles and the disparity
offset; orchard pairs add to the two well-observed angles. `measure --calib calib.yaml` then uses it.
"""

from __future__ import annotations

import argparse
import math

from applepheno.device.cli.pair import parse_baseline
from applepheno.device.stereo import calibration as cal
from applepheno.device.stereo import rotation as relrot
from applepheno.errors import UserError


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("captures", nargs="+", metavar="CAPTURE",
                        help="recorded pair folders (main.jpg + ultrawide.jpg [+ capture.json]) of one phone")
    parser.add_argument("--phone", help="phone profile name or YAML path (default: from EXIF Make/Model)")
    parser.add_argument("--out", required=True, metavar="calib.yaml", help="where to write the calibration")
    parser.add_argument("--baseline-mm", type=parse_baseline, metavar="B|X,Y[,Z]",
                        help="baseline in mm (default: capture.json, else the phone profile)")
    scene = parser.add_mutually_exclusive_group()
    scene.add_argument("--far", dest="far", action="store_const", const=True, default=None,
                       help="every capture shows a far scene (default: decided from each capture's parallax)")
    scene.add_argument("--near", dest="far", action="store_const", const=False,
                       help="no capture shows a far scene (only the two well-observed angles are pinned)")
    parser.add_argument("--far-distance-m", type=float, default=math.inf, metavar="M",
                        help="distance of the far scene, if known (default: infinity)")
    parser.add_argument("--no-offset", action="store_true",
                        help="do not estimate a constant disparity offset (assume none)")
    parser.add_argument("--max-side", type=int, default=relrot.EstimateOptions.max_side_px, metavar="PX",
                        help="long side of the images features are matched at (default %(default)s)")
    parser.add_argument("--detector", choices=("sift", "akaze", "orb"), default="sift")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.far_distance_m <= 0:
        raise UserError(f"--far-distance-m {args.far_distance_m:g}: must be positive")
    opts = relrot.EstimateOptions(max_side_px=args.max_side, detector=args.detector)
    caps, phones = [], set()
    for path in args.captures:
        cap, phone = cal.capture_from_pair(path, args.phone, args.baseline_mm, args.far, opts)
        caps.append(cap)
        phones.add(phone)
    if len(phones) > 1:
        raise UserError(f"{', '.join(args.captures)}: captures from different phones "
                        f"({', '.join(sorted(str(p) for p in phones))}); calibrate one phone at a time")
    phone = args.phone or next(iter(phones)) or ""
    calib = cal.calibrate(caps, phone=str(phone), opts=opts, estimate_offset=not args.no_offset,
                          far_distance_mm=args.far_distance_m * 1000.0)
    path = cal.save_calibration(calib, args.out)
    for note in calib.captures:
        if note.get("used"):
            kind = "far scene" if note["far"] else "near scene"
            print(f"{note['name']}: {kind}, {note['n_inliers']} inliers of {note['n_matches']} matches")
        else:
            print(f"{note['name']}: not used ({note['reason']})")
    ang = ", ".join(f"{a} ({relrot.AXIS_NAMES[a]}) {v:+.4f} +- {s:.4f}" for a, v, s in
                    zip(relrot.AXES, calib.angles_deg, calib.sigma_deg))
    print(f"rotation main<-ultra-wide: {ang} deg (weak axis: {calib.weak_axis})")
    if calib.offset_estimated:
        print(f"disparity offset: {calib.disparity_offset_px:+.3f} +- {calib.disparity_offset_sigma_px:.3f} px "
              f"at {calib.focal_px:.1f} px focal")
    else:
        print("disparity offset: not estimated (no far-scene capture); the weak angle is poorly observed")
    if calib.focal_estimated:  # no profile: the focal ratio EXIF's whole-mm 35 mm values left uncertain
        print(f"ultra-wide focal scale: {calib.uw_focal_scale:.6f} +- {calib.uw_focal_scale_sigma:.6f} "
              "(times the focal from FocalLengthIn35mmFilm)")
    print(f"residual rms {calib.rms_px:.3f} px; wrote {path}")
    return 0
