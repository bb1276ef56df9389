"""The orchard scene: a row of tall-spindle apple trees seen by a phone on a tripod.

World frame W (mm): the tripod's level frame. Origin at the main camera's optical centre, X right along
the row, Y down (gravity), Z forward, horizontal, towards the tree row. The ground is the plane
Y = camera_height_mm; the front row stands on Z = distance_mm, the back row 3.5 m further.

Every random choice is drawn from the one np.random.Generator passed in, in a fixed order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from applepheno.sim.styles import DEFAULT, Style

ROW_SPACING_MM = 3500.0  # section 2.1 (the default style's; Scene.style.row_spacing_mm is the scene's)

# The paper's mean ratio of ground (graft) diameter to trunk diameter (section 2.7).
GROUND_TO_TRUNK_RATIO = 2.18


@dataclass
class Tube:
    """A straight tube with a radius profile along its axis: trunk, branch or post.

    r(s) = np.interp(s, s_knots, r_knots) for s in [0, length_mm] measured from p0 along `axis`.
    """

    p0: np.ndarray
    axis: np.ndarray  # unit vector
    length_mm: float
    s_knots: np.ndarray
    r_knots: np.ndarray
    material: str  # "bark" or "post"
    color: np.ndarray  # linear RGB in [0, 1]
    tex_offset: tuple[float, float]
    tree: int  # index into Scene.trees, -1 for posts
    kind: str  # "trunk", "branch", "post"
    obj_id: int = 0

    def radius_mm(self, s: np.ndarray | float) -> np.ndarray:
        return np.interp(s, self.s_knots, self.r_knots)

    def point(self, s: float) -> np.ndarray:
        return self.p0 + s * self.axis


@dataclass
class Fruit:
    """An apple: a spheroid, equatorial radius along the horizontal, polar radius along `axis`."""

    center: np.ndarray
    axis: np.ndarray  # unit, near world "up" (-Y)
    r_equator_mm: float
    r_polar_mm: float
    base_color: np.ndarray
    blush_color: np.ndarray
    blush_dir: np.ndarray  # unit, the sunny side of the fruit
    blush_amount: float
    tex_offset: tuple[float, float]
    tree: int
    motion_mm: np.ndarray  # displacement between the main and the ultra-wide exposure
    obj_id: int = 0

    @property
    def horizontal_diameter_mm(self) -> float:
        return 2.0 * self.r_equator_mm

    @property
    def vertical_diameter_mm(self) -> float:
        return 2.0 * self.r_polar_mm


@dataclass
class Leaves:
    """Many flat elliptical leaves: centre, half-length and half-width vectors, colour."""

    center: np.ndarray  # (N, 3)
    half_u: np.ndarray  # (N, 3) along the midrib
    half_v: np.ndarray  # (N, 3)
    color: np.ndarray  # (N, 3) linear RGB
    motion_mm: np.ndarray  # (N, 3)
    tree: int
    obj_id: int = 0


@dataclass
class Tree:
    index: int
    row: int  # 0 front (target row), 1 back row
    base_mm: np.ndarray  # root: trunk axis at the ground
    axis: np.ndarray  # unit trunk (leader) direction, up-ish
    lean_deg: float
    lean_azimuth_deg: float  # direction of lean around the vertical, 0 = +X (right), 90 = away from camera
    graft_height_mm: float  # along the axis from the root
    trunk_diameter_mm: float  # at 10 cm above the graft
    ground_diameter_mm: float  # at the graft union
    first_branch_s_mm: float  # along the axis
    height_mm: float  # vertical, root to top of the highest branch
    trunk: Tube
    branches: list[Tube]
    leaves: Leaves
    fruits: list[Fruit]


@dataclass
class Wire:
    p0: np.ndarray
    p1: np.ndarray
    radius_mm: float
    obj_id: int = 0


@dataclass
class Light:
    sunny: bool
    sun_dir: np.ndarray  # unit vector towards the sun (world)
    sun: float  # direct light strength
    ambient: float
    sky_top: np.ndarray  # linear RGB
    sky_horizon: np.ndarray
    cloud_cover: float  # 0..1
    tint: np.ndarray  # white balance of the light


@dataclass
class Knobs:
    """Realism knobs and their drawn values; everything lands in truth.json."""

    distance_range_mm: tuple[float, float] = (2000.0, 3500.0)
    misalign_max_deg: float = 0.3
    pitch_max_deg: float = 3.0
    roll_max_deg: float = 3.0
    uw_exposure_range: tuple[float, float] = (0.68, 0.85)  # ultra-wide darker (Fig. 5)
    uw_color_shift: float = 0.04  # per-channel gain spread
    uw_vignetting: float = 0.25  # corner darkening of the ultra-wide
    noise_sigma: float = 1.5  # 8-bit DN, main camera; the smaller ultra-wide pixels get 1.6x
    jpeg_quality: int = 92
    lens_blur_px: float = 0.6  # Gaussian sigma of lens + demosaicing blur, px of each photo
    uw_distortion: float = 1.0  # scale of the ultra-wide barrel distortion (0 = pinhole)
    fruit_motion_mm: float = 1.5  # max displacement between exposures
    leaf_motion_mm: float = 4.0
    aim_to_fit: bool = True  # tilt the phone up just enough to fit the tree top in the main view
    # A phone unit: its module rotation and ultra-wide distortion are the same in every photo it takes
    # (unit_knobs() draws them); None draws them per pair.
    unit_misalign_deg: tuple[float, float, float] | None = None
    unit_distortion_android: tuple[float, float, float, float, float] | None = None
    pitch_deg: float | None = None  # the phone's exact pitch (posture studies) instead of aim + tripod error
    # A photo held in landscape: "left" or "right" is where the phone's top points (the rig rolls by 90 degrees).
    landscape: str | None = None
    # Aim and step back as a landscape photo must (its vertical view is the portrait's horizontal one), also
    # for a portrait photo: the portrait twin of a landscape capture, from the same place.
    fit_landscape: bool = False

    @staticmethod
    def ideal() -> Knobs:
        """No realism: pinhole cameras, aligned modules, level phone, nothing moves, no noise."""
        return Knobs(misalign_max_deg=0.0, pitch_max_deg=0.0, roll_max_deg=0.0, uw_exposure_range=(1.0, 1.0),
                     uw_color_shift=0.0, uw_vignetting=0.0, noise_sigma=0.0, jpeg_quality=97, lens_blur_px=0.0,
                     uw_distortion=0.0, fruit_motion_mm=0.0, leaf_motion_mm=0.0)


@dataclass
class Rig:
    """Where the phone is and how its two cameras sit (drawn from the knobs)."""

    camera_height_mm: float
    distance_mm: float  # main camera centre to the target trunk axis at the ground, horizontally
    pitch_deg: float  # up positive: aim + random
    aim_pitch_deg: float
    roll_deg: float
    misalign_deg: tuple[float, float, float]  # ultra-wide module rotation about X, Y, Z (camera2 Euler)
    uw_gain: float
    uw_color_gain: tuple[float, float, float]
    uw_distortion_android: tuple[float, float, float, float, float]  # upright, Android order k1 k2 k3 p1 p2
    noise_sigma: float
    jpeg_quality: int
    noise_seed: int
    datetime: str  # EXIF DateTimeOriginal


@dataclass
class Scene:
    seed: int | None
    knobs: Knobs
    rig: Rig
    light: Light
    trees: list[Tree]
    posts: list[Tube]
    wires: list[Wire]
    ground_y_mm: float
    row_z_mm: float
    soil_half_width_mm: float
    hedge_z_mm: float  # a far foliage wall: rows beyond the back row
    hedge_top_mm: float  # height above ground
    target: int  # index of the measured tree
    objects: list[tuple[str, int, int]] = field(default_factory=list)  # obj_id -> (kind, tree, index)
    extra_fruits: list[Fruit] = field(default_factory=list)  # test objects that belong to no tree
    cultivar: str = "red"  # fruit colour style of the block (FRUIT_STYLES)
    texel_scale: float = 1.0  # background texture scale: a landscape km away needs texels metres wide
    landscape: bool = False  # the hedge is a far slope of fields and woods (calibration captures)
    style: Style = DEFAULT  # the look: tree shapes, colours, textures, sky, ground, rig, light (sim/styles.py)

    def all_fruits(self) -> list[Fruit]:
        return [f for t in self.trees for f in t.fruits] + self.extra_fruits

    def all_tubes(self) -> list[Tube]:
        return [tb for t in self.trees for tb in (t.trunk, *t.branches)] + self.posts


# --- helpers -----------------------------------------------------------------------------------------

def unit(v: np.ndarray) -> np.ndarray:
    if v.ndim == 1:
        return v / math.sqrt(float(v @ v))
    return v / np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross for two 3-vectors, without its generic-axis overhead (called thousands of times)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def up_vector() -> np.ndarray:
    return np.array([0.0, -1.0, 0.0])


def direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """World direction: azimuth 0 = +X, 90 = +Z (away from camera); elevation up positive."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), -math.sin(e), math.cos(e) * math.sin(a)])


def perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to `axis`, fixed in the world (so both cameras see one texture)."""
    ref = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    b1 = unit(cross3(axis, ref))
    b2 = cross3(axis, b1)
    return b1, b2


def hsv_color(rng: np.random.Generator, h: float, s: float, v: float, jitter: tuple[float, float, float],
              n: int | None = None) -> np.ndarray:
    """RGB in [0, 1] from jittered HSV (hue in degrees); one colour, or (n, 3) when n is given."""
    size = 1 if n is None else n
    hh = (h + rng.uniform(-jitter[0], jitter[0], size)) % 360.0
    ss = np.clip(s + rng.uniform(-jitter[1], jitter[1], size), 0, 1)
    vv = np.clip(v + rng.uniform(-jitter[2], jitter[2], size), 0, 1)
    # The standard HSV formula: channel k peaks where the hue is k * 120 degrees away.
    k = (np.array([5.0, 3.0, 1.0])[None, :] + hh[:, None] / 60.0) % 6.0
    rgb = vv[:, None] - (vv * ss)[:, None] * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    return rgb[0] if n is None else rgb


# --- the whole scene ----------------------------------------------------------------------------------

def make_light(rng: np.random.Generator, style: Style = DEFAULT) -> Light:
    st = style
    sunny = bool(rng.random() < st.sunny_p)
    azimuth = float(rng.uniform(*st.sun_azimuth_range_deg))
    sun_dir = direction(azimuth, float(rng.uniform(*st.sun_elevation_range_deg)))
    if sunny:
        # drawn in this order: strength, ambient, cloud cover
        strength = float(rng.uniform(*st.sun_strength_range))
        ambient = float(rng.uniform(*st.sun_ambient_range))
        return Light(True, sun_dir, strength, ambient, np.array(st.sun_sky_top), np.array(st.sun_sky_horizon),
                     float(rng.uniform(*st.sun_cloud_range)), np.array(st.sun_tint))
    grey = float(rng.uniform(*st.overcast_grey_range))
    (t0, t1, t2), (h0, h1, h2) = st.overcast_sky_top, st.overcast_sky_horizon
    # grey * 1.0 is grey exactly, so the default's horizon [grey, grey, grey * 1.02] is unchanged
    return Light(False, sun_dir, float(rng.uniform(*st.overcast_strength_range)),
                 float(rng.uniform(*st.overcast_ambient_range)),
                 np.array([grey * t0, grey * t1, grey * t2]), np.array([grey * h0, grey * h1, grey * h2]),
                 float(rng.uniform(*st.overcast_cloud_range)), np.array(st.overcast_tint))


def fit_distance_and_tilt(tree_height_mm: float, camera_height_mm: float, distance_mm: float,
                          vfov_half_deg: float, max_distance_mm: float = 5000.0) -> tuple[float, float, float]:
    """Distance, upward tilt and the tilt slack (deg) that keep root and top of the tree in the main view.

    The phone looks horizontally when the tree fits that way; otherwise it tilts up just enough, and if
    root and top do not fit in the field at all it moves back (up to max_distance_mm). Margins cover
    leaves above the top and the crown reaching towards the camera; the slack is how much more the phone
    may tilt either way with the tree still in view.
    """
    half = math.radians(0.94 * vfov_half_deg)
    top = tree_height_mm + 200.0 - camera_height_mm
    bottom = camera_height_mm + 120.0

    def extent(d: float) -> tuple[float, float]:
        return math.atan2(top, d - 300.0), math.atan2(bottom, d - 150.0)

    d = distance_mm
    while sum(extent(d)) > 2 * half and d < max_distance_mm:
        d = min(max_distance_mm, d + 50.0)
    up, down = extent(d)
    tilt = max(0.0, up - half) - max(0.0, down - half)
    slack = max(0.0, half - max(up - tilt, down + tilt))
    return d, math.degrees(tilt), math.degrees(slack)


def draw_uw_distortion(rng: np.random.Generator, scale: float) -> tuple[float, float, float, float, float]:
    """An ultra-wide's barrel distortion, Android order (k1, k2, k3, p1, p2), `scale` x the typical size."""
    return (float(scale * rng.uniform(0.02, 0.05)), float(scale * rng.uniform(-0.004, 0.008)), 0.0,
            float(scale * rng.uniform(-3e-4, 3e-4)), float(scale * rng.uniform(-3e-4, 3e-4)))


