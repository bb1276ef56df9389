"""`applepheno pair show PATH`: what the reader makes of a recorded pair, to check a capture before measuring."""

from __future__ import annotations

import argparse

from applepheno.device.capture.pair import PairCamera, RecordedPair, read_pair
from applepheno.errors import UserError


def parse_baseline(text: str) -> float | tuple[float, ...]:
    """'12' (along the image's y axis, + = ultra-wide below main), '0,12' or '0,12,0' in mm."""
    try:
        vals = tuple(float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': give B, 'x,y' or 'x,y,z' in mm") from None
    if len(vals) == 1:
        return vals[0]
    if len(vals) in (2, 3):
        return vals
    raise argparse.ArgumentTypeError(f"'{text}': give B, 'x,y' or 'x,y,z' in mm")


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="pair_command", metavar="{show}")
    p = sub.add_parser("show", help="main/ultra-wide, phone profile, resolutions, pixel focals, VFSF, baseline")
    p.add_argument("paths", nargs="+", metavar="PATH", help="a pair folder (main.jpg + ultrawide.jpg "
                   "[+ capture.json]) or two photo files")
    p.add_argument("--phone", help="phone profile name or YAML path (default: from EXIF Make/Model)")
    p.add_argument("--baseline-mm", type=parse_baseline, metavar="B|X,Y[,Z]",
                   help="baseline in mm (needed for a phone without a profile: EXIF-only mode)")
    p.set_defaults(func=run_show)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def _camera_lines(cam: PairCamera) -> list[str]:
    k = cam.intrinsics
    e = cam.exif
    focal = f"{cam.focal_mm:g} mm" if cam.focal_mm is not None else "? mm"
    f35 = f", {e.focal_35mm:g} mm equiv. (EXIF)" if e.focal_35mm is not None else ""
    pixel = f"{cam.pixel_size_um:.3g} um" if cam.pixel_size_um is not None else "unknown"
    stored = f"stored {e.width_px} x {e.height_px}, orientation {e.orientation or 'none'}"
    return [f"  {'main' if cam.role == 'main' else 'ultra-wide'}: {cam.path}",
            f"    EXIF:        {e.make or '-'} / {e.model or '-'}, {focal}{f35}, taken {e.datetime_original or '?'}",
            f"    resolution:  {cam.width_px} x {cam.height_px} px upright ({stored})",
            f"    pixel focal: {k.focal_px:.1f} px, principal point ({k.cx_px:.1f}, {k.cy_px:.1f}) px, "
            f"pixel size {pixel}",
            f"    distortion:  {'from capture.json' if cam.distortion else 'none known'}"]


def describe_pair(pair: RecordedPair) -> str:
    phone = f"{pair.phone_display_name} (profile {pair.phone})" if pair.phone else "no profile (EXIF-only)"
    b = ", ".join(f"{round(v, 3) + 0.0:g}" for v in pair.baseline_mm)  # no 2.7e-15 from a pose product
    out = [f"pair:       {pair.folder or '(two photos)'}",
           f"phone:      {phone}",
           f"geometry:   {pair.source}" + (f" ({pair.capture_path})" if pair.capture_path else "")]
    out += _camera_lines(pair.main) + _camera_lines(pair.ultrawide)
    out += [f"VFSF:       {pair.vfsf:.3f} (main / ultra-wide pixel focal at these resolutions)",
            f"baseline:   ({b}) mm, |B| = {pair.baseline_length_mm:.2f} mm, from {pair.baseline_source}",
            f"rotation:   {'from capture.json' if pair.rotation_main_from_ultrawide is not None else 'none known'}",
            f"gravity:    {'from capture.json' if pair.gravity_main is not None else 'none known'}"]
    out += [f"note:       {n}" for n in pair.notes]
    out += [f"warning:    {w}" for w in pair.warnings]
    return "\n".join(out)


def run_show(args: argparse.Namespace) -> int:
    paths = args.paths
    if len(paths) == 1:
        target: str | tuple[str, str] = paths[0]
    elif len(paths) == 2:
        target = (paths[0], paths[1])
    else:
        raise UserError(f"{' '.join(paths)}: give one pair folder or two photo files")
    print(describe_pair(read_pair(target, phone=args.phone, baseline_mm=args.baseline_mm)))
    return 0
