"""Looks of the synthetic orchard: every constant of tree shape, colour, texture, sky, ground, camera and
light that differs between looks, as one frozen parameter set.

DEFAULT is the look the detector is trained on and the measuring rules are tuned on; its values are the
renderer's original constants, drawn in the original order, so a seed gives the same bytes as before
looks existed. HELDOUT is the project's own out-of-distribution test: an older, planar, overcast block of
yellow and bicoloured apples seen from a low tripod further away. No detector is trained on it and no rule
is tuned on it (docs/sim_styles.md): its renders and the seeds reserved for it stay out of every training
and tuning set.

Ranges are (low, high) of a uniform draw unless named otherwise; colours are (hue deg, sat, val) with a
jitter of the same form, or linear RGB in [0, 1].
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

# Seeds of the held-out test pairs: never used to render training or tuning data (`sim dataset` refuses them).
HELDOUT_SEEDS = range(9700, 9800)

HSV = tuple[float, float, float]
Range = tuple[float, float]
RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Style:
    name: str
    # --- the block and the rig (sim/scene.py) ---
    tree_height_range_mm: Range = (2000.0, 3800.0)  # target tree, root to top
    tree_height_clip_mm: Range = (1900.0, 3900.0)  # its neighbours, drawn around it
    tree_spacing_range_mm: Range = (1400.0, 2200.0)  # along the row
    row_spacing_mm: float = 3500.0  # front row to back row (the paper, section 2.1)
    cultivars: tuple[str, ...] = ("red", "green", "yellow")  # FRUIT_STYLES names, one drawn per block
    cultivar_p: tuple[float, ...] = (0.6, 0.2, 0.2)
    soil_half_width_range_mm: Range = (450.0, 800.0)  # bare strip under each row; the rest is grass
    hedge_rows: float = 2.0  # the far foliage wall stands this many row spacings behind the front row
    hedge_top_range_mm: Range = (2400.0, 3400.0)
    camera_height_range_mm: Range = (1000.0, 1500.0)  # tripod: main camera above the ground
    distance_range_mm: Range = (2000.0, 3500.0)  # camera to the target tree (Knobs.distance_range_mm)
    # --- light (make_light) ---
    sunny_p: float = 0.45
    sun_azimuth_range_deg: Range = (-160.0, -20.0)  # 0 = +X (right), -90 = behind the photographer
    sun_elevation_range_deg: Range = (20.0, 65.0)
    sun_strength_range: Range = (0.75, 0.95)
    sun_ambient_range: Range = (0.30, 0.42)
    sun_sky_top: RGB = (0.25, 0.45, 0.85)
    sun_sky_horizon: RGB = (0.72, 0.82, 0.95)
    sun_cloud_range: Range = (0.0, 0.45)
    sun_tint: RGB = (1.0, 0.97, 0.92)
    overcast_grey_range: Range = (0.70, 0.88)
    overcast_strength_range: Range = (0.12, 0.3)
    overcast_ambient_range: Range = (0.62, 0.8)
    overcast_sky_top: RGB = (0.82, 0.85, 0.9)  # x grey
    overcast_sky_horizon: RGB = (1.0, 1.0, 1.02)  # x grey
    overcast_cloud_range: Range = (0.6, 1.0)
    overcast_tint: RGB = (0.96, 0.98, 1.0)
    # How much the trees' cast shadows darken the ground (sim/background.py _shadow_map): sun, and the
    # overcast sky's faint pool under each crown.
    sun_shadow_strength: float = 0.55
    overcast_shadow_strength: float = 0.25
    # --- tree architecture (sim/trees.py make_tree) ---
    lean_sigma_deg: float = 6.0  # |N(0, sigma)|, capped
    lean_max_deg: float = 15.0
    trunk_diameter_range_mm: Range = (20.0, 60.0)  # 10 cm above the graft
    ground_ratio_mean: float = 2.18  # graft-union diameter / trunk diameter (the paper, section 2.7)
    ground_ratio_sigma: float = 0.18
    ground_ratio_clip: Range = (1.75, 2.7)
    graft_height_range_mm: Range = (100.0, 300.0)  # along the trunk from the root: the shank's length
    union_sigma_range_mm: Range = (22.0, 36.0)  # half-width of the union bulge (gaussian sigma)
    top_diameter_range_mm: Range = (7.0, 11.0)  # leader at the top
    # Below the union the bulge is (floor + rise * gaussian) of its height: (0.45, 0.55) falls to 45 % at the
    # soil; (1, 0) would be a cylinder as thick as the union.
    shank_profile: tuple[float, float] = (0.45, 0.55)
    root_flare: float = 0.12  # extra diameter at the soil, fraction of the union's
    root_flare_mm: float = 25.0  # e-folding height of the flare
    first_branch_range_mm: Range = (550.0, 900.0)  # along the trunk
    branch_count_range: tuple[int, int] = (14, 28)  # integers(lo, hi): hi exclusive
    branch_length_range_mm: Range = (450.0, 800.0)  # the longest (lowest) scaffold
    branch_taper: float = 0.75  # the top scaffold is (1 - taper) x the longest
    branch_spiral_deg: float = 137.5  # divergence between successive scaffolds
    across_row_squash: float = 0.6  # Z component of scaffold directions: narrow across the row
    branch_elevation_range_deg: Range = (-25.0, 15.0)
    branch_droop_range_deg: Range = (10.0, 35.0)  # the outer piece bends down under fruit load
    branch_base_radius_range: Range = (0.35, 0.55)  # x the leader's radius where it starts
    branch_tip_radius_mm: float = 2.5
    branch_bend: float = 0.55  # fraction of the scaffold before the bend
    # --- bark (colour here, texture in sim/primitives.py) ---
    bark_hsv: HSV = (28.0, 0.3, 0.46)
    bark_jitter: HSV = (8.0, 0.1, 0.08)
    bark_texel_mm: float = 0.6
    bark_grain_texel_mm: float = 0.15
    bark_mix: tuple[float, float, float, float, float] = (0.74, 0.2, 0.1, 0.06, 0.35)  # base, plates, grain,
    # streaks, lenticels
    bark_blotch: float = 0.07  # red-green tint of bark blotches
    rootstock_darker: float = 0.08
    # --- leaves (_make_leaves) ---
    leaf_anchor_step_mm: float = 40.0  # one leaf cluster per this much scaffold
    leaf_leader_step_mm: float = 45.0
    leaves_per_cluster: tuple[int, int] = (4, 9)  # integers(lo, hi)
    petiole_range_mm: Range = (30.0, 110.0)
    leaf_half_length_range_mm: Range = (28.0, 45.0)
    leaf_width_ratio_range: Range = (0.42, 0.55)
    leaf_hsv: HSV = (95.0, 0.6, 0.5)
    leaf_jitter: HSV = (14.0, 0.15, 0.15)
    # --- fruit (_make_fruits; skin texture in sim/primitives.py) ---
    fruit_count_range: tuple[int, int] = (20, 81)  # integers(lo, hi) on the front row
    fruit_diameter_range_mm: Range = (55.0, 95.0)  # equatorial
    fruit_shape_range: Range = (0.84, 1.06)  # polar / equatorial diameter
    fruit_hang_range_mm: Range = (15.0, 45.0)  # stalk: below the branch
    fruit_side_mm: float = 40.0  # sideways off the branch
    fruit_texel_mm: float = 0.35
    # --- textures, sky and ground (sim/textures.py, sim/background.py) ---
    texture_variant: int = 0  # another realisation (and shape) of the noise tiles
    hedge_rgb: RGB = (0.17, 0.29, 0.10)
    hedge_mix: tuple[float, float] = (0.85, 0.15)  # hedge colour and sky horizon colour: aerial perspective
    hedge_shade_low: float = 0.45  # darkening at the bottom of the far rows
    hedge_texel_mm: float = 9.0
    hedge_crown_mm: float = 1500.0  # period of the bumps on the hedge's top
    grass_rgb: tuple[RGB, RGB] = ((0.20, 0.36, 0.10), (0.40, 0.42, 0.16))  # lush to dry
    grass_dry: tuple[float, float] = (0.5, 0.35)  # dry share = clip(a + b * noise)
    soil_rgb: RGB = (0.42, 0.33, 0.24)
    ground_detail: tuple[float, float, float] = (0.28, 0.1, 0.45)  # blades, grain, pebbles
    ground_texel_mm: float = 1.2
    ground_fade_mm: float = 3.6  # the fine texture fades out where a pixel covers more ground than this
    # --- trellis (sim/scene.py make_scene): a post every ~9 m along each row, wires at fixed heights ---
    post_spacing_range_mm: Range = (8000.0, 10000.0)
    post_concrete_p: float = 0.5  # otherwise wooden
    post_height_range_mm: Range = (3000.0, 3600.0)
    post_radius_range_mm: Range = (40.0, 55.0)
    wire_heights_mm: tuple[float, ...] = (600.0, 1200.0, 1800.0, 2500.0)  # above the ground
    wire_radius_mm: float = 1.3
    # --- hail net (sim/background.py): a flat mesh over the block, seen against the sky; 0 = no net ---
    hail_net_opacity: float = 0.0  # share of the sky it hides where its mesh is not resolved
    hail_net_rgb: RGB = (0.06, 0.06, 0.06)
    hail_net_height_mm: float = 4500.0  # above the ground
    hail_net_mesh_mm: float = 10.0  # thread spacing
    # --- fruit colour drawn for the block (base HSV, blush HSV, blush amount range) instead of a named
    # cultivar's (sim/trees.py FRUIT_STYLES); None = the cultivar's ---
    fruit_colour: tuple[HSV, HSV, Range] | None = None
    # --- camera and sensor: None = the Knobs' own value (style_knobs copies the others into the knobs) ---
    pitch_max_deg: float | None = None  # tripod pitch error
    roll_max_deg: float | None = None
    lens_blur_px: float | None = None  # Gaussian sigma
    noise_sigma: float | None = None  # 8-bit DN
    jpeg_quality: int | None = None
    focal_scale: float = 1.0  # main camera focal x this (zoom / another phone's lens); sim dataset only

    def as_dict(self) -> dict:
        return asdict(self)


DEFAULT = Style("default")

HELDOUT = Style(
    "heldout",
    # An older block, trees closer in the row (~1.3 m), back row further, on a grassed floor.
    tree_height_range_mm=(2600.0, 3900.0),
    tree_height_clip_mm=(2300.0, 3950.0),
    tree_spacing_range_mm=(1100.0, 1600.0),
    row_spacing_mm=4000.0,
    cultivars=("golden", "bicolour"),
    cultivar_p=(0.5, 0.5),
    soil_half_width_range_mm=(0.0, 150.0),
    hedge_rows=2.6,
    hedge_top_range_mm=(1600.0, 2500.0),
    # A low tripod, further away.
    camera_height_range_mm=(800.0, 1100.0),
    distance_range_mm=(3000.0, 5000.0),
    # Mostly overcast and hazy; when sunny, a low evening sun from the side.
    sunny_p=0.25,
    sun_azimuth_range_deg=(-40.0, 40.0),
    sun_elevation_range_deg=(10.0, 30.0),
    sun_strength_range=(0.6, 0.8),
    sun_ambient_range=(0.36, 0.46),
    sun_sky_top=(0.45, 0.58, 0.80),
    sun_sky_horizon=(0.84, 0.85, 0.86),
    sun_cloud_range=(0.2, 0.6),
    sun_tint=(1.0, 0.92, 0.8),
    overcast_grey_range=(0.80, 0.95),
    overcast_strength_range=(0.04, 0.14),
    overcast_ambient_range=(0.72, 0.9),
    overcast_sky_top=(0.9, 0.91, 0.93),
    overcast_sky_horizon=(1.0, 1.0, 1.0),
    overcast_cloud_range=(0.85, 1.0),
    overcast_tint=(0.94, 0.97, 1.03),
    # No thin trunks, more lean, a tall, barely swollen shank; fewer, longer, upright scaffolds in a
    # flat wall.
    lean_sigma_deg=9.0,
    lean_max_deg=20.0,
    trunk_diameter_range_mm=(28.0, 55.0),
    ground_ratio_mean=1.8,
    ground_ratio_sigma=0.15,
    ground_ratio_clip=(1.5, 2.3),
    graft_height_range_mm=(250.0, 420.0),
    union_sigma_range_mm=(30.0, 42.0),
    top_diameter_range_mm=(9.0, 14.0),
    shank_profile=(0.8, 0.2),
    root_flare=0.2,
    root_flare_mm=45.0,
    first_branch_range_mm=(750.0, 1100.0),
    branch_count_range=(9, 17),
    branch_length_range_mm=(600.0, 900.0),
    branch_taper=0.6,
    branch_spiral_deg=160.0,
    across_row_squash=0.35,
    branch_elevation_range_deg=(-5.0, 35.0),
    branch_droop_range_deg=(5.0, 20.0),
    branch_base_radius_range=(0.3, 0.45),
    branch_tip_radius_mm=3.0,
    branch_bend=0.62,
    # Grey-olive, coarsely fissured bark.
    bark_hsv=(40.0, 0.14, 0.52),
    bark_jitter=(6.0, 0.06, 0.06),
    bark_texel_mm=1.1,
    bark_grain_texel_mm=0.25,
    bark_mix=(0.74, 0.2, 0.1, 0.14, 0.15),
    bark_blotch=0.03,
    rootstock_darker=0.15,
    # Denser canopy of smaller, yellow-green leaves.
    leaf_anchor_step_mm=34.0,
    leaf_leader_step_mm=40.0,
    leaves_per_cluster=(5, 10),
    petiole_range_mm=(25.0, 90.0),
    leaf_half_length_range_mm=(20.0, 33.0),
    leaf_width_ratio_range=(0.38, 0.5),
    leaf_hsv=(74.0, 0.55, 0.6),
    leaf_jitter=(8.0, 0.12, 0.12),
    # Fewer apples, a little taller than wide, on longer stalks; broader skin stripes.
    fruit_count_range=(15, 61),
    fruit_diameter_range_mm=(60.0, 88.0),
    fruit_shape_range=(0.92, 1.1),
    fruit_hang_range_mm=(25.0, 70.0),
    fruit_side_mm=60.0,
    fruit_texel_mm=0.6,
    texture_variant=1,
    hedge_rgb=(0.21, 0.27, 0.19),
    hedge_mix=(0.6, 0.4),
    hedge_shade_low=0.25,
    hedge_texel_mm=14.0,
    hedge_crown_mm=900.0,
    grass_rgb=((0.26, 0.38, 0.12), (0.52, 0.50, 0.24)),
    grass_dry=(0.4, 0.5),
    soil_rgb=(0.36, 0.32, 0.28),
    ground_detail=(0.4, 0.08, 0.2),
    ground_texel_mm=1.6,
    ground_fade_mm=4.8,
)

STYLES = {s.name: s for s in (DEFAULT, HELDOUT)}


def get_style(style: str | Style) -> Style:
    """A Style by name (or the Style itself); an unknown name is a one-line error listing the known ones."""
    if isinstance(style, Style):
        return style
    if style not in STYLES:
        from applepheno.errors import UserError

        raise UserError(f"--style: unknown style {style!r} (known: {', '.join(STYLES)})")
    return STYLES[style]