def unit_knobs(knobs: Knobs, unit_seed: int) -> Knobs:
    """`knobs` for the phone unit `unit_seed`: one module rotation (uniform within +-misalign_max_deg per
    axis) and one ultra-wide distortion, the same for every pair and calibration capture of that unit."""
    rng = np.random.default_rng([int(unit_seed), 0x0417])
    mis = tuple(float(v) for v in rng.uniform(-knobs.misalign_max_deg, knobs.misalign_max_deg, 3))
    kappa = draw_uw_distortion(rng, knobs.uw_distortion)
    return replace(knobs, unit_misalign_deg=mis, unit_distortion_android=kappa)


def make_rig(rng: np.random.Generator, knobs: Knobs, tree_height_mm: float, distance_mm: float | None,
             vfov_half_deg: float, style: Style = DEFAULT) -> Rig:
    cam_h = float(rng.uniform(*style.camera_height_range_mm))
    dist = float(distance_mm if distance_mm is not None else rng.uniform(*knobs.distance_range_mm))
    aim, slack = 0.0, knobs.pitch_max_deg
    if knobs.aim_to_fit:
        # A tall tree seen by a narrow camera may need the photographer to step back beyond 4 m.
        dist, aim, slack = fit_distance_and_tilt(tree_height_mm, cam_h, dist, vfov_half_deg,
                                                 max(5000.0, knobs.distance_range_mm[1]))
    # The tripod's pitch error, as large as the knob allows without losing the root or the top.
    pitch = aim + float(rng.uniform(-1.0, 1.0)) * min(knobs.pitch_max_deg, slack)
    roll = float(rng.uniform(-knobs.roll_max_deg, knobs.roll_max_deg))
    if knobs.landscape is not None:
        # Positive roll turns the image content counter-clockwise, as a phone turned clockwise (top right) sees.
        roll += {"right": 90.0, "left": -90.0}[knobs.landscape]
    mis = tuple(float(v) for v in rng.uniform(-knobs.misalign_max_deg, knobs.misalign_max_deg, 3))
    gain = float(rng.uniform(*knobs.uw_exposure_range))
    cg = tuple(float(v) for v in 1.0 + rng.uniform(-knobs.uw_color_shift, knobs.uw_color_shift, 3))
    kappa = draw_uw_distortion(rng, knobs.uw_distortion)
    # the per-pair draws above still happen, so a unit or a fixed pitch changes nothing else in the scene
    if knobs.unit_misalign_deg is not None:
        mis = tuple(float(v) for v in knobs.unit_misalign_deg)
    if knobs.unit_distortion_android is not None:
        kappa = tuple(float(v) for v in knobs.unit_distortion_android)
    if knobs.pitch_deg is not None:
        pitch = float(knobs.pitch_deg)
    day = int(rng.integers(0, 60))
    secs = int(rng.integers(8 * 3600, 18 * 3600))
    month, dom = (6, 15 + day) if day < 16 else (7 if day < 47 else 8, (day - 16) % 31 + 1)
    stamp = f"2022:{month:02d}:{dom:02d} {secs // 3600:02d}:{secs // 60 % 60:02d}:{secs % 60:02d}"
    return Rig(cam_h, dist, pitch, aim, roll, mis, gain, cg, kappa, knobs.noise_sigma, knobs.jpeg_quality,
               int(rng.integers(0, 2**31 - 1)), stamp)


