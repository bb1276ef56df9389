"""One apple tree: its trunk profile with the graft union, leader and laterals, leaves and fruit.

Every random choice is drawn from the generator passed in, in a fixed order: the scene's draws depend on it.
"""

from __future__ import annotations

import math

import numpy as np

from applepheno.sim.scene import (
    Fruit,
    Leaves,
    Tree,
    Tube,
    cross3,
    direction,
    hsv_color,
    perpendicular_basis,
    unit,
    up_vector,
)
from applepheno.sim.styles import DEFAULT, Style


def trunk_profile(trunk_d: float, ground_d: float, graft_s: float, sigma: float, top_d: float,
                  length: float, style: Style = DEFAULT) -> tuple[np.ndarray, np.ndarray]:
    """Radius knots of the leader: linear taper, a graft-union bulge, a thick rootstock below it.

    Knots are dense around the graft so np.interp follows the bulge to a fraction of a millimetre. The
    style's shank_profile sets the shank's shape below the union (0.45: a bulb over a tapering shank; near 1:
    a cylinder as thick as the union down to the soil).
    """
    s_ref = graft_s + 100.0

    def lin(s: np.ndarray) -> np.ndarray:
        return trunk_d + (top_d - trunk_d) * (s - s_ref) / (length - s_ref)

    amp = ground_d - lin(np.array(graft_s))
    s = np.unique(np.concatenate([np.linspace(0.0, graft_s + 6 * sigma, 121),
                                  np.linspace(graft_s + 6 * sigma, length, 40)]))
    g = np.exp(-0.5 * ((s - graft_s) / sigma) ** 2)
    floor, rise = style.shank_profile
    bump = np.where(s >= graft_s, amp * g, amp * (floor + rise * g))
    # A little root flare where the rootstock meets the soil.
    flare = style.root_flare * ground_d * np.exp(-s / style.root_flare_mm)
    d = lin(s) + bump + flare
    return s, d / 2.0


