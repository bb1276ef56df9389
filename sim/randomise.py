"""The random look (`--style random`): every scene draws its own Style from broad meta-ranges.

A detector trained on one look learns that look's bark, leaves, sky and camera; one trained on many looks
has to learn the trees. So each image of a `sim dataset --style random` set gets its own Style, drawn here
from its own seed (a stream apart from the scene's, so the scene still draws in its usual order). Within
one scene the trees share the look, as the trees of one orchard block do.

The meta-ranges (META, COLOURS) come from what tall-spindle and central-leader apple blocks show, young
(first leaf, thin, few laterals) to old (thick, crowded), not from the held-out look's values;
docs/sim_styles.md lists them and notes where they happen to contain the held-out look's. A range field of
Style gets a sub-range of its meta-range: its low and high both lie inside it, and the trees of the scene
draw from the sub-range. A latent `age` in [0, 1] places the size-like sub-ranges (height, trunk, laterals,
fruit load) together, so a young tree is short and thin at once.
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from dataclasses import fields

import numpy as np

from applepheno.sim.styles import Style

RANDOM = "random"
STYLE_STREAM = 0x52414E44  # "RAND": the style's draws, apart from the scene's own generator

# Per field of Style: (low, high) of each component of its value, flattened. A two-component range field is
# a sub-range: low <= high, both inside. Units as the field's name says.
META: dict[str, list[tuple[float, float]]] = {
    # block and rig
    "tree_height_range_mm": [(1500.0, 4000.0)] * 2,  # first-leaf whips to mature tall spindles
    "tree_height_clip_mm": [(1300.0, 4200.0)] * 2,
    "tree_spacing_range_mm": [(700.0, 2600.0)] * 2,  # super-spindle 0.7 m to spindle 2.6 m
    "row_spacing_mm": [(3000.0, 4200.0)],
    "soil_half_width_range_mm": [(0.0, 1000.0)] * 2,  # 0: grassed to the trunk
    "hedge_rows": [(2.0, 3.2)],
    "hedge_top_range_mm": [(1500.0, 4000.0)] * 2,
    "camera_height_range_mm": [(600.0, 1700.0)] * 2,  # low tripod to eye level
    "distance_range_mm": [(1500.0, 5000.0)] * 2,
    # light
    "sunny_p": [(0.0, 1.0)],  # 0 or 1: the scene is sunny or overcast (drawn with P_SUNNY)
    "sun_azimuth_range_deg": [(-180.0, 180.0)] * 2,  # any side, backlit included
    "sun_elevation_range_deg": [(8.0, 70.0)] * 2,
    "sun_strength_range": [(0.35, 1.0)] * 2,
    "sun_ambient_range": [(0.25, 0.5)] * 2,
    "sun_cloud_range": [(0.0, 0.8)] * 2,
    "sun_tint": [(1.0, 1.0), (0.9, 1.0), (0.75, 1.0)],  # evening warm to noon neutral
    "overcast_grey_range": [(0.6, 0.95)] * 2,
    "overcast_strength_range": [(0.0, 0.3)] * 2,
    "overcast_ambient_range": [(0.55, 0.9)] * 2,
    "overcast_sky_top": [(0.78, 0.92), (0.8, 0.94), (0.85, 1.0)],
    "overcast_sky_horizon": [(0.97, 1.03)] * 3,
    "overcast_cloud_range": [(0.5, 1.0)] * 2,
    "overcast_tint": [(0.93, 1.0), (0.96, 1.0), (0.98, 1.05)],
    "sun_shadow_strength": [(0.3, 0.75)],
    "overcast_shadow_strength": [(0.1, 0.35)],
    # architecture
    "lean_sigma_deg": [(2.0, 10.0)],
    "lean_max_deg": [(8.0, 20.0)],
    "trunk_diameter_range_mm": [(15.0, 70.0)] * 2,
    "ground_ratio_mean": [(1.5, 2.8)],  # union / trunk (the paper's 2.18 "differs by age and block")
    "ground_ratio_sigma": [(0.08, 0.25)],
    "ground_ratio_clip": [(1.3, 3.2)] * 2,
    "graft_height_range_mm": [(80.0, 450.0)] * 2,  # union at the soil to a tall interstem shank
    "union_sigma_range_mm": [(15.0, 50.0)] * 2,
    "top_diameter_range_mm": [(5.0, 15.0)] * 2,
    "shank_profile": [(0.3, 0.95), (0.05, 0.7)],  # floor + rise = 1: the bulge is continuous at the union
    "root_flare": [(0.0, 0.3)],
    "root_flare_mm": [(15.0, 60.0)],
    "first_branch_range_mm": [(400.0, 1100.0)] * 2,
    "branch_count_range": [(6.0, 35.0)] * 2,  # integers(lo, hi), hi exclusive
    "branch_length_range_mm": [(250.0, 1000.0)] * 2,
    "branch_taper": [(0.4, 0.85)],
    "branch_spiral_deg": [(120.0, 180.0)],  # 137.5 phyllotaxis to two-sided (planar) training
    "across_row_squash": [(0.3, 1.0)],  # flat fruiting wall to a round central leader
    "branch_elevation_range_deg": [(-35.0, 40.0)] * 2,
    "branch_droop_range_deg": [(0.0, 45.0)] * 2,
    "branch_base_radius_range": [(0.25, 0.65)] * 2,
    "branch_tip_radius_mm": [(1.5, 3.5)],
    "branch_bend": [(0.4, 0.7)],
    # bark (HSV in COLOURS)
    "bark_jitter": [(3.0, 10.0), (0.03, 0.12), (0.03, 0.1)],
    "bark_texel_mm": [(0.4, 1.4)],
    "bark_grain_texel_mm": [(0.1, 0.3)],
    "bark_mix": [(0.65, 0.8), (0.1, 0.3), (0.05, 0.15), (0.03, 0.18), (0.1, 0.5)],
    "bark_blotch": [(0.0, 0.1)],
    "rootstock_darker": [(0.0, 0.2)],
    # leaves: density and size
    "leaf_anchor_step_mm": [(28.0, 60.0)],
    "leaf_leader_step_mm": [(32.0, 65.0)],
    "leaves_per_cluster": [(3.0, 12.0)] * 2,  # integers(lo, hi)
    "petiole_range_mm": [(20.0, 120.0)] * 2,
    "leaf_half_length_range_mm": [(18.0, 50.0)] * 2,
    "leaf_width_ratio_range": [(0.35, 0.6)] * 2,
    "leaf_jitter": [(6.0, 16.0), (0.08, 0.18), (0.08, 0.18)],
    # fruit
    "fruit_count_range": [(5.0, 111.0)] * 2,  # integers(lo, hi) on the front row
    "fruit_diameter_range_mm": [(50.0, 100.0)] * 2,
    "fruit_shape_range": [(0.8, 1.12)] * 2,
    "fruit_hang_range_mm": [(10.0, 80.0)] * 2,
    "fruit_side_mm": [(20.0, 70.0)],
    "fruit_texel_mm": [(0.25, 0.8)],
    # textures, hedge, ground
    "hedge_mix": [(0.55, 0.92), (0.08, 0.45)],  # keep + haze = 1
    "hedge_shade_low": [(0.2, 0.55)],
    "hedge_texel_mm": [(6.0, 16.0)],
    "hedge_crown_mm": [(800.0, 2000.0)],
    "grass_dry": [(0.1, 0.8), (0.2, 0.5)],
    "ground_detail": [(0.15, 0.45), (0.05, 0.15), (0.1, 0.5)],
    "ground_texel_mm": [(0.8, 2.0)],
    "ground_fade_mm": [(2.5, 6.0)],
    # trellis and net
    "post_spacing_range_mm": [(6000.0, 14000.0)] * 2,
    "post_concrete_p": [(0.0, 1.0)],
    "post_height_range_mm": [(2600.0, 5600.0)] * 2,  # with a net, the posts carry it
    "post_radius_range_mm": [(30.0, 80.0)] * 2,
    "wire_heights_mm": [(400.0, 3200.0)],  # every wire, 2-5 of them
    "wire_radius_mm": [(0.8, 2.5)],
    "hail_net_opacity": [(0.0, 0.6)],  # 0 (no net, 1 - P_NET) or 0.15-0.6
    "hail_net_height_mm": [(4000.0, 5600.0)],  # always above the tallest tree
    "hail_net_mesh_mm": [(6.0, 14.0)],
    # camera and sensor
    "pitch_max_deg": [(0.0, 8.0)],
    "roll_max_deg": [(0.0, 5.0)],
    "lens_blur_px": [(0.3, 1.6)],
    "noise_sigma": [(0.5, 4.0)],
    "jpeg_quality": [(60.0, 97.0)],
    "focal_scale": [(0.8, 1.25)],  # 21-33 mm equivalent for a 26 mm main camera
}
AGE_LINKED = ("tree_height_range_mm", "trunk_diameter_range_mm", "top_diameter_range_mm", "branch_count_range",
              "branch_length_range_mm", "fruit_count_range")
INT_RANGES = ("branch_count_range", "leaves_per_cluster", "fruit_count_range")

# Colours as HSV boxes: (hue deg, sat, val) each (low, high). Fields stored as RGB are checked back in HSV.
COLOURS: dict[str, dict[str, tuple[tuple[float, float], ...]]] = {
    "bark_hsv": {"bark": ((15.0, 50.0), (0.08, 0.4), (0.3, 0.6))},  # red-brown to grey-olive
    "leaf_hsv": {"leaf": ((70.0, 120.0), (0.4, 0.75), (0.35, 0.65))},
    "sun_sky_top": {"blue": ((200.0, 225.0), (0.3, 0.75), (0.7, 0.95))},
    "sun_sky_horizon": {"haze": ((195.0, 225.0), (0.04, 0.25), (0.85, 1.0))},
    "hedge_rgb": {"far rows": ((75.0, 120.0), (0.35, 0.7), (0.2, 0.35))},
    "grass_rgb.0": {"lush": ((75.0, 110.0), (0.5, 0.75), (0.3, 0.45))},
    "grass_rgb.1": {"dry": ((45.0, 70.0), (0.4, 0.65), (0.4, 0.55))},
    "soil_rgb": {"soil": ((20.0, 35.0), (0.3, 0.5), (0.3, 0.5)), "bark mulch": ((15.0, 30.0), (0.35, 0.6),
                                                                                (0.15, 0.3)),
                 "straw mulch": ((40.0, 50.0), (0.35, 0.55), (0.55, 0.75)),
                 "weed mat": ((0.0, 60.0), (0.0, 0.1), (0.08, 0.15))},
    "hail_net_rgb": {"black": ((0.0, 0.0), (0.0, 0.0), (0.04, 0.1)), "white": ((0.0, 0.0), (0.0, 0.0), (0.7, 0.9))},
}
# Fruit per block: a kind, then base and blush HSV and the blush amount range (a sub-range).
FRUIT_KINDS: dict[str, dict[str, tuple[tuple[float, float], ...]]] = {
    "red": {"base": ((40.0, 65.0), (0.45, 0.7), (0.65, 0.85)), "blush": ((345.0, 368.0), (0.7, 0.95), (0.4, 0.7)),
            "amount": ((0.5, 1.0),)},
    "green": {"base": ((70.0, 100.0), (0.5, 0.75), (0.55, 0.8)), "blush": ((20.0, 40.0), (0.3, 0.6), (0.5, 0.7)),
              "amount": ((0.0, 0.3),)},
    "yellow": {"base": ((45.0, 62.0), (0.6, 0.8), (0.75, 0.92)), "blush": ((5.0, 35.0), (0.5, 0.8), (0.6, 0.8)),
               "amount": ((0.0, 0.4),)},
    "bicolour": {"base": ((45.0, 80.0), (0.45, 0.7), (0.7, 0.85)),
                 "blush": ((350.0, 375.0), (0.7, 0.9), (0.5, 0.7)), "amount": ((0.3, 0.8),)},
}
FRUIT_P = (0.4, 0.2, 0.15, 0.25)
P_SUNNY = 0.5
P_NET = 0.35
TEXTURE_VARIANTS = (0, 2, 3, 4)  # never 1: the held-out look's tiles
MIN_SUB_FRACTION = 0.2  # a sub-range spans at least this share of its meta-range (and at most 0.6)


def style_rng(seed: int | Sequence[int]) -> np.random.Generator:
    """The generator of one image's look: its seed followed by STYLE_STREAM, apart from the scene's."""
    return np.random.default_rng([*(int(v) for v in np.atleast_1d(seed)), STYLE_STREAM])


def _u(rng: np.random.Generator, name: str, k: int = 0) -> float:
    lo, hi = META[name][k]
    return float(rng.uniform(lo, hi))


def _sub(rng: np.random.Generator, name: str, pos: float | None = None) -> tuple[float, float]:
    """A sub-range of META[name]: width 20-60 % of it, at `pos` (0 low end .. 1 high end, default random)."""
    lo, hi = META[name][0]
    w = (hi - lo) * float(rng.uniform(MIN_SUB_FRACTION, 0.6))
    p = float(rng.uniform()) if pos is None else float(np.clip(pos, 0.0, 1.0))
    a = lo + p * (hi - lo - w)
    return (a, a + w)


def _int_sub(rng: np.random.Generator, name: str, pos: float | None = None) -> tuple[int, int]:
    a, b = _sub(rng, name, pos)
    lo = int(round(a))
    return lo, max(lo + 1, int(round(b)))


def _hsv(rng: np.random.Generator, box: tuple[tuple[float, float], ...]) -> tuple[float, float, float]:
    h, s, v = (float(rng.uniform(lo, hi)) for lo, hi in box)
    return (h, s, v)


def _rgb(hsv: tuple[float, float, float]) -> tuple[float, float, float]:
    r, g, b = colorsys.hsv_to_rgb((hsv[0] % 360.0) / 360.0, hsv[1], hsv[2])
    return (float(r), float(g), float(b))


def _colour(rng: np.random.Generator, name: str, rgb: bool = True) -> tuple[float, float, float]:
    kinds = COLOURS[name]
    box = kinds[list(kinds)[int(rng.integers(len(kinds)))]]
    hsv = _hsv(rng, box)
    return _rgb(hsv) if rgb else hsv


def draw_style(rng: np.random.Generator) -> Style:
    """One scene's look, every field of Style drawn from its meta-range (META, COLOURS, FRUIT_KINDS)."""
    age = float(rng.uniform())
    aged = {name: float(age + rng.normal(0.0, 0.15)) for name in AGE_LINKED}
    v: dict = {"name": RANDOM}
    for name in META:
        if name in ("shank_profile", "hedge_mix", "wire_heights_mm", "hail_net_opacity", "hail_net_height_mm",
                    "tree_height_clip_mm", "ground_ratio_clip", "lean_max_deg", "post_height_range_mm",
                    "sunny_p", "jpeg_quality"):
            continue  # drawn below, from others
        if name in INT_RANGES:
            v[name] = _int_sub(rng, name, aged.get(name))
        elif len(META[name]) == 2 and META[name][0] == META[name][1]:
            v[name] = _sub(rng, name, aged.get(name))
        elif len(META[name]) == 1:
            v[name] = _u(rng, name)
        else:
            v[name] = tuple(_u(rng, name, k) for k in range(len(META[name])))
    lo_h, hi_h = v["tree_height_range_mm"]
    v["tree_height_clip_mm"] = (max(META["tree_height_clip_mm"][0][0], lo_h - 200.0),
                                min(META["tree_height_clip_mm"][0][1], hi_h + 200.0))
    mean, sigma = v["ground_ratio_mean"], v["ground_ratio_sigma"]
    v["ground_ratio_clip"] = (max(1.3, mean - 2.5 * sigma), min(3.2, mean + 2.5 * sigma))
    v["lean_max_deg"] = max(v["lean_sigma_deg"] * 1.5, _u(rng, "lean_max_deg"))
    floor = _u(rng, "shank_profile", 0)
    v["shank_profile"] = (floor, 1.0 - floor)
    keep = _u(rng, "hedge_mix", 0)
    v["hedge_mix"] = (keep, 1.0 - keep)
    v["sunny_p"] = 1.0 if rng.random() < P_SUNNY else 0.0
    v["jpeg_quality"] = int(rng.integers(int(META["jpeg_quality"][0][0]), int(META["jpeg_quality"][0][1]) + 1))
    # Trellis wires are strung evenly: the lowest at 0.4-0.9 m, then every 0.45-0.8 m, 2-5 of them.
    first, gap = float(rng.uniform(400.0, 900.0)), float(rng.uniform(450.0, 800.0))
    n_wires = int(rng.integers(2, 6))
    v["wire_heights_mm"] = tuple(h for h in (first + k * gap for k in range(n_wires))
                                 if h <= META["wire_heights_mm"][0][1]) or (first, first + gap)
    # A net hangs above the tallest tree the block can have, on posts that reach it.
    net = bool(rng.random() < P_NET)
    v["hail_net_opacity"] = float(rng.uniform(0.15, META["hail_net_opacity"][0][1])) if net else 0.0
    v["hail_net_height_mm"] = float(np.clip(v["tree_height_clip_mm"][1] + rng.uniform(500.0, 1400.0),
                                            *META["hail_net_height_mm"][0]))
    v["hail_net_rgb"] = _colour(rng, "hail_net_rgb")
    if net:
        v["post_height_range_mm"] = (v["hail_net_height_mm"], v["hail_net_height_mm"])
        # The net takes 6-24 % of the direct sun, by its opacity.
        shade = 1.0 - 0.4 * v["hail_net_opacity"]
        v["sun_strength_range"] = tuple(max(META["sun_strength_range"][0][0], s * shade)
                                        for s in v["sun_strength_range"])
    else:
        v["post_height_range_mm"] = _sub(rng, "post_height_range_mm")
    for name in ("bark_hsv", "leaf_hsv"):
        v[name] = _colour(rng, name, rgb=False)
    for name in ("sun_sky_top", "sun_sky_horizon", "hedge_rgb", "soil_rgb"):
        v[name] = _colour(rng, name)
    v["grass_rgb"] = (_colour(rng, "grass_rgb.0"), _colour(rng, "grass_rgb.1"))
    kind = str(rng.choice(list(FRUIT_KINDS), p=FRUIT_P))
    fk = FRUIT_KINDS[kind]
    (alo, ahi), = fk["amount"]
    a = sorted(float(x) for x in rng.uniform(alo, ahi, 2))
    v["fruit_colour"] = (_hsv(rng, fk["base"]), _hsv(rng, fk["blush"]), (a[0], max(a[1], a[0] + 0.05)))
    v["cultivars"], v["cultivar_p"] = (kind,), (1.0,)
    v["texture_variant"] = int(rng.choice(TEXTURE_VARIANTS))
    return Style(**v)