def style_knobs(style: Style, knobs: Knobs | None = None) -> Knobs:
    """`knobs` (default Knobs()) with the style's camera distance range: the distance is part of the look.

    A style that sets its own tripod error, blur, noise or JPEG quality (the random look) overrides the
    knobs' too; the fixed looks leave them None, so their knobs stay what they were.
    """
    k = replace(knobs or Knobs(), distance_range_mm=tuple(style.distance_range_mm))
    for name in ("pitch_max_deg", "roll_max_deg", "lens_blur_px", "noise_sigma", "jpeg_quality"):
        value = getattr(style, name)
        if value is not None:
            setattr(k, name, value)
    return k


def make_scene(rng: np.random.Generator, knobs: Knobs | None = None, seed: int | None = None,
               vfov_half_deg: float = 33.0, distance_mm: float | None = None, detail: float = 1.0,
               wide: bool = True, style: Style = DEFAULT) -> Scene:
    """A front row of trees (the target in the middle), a back row, posts, wires, a far hedge.

    `vfov_half_deg` is the main camera's half vertical field of view (for aiming); `detail` scales the
    number of leaves; `wide=False` leaves out the trees only the ultra-wide can see (training images).
    `style` is the look (sim/styles.py); the camera distance comes from the knobs (style_knobs gives the
    style's). Every style draws from `rng` in the same order, so DEFAULT gives the bytes it always gave.
    """
    from applepheno.sim.trees import make_tree  # trees.py is built on this module's types

    st = style
    knobs = knobs or Knobs()
    target_height = float(rng.uniform(*st.tree_height_range_mm))
    rig = make_rig(rng, knobs, target_height, distance_mm, vfov_half_deg, st)
    light = make_light(rng, st)
    ground_y = rig.camera_height_mm
    row_z = rig.distance_mm
    row_spacing = st.row_spacing_mm
    spacing = float(rng.uniform(*st.tree_spacing_range_mm))
    # One cultivar per orchard block (default: Gala-like red, green, yellow); apples still vary one by one.
    cultivar = str(rng.choice(list(st.cultivars), p=list(st.cultivar_p)))
    lo_h, hi_h = st.tree_height_clip_mm
    trees: list[Tree] = []
    target = 0
    n_front, n_back = (3, 5) if wide else (2, 3)
    # Without the ultra-wide, trees beyond the main camera's side edges are not made at all (portrait 3:4
    # field; a crown reaches ~1.1 m from its trunk).
    tan_h = 0.75 * math.tan(math.radians(vfov_half_deg)) * 1.05

    def unseen(x: float, z: float) -> bool:
        return not wide and abs(x) > z * tan_h + 1300.0

    for k in range(-n_front, n_front + 1):
        x = k * spacing + rng.uniform(-120.0, 120.0) if k else 0.0
        z = row_z + (rng.uniform(-80.0, 80.0) if k else 0.0)
        h = target_height if k == 0 else float(np.clip(target_height + rng.normal(0, 250.0), lo_h, hi_h))
        if unseen(x, z):
            continue
        tree = make_tree(rng, len(trees), 0, (x, z), ground_y, h, leaf_count_scale=detail, cultivar=cultivar,
                         style=st)
        if k == 0:
            target = len(trees)
            # Centre the tree in view: shift it so the crown middle sits on the optical axis.
            mid = tree.trunk.point(tree.trunk.length_mm * 0.5)
            _shift_tree(tree, np.array([-mid[0], 0.0, 0.0]))
        trees.append(tree)
    back_shift = float(rng.uniform(0.0, spacing))
    for k in range(-n_back, n_back + 1):
        x = k * spacing + back_shift + rng.uniform(-100.0, 100.0)
        h = float(np.clip(target_height + rng.normal(0, 300.0), lo_h, hi_h))
        n_fruit = int(rng.integers(10, 40))
        if unseen(x, row_z + row_spacing):
            continue
        trees.append(make_tree(rng, len(trees), 1, (x, row_z + row_spacing), ground_y, h, leaf_scale=1.25,
                               leaf_count_scale=0.45 * detail, n_fruit=n_fruit, cultivar=cultivar, style=st))

    # Trellis: a post every ~9 m somewhere along each row, wires at fixed heights.
    posts: list[Tube] = []
    wires: list[Wire] = []
    for z in (row_z - 150.0, row_z + row_spacing - 150.0):
        post_spacing = float(rng.uniform(*st.post_spacing_range_mm))
        x0 = float(rng.uniform(-post_spacing, 0.0))
        # A photographer does not pick a tree hidden behind a post: keep posts off the target's trunk.
        near = x0 - post_spacing * round(x0 / post_spacing)
        if abs(near) < 700.0:
            x0 += math.copysign(700.0, near if near else 1.0) - near
        concrete = bool(rng.random() < st.post_concrete_p)
        color = np.array([0.55, 0.55, 0.52]) if concrete else hsv_color(rng, 30.0, 0.35, 0.42, (5, 0.05, 0.05))
        post_h = float(rng.uniform(*st.post_height_range_mm))
        r = float(rng.uniform(*st.post_radius_range_mm))
        for j in range(-2, 3):
            x = x0 + j * post_spacing
            posts.append(Tube(np.array([x, ground_y, z]), up_vector(), post_h, np.array([0.0, post_h]),
                              np.array([r, r * 0.95]), "post", color, (float(rng.uniform(0, 1e4)), 0.0), -1,
                              "post"))
        for h in st.wire_heights_mm:
            wires.append(Wire(np.array([-30000.0, ground_y - h, z]), np.array([30000.0, ground_y - h, z]),
                              st.wire_radius_mm))

    scene = Scene(seed=seed, knobs=knobs, rig=rig, light=light, trees=trees, posts=posts, wires=wires,
                  ground_y_mm=ground_y, row_z_mm=row_z,
                  soil_half_width_mm=float(rng.uniform(*st.soil_half_width_range_mm)),
                  hedge_z_mm=row_z + st.hedge_rows * row_spacing,
                  hedge_top_mm=float(rng.uniform(*st.hedge_top_range_mm)),
                  target=target, cultivar=cultivar, style=st)
    scale_motion(scene)
    assign_ids(scene)
    return scene