def make_tree(rng: np.random.Generator, index: int, row: int, base_xz: tuple[float, float], ground_y: float,
              height_mm: float | None = None, leaf_scale: float = 1.0, leaf_count_scale: float = 1.0,
              n_fruit: int | None = None, cultivar: str = "red", style: Style = DEFAULT) -> Tree:
    """A tall-spindle apple tree standing at base_xz on the ground, shaped and coloured by `style`."""
    up = up_vector()
    st = style
    height = float(height_mm if height_mm is not None else rng.uniform(*st.tree_height_range_mm))
    lean = float(min(abs(rng.normal(0.0, st.lean_sigma_deg)), st.lean_max_deg))
    lean_az = float(rng.uniform(0.0, 360.0))
    axis = unit(np.cos(math.radians(lean)) * up + math.sin(math.radians(lean)) * direction(lean_az, 0.0))
    base = np.array([base_xz[0], ground_y, base_xz[1]])
    trunk_d = float(rng.uniform(*st.trunk_diameter_range_mm))
    ratio = float(np.clip(rng.normal(st.ground_ratio_mean, st.ground_ratio_sigma), *st.ground_ratio_clip))
    ground_d = trunk_d * ratio
    graft_s = float(rng.uniform(*st.graft_height_range_mm))
    sigma = float(rng.uniform(*st.union_sigma_range_mm))
    top_d = float(rng.uniform(*st.top_diameter_range_mm))
    leader_len = height / math.cos(math.radians(lean))
    s_knots, r_knots = trunk_profile(trunk_d, ground_d, graft_s, sigma, top_d, leader_len, st)
    bark = hsv_color(rng, *st.bark_hsv, st.bark_jitter)
    trunk = Tube(base, axis, leader_len, s_knots, r_knots, "bark", bark,
                 (float(rng.uniform(0, 1e4)), float(rng.uniform(0, 1e4))), index, "trunk")

    # Branches: a spiral of short, near-horizontal scaffolds, longest at the bottom (tall spindle).
    first_s = float(rng.uniform(*st.first_branch_range_mm))
    n_branch = int(rng.integers(*st.branch_count_range))
    top_s = leader_len - 150.0
    max_len = float(rng.uniform(*st.branch_length_range_mm))
    branches: list[Tube] = []
    phase = float(rng.uniform(0, 360))
    b1, b2 = perpendicular_basis(axis)
    for k in range(n_branch):
        s = first_s + (top_s - first_s) * (k / max(n_branch - 1, 1)) ** 0.9 + rng.uniform(-40, 40)
        s = float(np.clip(s, first_s, top_s))
        frac = (s - first_s) / max(top_s - first_s, 1.0)
        length = max_len * (1.0 - st.branch_taper * frac) * rng.uniform(0.75, 1.2)
        az = phase + st.branch_spiral_deg * k + rng.uniform(-20, 20)
        # Tall-spindle trees are narrow across the row: squash branch directions along Z.
        d = direction(az, 0.0)
        d = unit(d * np.array([1.0, 1.0, st.across_row_squash]))
        elev = rng.uniform(*st.branch_elevation_range_deg)
        start = trunk.point(s)
        r_leader = float(trunk.radius_mm(s))
        r0 = max(3.0, r_leader * rng.uniform(*st.branch_base_radius_range))
        r_tip = st.branch_tip_radius_mm
        # Two pieces: out at `elev`, then drooping under fruit load.
        mid_len = length * st.branch_bend
        dir1 = unit(math.cos(math.radians(elev)) * d + math.sin(math.radians(elev)) * up)
        droop = elev - rng.uniform(*st.branch_droop_range_deg)
        dir2 = unit(math.cos(math.radians(droop)) * d + math.sin(math.radians(droop)) * up)
        r_mid = r0 + (r_tip - r0) * st.branch_bend
        tex = (float(rng.uniform(0, 1e4)), float(rng.uniform(0, 1e4)))
        branches.append(Tube(start, dir1, mid_len, np.array([0.0, mid_len]), np.array([r0, r_mid]), "bark",
                             bark, tex, index, "branch"))
        p_mid = start + mid_len * dir1
        branches.append(Tube(p_mid, dir2, length - mid_len, np.array([0.0, length - mid_len]),
                             np.array([r_mid, r_tip]), "bark", bark, (tex[0], tex[1] + mid_len), index, "branch"))

    # Tree height: root to the top of the highest branch (section 2.1), vertical.
    tops = [trunk.point(leader_len)] + [br.point(br.length_mm) for br in branches]
    height_true = max(float((p - base) @ up) for p in tops)

    leaves = _make_leaves(rng, index, trunk, branches, first_s, leaf_scale, leaf_count_scale, st)
    fruits = _make_fruits(rng, index, branches, n_fruit, cultivar, st)
    return Tree(index, row, base, axis, lean, lean_az, graft_s, trunk_d, float(2 * trunk.radius_mm(graft_s)),
                first_s, height_true, trunk, branches, leaves, fruits)


def _make_leaves(rng: np.random.Generator, tree: int, trunk: Tube, branches: list[Tube], first_s: float,
                 leaf_scale: float, count_scale: float, style: Style = DEFAULT) -> Leaves:
    """Leaf clusters along branches and the upper leader; leaves point outwards, random tilt."""
    anchors = []
    for br in branches:
        n = max(2, int(round(br.length_mm / style.leaf_anchor_step_mm * count_scale)))
        s = rng.uniform(0.15, 1.0, n) * br.length_mm
        anchors.append(br.p0 + s[:, None] * br.axis)
    n_lead = max(4, int(round((trunk.length_mm - first_s) / style.leaf_leader_step_mm * count_scale)))
    s = rng.uniform(first_s, trunk.length_mm, n_lead)
    anchors.append(trunk.p0 + s[:, None] * trunk.axis)
    anchor = np.concatenate(anchors)
    per = rng.integers(*style.leaves_per_cluster, len(anchor))
    centers = np.repeat(anchor, per, axis=0)
    n = len(centers)
    # Each leaf sits on a short petiole: offset 40-110 mm from its anchor in a random direction.
    off = unit(rng.normal(size=(n, 3)) * np.array([1.0, 0.7, 1.0]))
    centers = centers + off * rng.uniform(*style.petiole_range_mm, (n, 1)) * leaf_scale
    length = rng.uniform(*style.leaf_half_length_range_mm, (n, 1)) * leaf_scale  # default: leaves 56-90 mm long
    width = length * rng.uniform(*style.leaf_width_ratio_range, (n, 1))
    u_dir = unit(off + rng.normal(scale=0.6, size=(n, 3)))
    normal = unit(rng.normal(size=(n, 3)))
    v_dir = unit(np.cross(normal, u_dir))
    colors = hsv_color(rng, *style.leaf_hsv, style.leaf_jitter, n)
    motion = rng.uniform(-1.0, 1.0, (n, 3))
    return Leaves(centers, u_dir * length, v_dir * width, colors, motion, tree)