def _in(x: float, lo: float, hi: float, tol: float = 1e-9) -> bool:
    return lo - tol <= x <= hi + tol


def _hsv_of(rgb: Sequence[float]) -> tuple[float, float, float]:
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    return h * 360.0, s, v


def _hsv_in(hsv: Sequence[float], box: tuple[tuple[float, float], ...]) -> bool:
    (hl, hh), (sl, sh), (vl, vh) = box
    # grey has no hue; a hue box reaching past 360 also holds hue - 360
    hue_ok = hsv[1] < 1e-6 or any(_in(hsv[0] + k, hl, hh, 1e-4) for k in (0.0, 360.0))
    return hue_ok and _in(hsv[1], sl, sh, 1e-6) and _in(hsv[2], vl, vh, 1e-6)


def out_of_range(style: Style) -> list[str]:
    """Every field of a drawn style that leaves its meta-range, or breaks a rule between fields; [] if none."""
    bad: list[str] = []
    d = style.as_dict()
    for name, comps in META.items():
        if d[name] is None:
            bad.append(f"{name}: not drawn")
            continue
        flat = list(np.ravel(d[name]))
        if name == "wire_heights_mm":
            comps = comps * len(flat)
            if not 2 <= len(flat) <= 5 or flat != sorted(flat):
                bad.append(f"{name}: {flat}")
        if len(flat) != len(comps) or not all(_in(float(x), lo, hi) for x, (lo, hi) in zip(flat, comps)):
            bad.append(f"{name}: {d[name]} not within {comps}")
        elif len(comps) == 2 and comps[0] == comps[1] and flat[0] > flat[1]:
            bad.append(f"{name}: low {flat[0]} > high {flat[1]}")
    if abs(sum(style.shank_profile) - 1.0) > 1e-9 or abs(sum(style.hedge_mix) - 1.0) > 1e-9:
        bad.append("shank_profile and hedge_mix must each sum to 1")
    if style.sunny_p not in (0.0, 1.0) or style.lean_max_deg < style.lean_sigma_deg:
        bad.append("sunny_p is 0 or 1; lean_max_deg >= lean_sigma_deg")
    if style.hail_net_opacity and (style.hail_net_opacity < 0.15
                                   or style.hail_net_height_mm < style.tree_height_clip_mm[1] + 500.0 - 1e-6):
        bad.append(f"hail net {style.hail_net_opacity} at {style.hail_net_height_mm} mm")
    if style.texture_variant not in TEXTURE_VARIANTS:
        bad.append(f"texture_variant {style.texture_variant}")
    for name, kinds in COLOURS.items():
        field_name, _, k = name.partition(".")
        value = d[field_name][int(k)] if k else d[field_name]
        hsv = value if name in ("bark_hsv", "leaf_hsv") else _hsv_of(value)
        if not any(_hsv_in(hsv, box) for box in kinds.values()):
            bad.append(f"{name}: {value} (HSV {hsv}) in none of {kinds}")
    kind = style.cultivars[0]
    fk = FRUIT_KINDS.get(kind)
    if fk is None or style.fruit_colour is None:
        bad.append(f"fruit: kind {kind!r}, colour {style.fruit_colour}")
    else:
        base, blush, (a0, a1) = style.fruit_colour
        (alo, ahi), = fk["amount"]
        if not (_hsv_in(base, fk["base"]) and _hsv_in(blush, fk["blush"]) and alo <= a0 <= a1 <= ahi + 0.05):
            bad.append(f"fruit {kind}: {style.fruit_colour}")
    drawn = {f.name for f in fields(Style)} - {"name", "cultivars", "cultivar_p", "fruit_colour", "texture_variant"}
    missing = drawn - set(META) - {n.partition(".")[0] for n in COLOURS}
    if missing:
        bad.append(f"fields with no meta-range: {sorted(missing)}")
    return bad


def meta_table() -> str:
    """The meta-ranges as a markdown table (docs/sim_styles.md carries its output)."""
    rows = ["| field | meta-range |", "|---|---|"]
    for name, comps in META.items():
        kind = "sub-range of" if len(comps) == 2 and comps[0] == comps[1] else ""
        text = f"{comps[0][0]:g} - {comps[0][1]:g}" if kind or len(comps) == 1 else \
            ", ".join(f"{lo:g}-{hi:g}" for lo, hi in comps)
        rows.append(f"| `{name}` | {kind + ' ' if kind else ''}{text}{' (age-linked)' if name in AGE_LINKED else ''} |")
    for name, kinds in {**COLOURS, **{f"fruit: {k}": v for k, v in FRUIT_KINDS.items()}}.items():
        text = "; ".join(f"{kind}: " + ", ".join(f"{lo:g}-{hi:g}" for lo, hi in box) for kind, box in kinds.items())
        rows.append(f"| `{name}` (HSV) | {text} |")
    return "\n".join(rows)