def _shift_tree(tree: Tree, delta: np.ndarray) -> None:
    tree.base_mm = tree.base_mm + delta
    tree.trunk.p0 = tree.trunk.p0 + delta
    for br in tree.branches:
        br.p0 = br.p0 + delta
    tree.leaves.center = tree.leaves.center + delta
    for f in tree.fruits:
        f.center = f.center + delta


def scale_motion(scene: Scene) -> None:
    """Turn unit random motions into mm with the knobs (so a knob of 0 freezes the scene)."""
    for t in scene.trees:
        t.leaves.motion_mm = t.leaves.motion_mm * scene.knobs.leaf_motion_mm
        for f in t.fruits:
            f.motion_mm = f.motion_mm * scene.knobs.fruit_motion_mm


def assign_ids(scene: Scene) -> None:
    """Object ids for the id buffer; 0 is background (sky, ground, hedge), 1 the wires."""
    scene.objects = [("background", -1, 0), ("wire", -1, 0)]
    for w in scene.wires:
        w.obj_id = 1

    def add(kind: str, tree: int, index: int) -> int:
        scene.objects.append((kind, tree, index))
        return len(scene.objects) - 1

    for t in scene.trees:
        t.trunk.obj_id = add("trunk", t.index, 0)
        for j, br in enumerate(t.branches):
            br.obj_id = add("branch", t.index, j)
        t.leaves.obj_id = add("leaves", t.index, 0)
        for j, f in enumerate(t.fruits):
            f.obj_id = add("fruit", t.index, j)
    for j, p in enumerate(scene.posts):
        p.obj_id = add("post", -1, j)
    for j, f in enumerate(scene.extra_fruits):
        f.obj_id = add("fruit", -1, j)