FRUIT_STYLES = {  # base hue/sat/val, blush hue/sat/val, blush amount range
    "red": ((55.0, 0.55, 0.75), (356.0, 0.85, 0.62), (0.6, 1.0)),
    "green": ((78.0, 0.65, 0.68), (30.0, 0.5, 0.6), (0.0, 0.25)),
    "yellow": ((50.0, 0.7, 0.85), (12.0, 0.75, 0.7), (0.05, 0.45)),
    # the held-out look's cultivars (sim/styles.py HELDOUT): Golden-Delicious-like, and a striped bicolour
    "golden": ((54.0, 0.72, 0.86), (32.0, 0.55, 0.8), (0.0, 0.2)),
    "bicolour": ((60.0, 0.55, 0.8), (8.0, 0.8, 0.66), (0.35, 0.8)),
}


def _make_fruits(rng: np.random.Generator, tree: int, branches: list[Tube], n_fruit: int | None,
                 cultivar: str, style: Style = DEFAULT) -> list[Fruit]:
    """Apples hanging under the branches; candidates drawn in one batch, overlapping ones rejected."""
    n = int(n_fruit if n_fruit is not None else rng.integers(*style.fruit_count_range))
    # The random look draws its block's fruit colours itself; the fixed looks name a cultivar.
    (bh, bs, bv), (rh, rs, rv), (a0, a1) = style.fruit_colour or FRUIT_STYLES[cultivar]
    up = up_vector()
    m = 2 * n
    bi = rng.integers(len(branches), size=m)
    s_frac = rng.uniform(0.1, 1.0, m)
    r_e = rng.uniform(*style.fruit_diameter_range_mm, m) / 2.0
    r_p = r_e * rng.uniform(*style.fruit_shape_range, m)  # default: a little wider than tall
    hang = rng.uniform(*style.fruit_hang_range_mm, m)
    side = rng.uniform(-1.0, 1.0, m) * style.fruit_side_mm
    tilt = unit(up + rng.normal(scale=0.08, size=(m, 3)))
    base = hsv_color(rng, bh, bs, bv, (6.0, 0.08, 0.08), m)
    blush = hsv_color(rng, rh, rs, rv, (6.0, 0.08, 0.1), m)
    blush_dir = unit(rng.normal(size=(m, 3)) + np.array([0.0, -0.5, -0.8]))
    amount = rng.uniform(a0, a1, m)
    tex = rng.uniform(0, 1e4, (m, 2))
    motion = rng.uniform(-1.0, 1.0, (m, 3))
    centers = np.zeros((n, 3))
    radii = np.zeros(n)
    fruits: list[Fruit] = []
    across = [unit(cross3(br.axis, up)) for br in branches]
    for i in range(m):
        if len(fruits) == n:
            break
        br = branches[int(bi[i])]
        s = s_frac[i] * br.length_mm
        r_here = br.r_knots[0] + (br.r_knots[-1] - br.r_knots[0]) * s_frac[i]
        c = br.point(s) - up * (r_here + r_p[i] + hang[i]) + across[int(bi[i])] * side[i]
        k = len(fruits)
        gap = centers[:k] - c
        if k and np.min(np.sqrt(np.einsum("ij,ij->i", gap, gap)) - radii[:k]) < r_e[i] + 4.0:
            continue
        centers[k], radii[k] = c, r_e[i]
        fruits.append(Fruit(center=c, axis=tilt[i], r_equator_mm=float(r_e[i]), r_polar_mm=float(r_p[i]),
                            base_color=base[i], blush_color=blush[i], blush_dir=blush_dir[i],
                            blush_amount=float(amount[i]), tex_offset=(float(tex[i, 0]), float(tex[i, 1])),
                            tree=tree, motion_mm=motion[i]))
    return fruits
