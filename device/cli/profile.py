"""`applepheno profile list | show NAME|PATH`: the phone profiles and what they imply (VFSF, baseline)."""

from __future__ import annotations

import argparse

from applepheno.device.capture.profiles import CameraSpec, PhoneProfile, list_profiles, load_profile


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="profile_command", metavar="{list,show}")
    p_list = sub.add_parser("list", help="table of the bundled phone profiles")
    p_list.set_defaults(func=run_list)
    p_show = sub.add_parser("show", help="every value of one profile (a name or a YAML path)")
    p_show.add_argument("name", metavar="NAME|PATH")
    p_show.set_defaults(func=run_show)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def _res(c: CameraSpec) -> str:
    return f"{c.width_px}x{c.height_px}"


def _baseline(p: PhoneProfile) -> str:
    return "(" + ", ".join(f"{v:g}" for v in p.baseline_mm) + ")"


def profile_table(profiles: list[PhoneProfile]) -> str:
    header = ("name", "display name", "focal mm m/uw", "resolution main", "resolution uw", "pixel um m/uw",
              "VFSF", "baseline mm", "nominal")
    rows = [header]
    for p in profiles:
        rows.append((p.name, p.display_name, f"{p.main.focal_mm:g}/{p.ultrawide.focal_mm:g}", _res(p.main),
                     _res(p.ultrawide), f"{p.main.pixel_size_um:g}/{p.ultrawide.pixel_size_um:g}",
                     f"{p.vfsf:.3f}", _baseline(p), "yes" if p.baseline_nominal else "no"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def describe_profile(p: PhoneProfile) -> str:
    out = [f"{p.display_name} ({p.name})", f"  file:        {p.source_path}",
           f"  EXIF:        Make '{p.make}', Model {', '.join(repr(m) for m in p.models)}"]
    for role, c in (("main", p.main), ("ultra-wide", p.ultrawide)):
        out += [f"  {role}:",
                f"    focal:       {c.focal_mm:g} mm = {c.focal_px:.1f} px ({c.focal_35mm:.1f} mm equivalent)",
                f"    pixel size:  {c.pixel_size_um:g} um",
                f"    resolution:  {c.width_px} x {c.height_px} px (portrait)",
                f"    principal:   ({c.cx_px:g}, {c.cy_px:g}) px",
                f"    distortion:  {', '.join(f'{v:g}' for v in c.distortion)} (OpenCV k1 k2 p1 p2 k3)"]
    out += [f"  VFSF:        {p.vfsf:.3f} (Eq. 2)",
            f"  baseline:    {_baseline(p)} mm, |B| = {p.baseline_length_mm:.2f} mm"
            + (" (NOMINAL until calibrated)" if p.baseline_nominal else "")]
    return "\n".join(out)


def run_list(args: argparse.Namespace) -> int:
    print(profile_table([load_profile(n) for n in list_profiles()]))
    return 0


def run_show(args: argparse.Namespace) -> int:
    print(describe_profile(load_profile(args.name)))
    return 0
