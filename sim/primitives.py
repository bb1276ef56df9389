"""Tubes (trunk, branches, posts) and fruit, ray-cast exactly per pixel inside their own bounding boxes
and textured in surface coordinates; depth-tested against the frame."""

from __future__ import annotations

import math

import cv2
import numpy as np

from applepheno.sim import textures as tx
from applepheno.sim.cameras import ViewCamera
from applepheno.sim.scene import Fruit, Scene, Tube, cross3, perpendicular_basis
from applepheno.sim.shading import (
    LOD_PX,
    NEAR_MM,
    SUBPIX,
    CamLight,
    Frame,
    _clip_box,
    _ray_grid,
    crown_light,
    lambert,
)

RIM_N = 16
_RIM_COS = np.cos(np.linspace(0, 2 * math.pi, RIM_N, endpoint=False))[:, None]
_RIM_SIN = np.sin(np.linspace(0, 2 * math.pi, RIM_N, endpoint=False))[:, None]


def _rim_points(tube: Tube, s: float, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    r = float(tube.radius_mm(s)) / math.cos(math.pi / RIM_N)  # circumscribed polygon: the box never falls short
    return tube.point(s)[None, :] + r * (_RIM_COS * b1 + _RIM_SIN * b2)


def draw_tube_chunk(scene: Scene, cam: ViewCamera, frame: Frame, tube: Tube, s_lo: float, s_hi: float,
                    light: CamLight) -> None:
    b1w, b2w = perpendicular_basis(tube.axis)
    rims = np.concatenate([_rim_points(tube, s_lo, b1w, b2w), _rim_points(tube, s_hi, b1w, b2w)])
    pc = cam.to_cam(rims)
    if np.any(pc[:, 2] < NEAR_MM):
        return
    px = cam.project(pc)
    box = _clip_box(px[:, 0].min() - 1, px[:, 1].min() - 1, px[:, 0].max() + 1, px[:, 1].max() + 1, cam)
    if box is None:
        return
    r_mid = float(tube.radius_mm(0.5 * (s_lo + s_hi)))
    z_mid = float(cam.to_cam(tube.point(0.5 * (s_lo + s_hi)))[2])
    if 2.0 * r_mid * cam.focal_px / z_mid < LOD_PX:  # a thin end of a long tube
        _draw_tube_quad(cam, frame, tube, s_lo, s_hi, light)
        return
    x0, y0, x1, y1 = box
    xs, ys = _ray_grid(cam, x0, x1, y0, y1, np.float32)
    # Work about the chunk's middle so every float32 quantity stays well conditioned.
    s_mid = 0.5 * (s_lo + s_hi)
    a0 = cam.to_cam(tube.point(s_mid))
    e = cam.dir_to_cam(tube.axis)
    ea = float(e @ a0)
    m = np.cross(e, a0)
    de = e[0] * xs + (e[1] * ys + e[2])
    dm = m[0] * xs + (m[1] * ys + m[2])
    da = a0[0] * xs + (a0[1] * ys + a0[2])
    # Ray p = t d against the axis line: distance |d . (e x a0)| / |d x e| (no cancellation), and the
    # axial coordinate of the closest approach.
    A = xs * xs + (ys * ys + 1.0) - de * de
    dist2 = dm * dm / A
    t_c = (da - de * ea) / A
    s_loc = t_c * de - ea
    if len(tube.s_knots) == 2:
        slope = (tube.r_knots[1] - tube.r_knots[0]) / (tube.s_knots[1] - tube.s_knots[0])
        r = (tube.r_knots[0] + slope * (s_mid - tube.s_knots[0])) + slope * s_loc
    else:
        r = tube.radius_mm(s_loc + s_mid).astype(np.float32)
    half = 0.5 * (s_hi - s_lo)
    hit = (dist2 <= r * r) & (s_loc >= -half) & (s_loc < half)
    if not hit.any():
        return
    iy, ix = np.nonzero(hit)
    A_h = A[iy, ix].astype(np.float64)
    rh = r[iy, ix].astype(np.float64)
    t = t_c[iy, ix] - np.sqrt(np.maximum(rh * rh - dist2[iy, ix], 0.0) / A_h)
    dpatch = frame.depth[y0:y1, x0:x1]
    front = t < dpatch[iy, ix]
    if not front.any():
        return
    iy, ix, t, rh = iy[front], ix[front], t[front], rh[front]
    xs, ys = xs.astype(np.float64), ys.astype(np.float64)
    ea = ea - s_mid  # from here on s is measured from the tube's start again
    a0 = a0 - s_mid * e
    px_ = xs[0, ix] * t
    py_ = ys[iy, 0] * t
    pz_ = t
    s_hit = px_ * e[0] + py_ * e[1] + pz_ * e[2] - ea
    qx = px_ - a0[0] - s_hit * e[0]
    qy = py_ - a0[1] - s_hit * e[1]
    qz = pz_ - a0[2] - s_hit * e[2]
    qn = np.sqrt(qx * qx + qy * qy + qz * qz) + 1e-9
    nx, ny, nz = qx / qn, qy / qn, qz / qn
    b1, b2 = cam.dir_to_cam(b1w), cam.dir_to_cam(b2w)
    theta = np.arctan2(nx * b2[0] + ny * b2[1] + nz * b2[2], nx * b1[0] + ny * b1[1] + nz * b1[2])
    u = (theta * rh + tube.tex_offset[0]).astype(np.float32)
    v = (s_hit + tube.tex_offset[1]).astype(np.float32)
    shade = lambert(nx, ny, nz, light)
    st = scene.style
    var = st.texture_variant
    if tube.material == "bark":
        # Plates and blotches at the cm scale, fine grain, a few streaks, horizontal lenticels: texture in
        # every direction, because our phones' baselines are vertical and matching runs along the trunk.
        n = tx.sample(("soil", "bark_fine", "bark", "foliage"), u, v, texel_mm=st.bark_texel_mm, variant=var)
        plates, fine, streak, blotch = n[:, 0], n[:, 1], n[:, 2], n[:, 3]
        # Grain and lenticels (short horizontal dashes) that a 64 MP photo resolves.
        g = tx.sample(("bark_fine", "speckle"), u * 0.35, v, texel_mm=st.bark_grain_texel_mm, variant=var)
        fine = 0.5 * fine + 0.8 * g[:, 0]
        lent = np.clip(g[:, 1] - 1.7, 0.0, 1.0)
        m0, m_plates, m_fine, m_streak, m_lent = st.bark_mix
        val = m0 + m_plates * plates + m_fine * fine + m_streak * streak + m_lent * lent
        tint = 1.0 + st.bark_blotch * blotch
    else:
        n1 = tx.sample("speckle", u, v, texel_mm=0.8, variant=var)
        n3 = tx.sample("soil", u, v, texel_mm=4.0, variant=var)
        val = 0.9 + 0.08 * n1 + 0.08 * n3
        tint = np.ones_like(val)
    if tube.kind == "trunk":
        # The rootstock below the graft union is a little darker and redder than the scion.
        tree = scene.trees[tube.tree]
        below = np.clip((tree.graft_height_mm - s_hit) / 25.0 + 0.5, 0.0, 1.0)
        val = val * (1.0 - st.rootstock_darker * below)
    col = np.empty((len(t), 3), np.float64)
    for k in range(3):
        col[:, k] = tube.color[k] * val * shade * light.tint[k] * (tint if k != 2 else 1.0)
    rgb = frame.rgb[y0:y1, x0:x1]
    rgb[iy, ix] = np.clip(col * 255.0 + 0.5, 0, 255).astype(np.uint8)
    frame.ids[y0:y1, x0:x1][iy, ix] = tube.obj_id
    dpatch[iy, ix] = t


def _draw_tube_quad(cam: ViewCamera, frame: Frame, tube: Tube, s_lo: float, s_hi: float, light: CamLight) -> None:
    p0, p1 = cam.to_cam(tube.point(s_lo)), cam.to_cam(tube.point(s_hi))
    f = cam.focal_px
    q0x, q0y = f * p0[0] / p0[2] + cam.cx_px, f * p0[1] / p0[2] + cam.cy_px
    q1x, q1y = f * p1[0] / p1[2] + cam.cx_px, f * p1[1] / p1[2] + cam.cy_px
    dx, dy = q1x - q0x, q1y - q0y
    n = math.hypot(dx, dy)
    px, py = (-dy / n, dx / n) if n > 1e-9 else (1.0, 0.0)
    h0 = max(0.5, float(tube.radius_mm(s_lo)) * f / p0[2])
    h1 = max(0.5, float(tube.radius_mm(s_hi)) * f / p1[2])
    k = float(1 << SUBPIX)
    pts = np.array([[q0x + px * h0, q0y + py * h0], [q1x + px * h1, q1y + py * h1],
                    [q1x - px * h1, q1y - py * h1], [q0x - px * h0, q0y - py * h0]]) * k
    pts = (pts + 0.5).astype(np.int32)
    # Normal: the axis direction's perpendicular that faces the camera.
    e = cam.dir_to_cam(tube.axis)
    side = cross3(e, np.array([0.0, 0.0, -1.0]))
    nrm = cross3(side, e)
    nrm = nrm / (math.sqrt(float(nrm @ nrm)) + 1e-9)
    up, sun = light.up, light.sun
    shade = light.ambient * (0.62 + 0.38 * float(nrm @ up)) + light.sun_strength * max(float(nrm @ sun), 0.0)
    col = tuple(min(255.0, max(0.0, float(tube.color[k] * 0.8 * shade * light.tint[k] * 255.0))) for k in range(3))
    cv2.fillConvexPoly(frame.rgb, pts, col, cv2.LINE_8, SUBPIX)
    cv2.fillConvexPoly(frame.ids, pts, int(tube.obj_id), cv2.LINE_8, SUBPIX)
    cv2.fillConvexPoly(frame.depth, pts, float(0.5 * (p0[2] + p1[2])), cv2.LINE_8, SUBPIX)



# --- fruit ----------------------------------------------------------------------------------------------

def _sphere_box(c: np.ndarray, radius: float, cam: ViewCamera) -> tuple[float, float, float, float] | None:
    """Exact image box of a sphere: the tangent planes through the camera's x and y axes."""
    out = []
    for k in (0, 1):
        rho = math.hypot(c[k], c[2])
        if rho <= radius:
            return None
        phi = math.atan2(c[k], c[2])
        delta = math.asin(radius / rho)
        lo, hi = phi - delta, phi + delta
        if hi >= math.pi / 2 or lo <= -math.pi / 2:
            return None
        cc = cam.cx_px if k == 0 else cam.cy_px
        out.append((cam.focal_px * math.tan(lo) + cc, cam.focal_px * math.tan(hi) + cc))
    (x0, x1), (y0, y1) = out
    return x0, y0, x1, y1


def fruit_center_cam(fruit: Fruit, cam: ViewCamera) -> np.ndarray:
    return cam.to_cam(fruit.center + (fruit.motion_mm if cam.moved else 0.0))


def _spheroid_rays(fruit: Fruit, cam: ViewCamera, xs: np.ndarray, ys: np.ndarray):
    """Per-ray test against the fruit: stretch space along its axis so the spheroid becomes a sphere of
    radius r_equator, then use |d' x c'|^2 <= r^2 |d'|^2 (linear terms only, no cancellation)."""
    c = fruit_center_cam(fruit, cam)
    a = cam.dir_to_cam(fruit.axis)
    k = fruit.r_equator_mm / fruit.r_polar_mm
    S = np.eye(3) + (k - 1.0) * np.outer(a, a)
    cs = S @ c
    # d' = S d and d' x c' are linear in (xs, ys): rows of coefficients.
    lx = cs[2] * S[1] - cs[1] * S[2]
    ly = cs[0] * S[2] - cs[2] * S[0]
    lz = cs[1] * S[0] - cs[0] * S[1]
    cx_ = lx[0] * xs + (lx[1] * ys + lx[2])
    cy_ = ly[0] * xs + (ly[1] * ys + ly[2])
    cz_ = lz[0] * xs + (lz[1] * ys + lz[2])
    dpx = S[0, 0] * xs + (S[0, 1] * ys + S[0, 2])
    dpy = S[1, 0] * xs + (S[1, 1] * ys + S[1, 2])
    dpz = S[2, 0] * xs + (S[2, 1] * ys + S[2, 2])
    dd = dpx * dpx + dpy * dpy + dpz * dpz
    cross2 = cx_ * cx_ + cy_ * cy_ + cz_ * cz_
    disc = fruit.r_equator_mm ** 2 * dd - cross2
    dc = dpx * cs[0] + dpy * cs[1] + dpz * cs[2]
    return disc, dc, dd, c, a


def fruit_silhouette_px(fruit: Fruit, cam: ViewCamera) -> int:
    """Pixels the fruit covers when nothing hides it, counted over its whole box (even off-image)."""
    c = fruit_center_cam(fruit, cam)
    box = _sphere_box(c, max(fruit.r_equator_mm, fruit.r_polar_mm), cam)
    if box is None:
        return 0
    x0, y0, x1, y1 = (int(math.floor(box[0])), int(math.floor(box[1])), int(math.ceil(box[2])) + 1,
                      int(math.ceil(box[3])) + 1)
    xs, ys = _ray_grid(cam, x0, x1, y0, y1, np.float32)
    disc, *_ = _spheroid_rays(fruit, cam, xs, ys)
    return int(np.count_nonzero(disc > 0))


SMALL_FRUIT_PX = 14.0  # fruit smaller than this in the image get exact silhouettes but simple shading
TINY_FRUIT_PX = 5.0  # and below this, a filled ellipse of the projected size (a few pixels: no shape to get wrong)


def _draw_tiny_fruit(frame: Frame, fruit: Fruit, light: CamLight, sbox, z: float, lit: float) -> None:
    cx, cy = 0.5 * (sbox[0] + sbox[2]), 0.5 * (sbox[1] + sbox[3])
    ax, ay = 0.5 * (sbox[2] - sbox[0]), 0.5 * (sbox[3] - sbox[1]) * fruit.r_polar_mm / fruit.r_equator_mm
    k = 1 << SUBPIX
    center = (int(round(cx * k)), int(round(cy * k)))
    axes = (max(1, int(round(ax * k))), max(1, int(round(ay * k))))
    shade = (light.ambient * 0.9 + light.sun_strength * 0.35) * lit
    blush = min(1.0, max(0.0, fruit.blush_amount * 1.7 - 0.45))
    base = fruit.base_color + (fruit.blush_color - fruit.base_color) * blush
    col = [float(min(255.0, v)) for v in base * light.tint * shade * 255.0]
    frame.silhouette_px[fruit.obj_id] = max(1, int(round(math.pi * ax * ay)))
    cv2.ellipse(frame.rgb, center, axes, 0.0, 0.0, 360.0, col, -1, cv2.LINE_8, SUBPIX)
    cv2.ellipse(frame.ids, center, axes, 0.0, 0.0, 360.0, int(fruit.obj_id), -1, cv2.LINE_8, SUBPIX)
    cv2.ellipse(frame.depth, center, axes, 0.0, 0.0, 360.0, z, -1, cv2.LINE_8, SUBPIX)


def _fill_small_fruit(frame: Frame, fruit: Fruit, light: CamLight, box, hit: np.ndarray, z: float,
                      lit: float) -> None:
    """A few pixels wide: texture would not show; shade lit side to dark side with one gradient."""
    x0, y0, x1, y1 = box
    dpatch = frame.depth[y0:y1, x0:x1]
    m = hit & (z < dpatch)
    if not m.any():
        return
    h, w = m.shape
    # Normal of a sphere seen from the front, per pixel of the box (the box is the sphere's box).
    gx = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / max(w / 2, 1)
    gy = (np.arange(h, dtype=np.float32) - (h - 1) / 2) / max(h / 2, 1)
    nx, ny = gx[None, :], gy[:, None]
    nz = -np.sqrt(np.clip(1.0 - nx * nx - ny * ny, 0.05, 1.0))
    shade = lambert(nx, ny, nz, light) * lit
    blush = min(1.0, max(0.0, fruit.blush_amount * 1.7 - 0.45))
    base = fruit.base_color + (fruit.blush_color - fruit.base_color) * blush
    col = np.clip(shade[..., None] * (base * light.tint * 255.0)[None, None, :], 0, 255).astype(np.uint8)
    frame.rgb[y0:y1, x0:x1][m] = col[m]
    frame.ids[y0:y1, x0:x1][m] = fruit.obj_id
    dpatch[m] = z


def _fruit_crown_light(scene: Scene, fruit: Fruit) -> float:
    if fruit.tree < 0:
        return 1.0
    return float(crown_light(fruit.center, scene.trees[fruit.tree], scene.light.sun_dir, scene.light.sunny)[0])


def draw_fruit(scene: Scene, cam: ViewCamera, frame: Frame, fruit: Fruit, light: CamLight) -> None:
    c = fruit_center_cam(fruit, cam)
    if c[2] < NEAR_MM:
        return
    sbox = _sphere_box(c, max(fruit.r_equator_mm, fruit.r_polar_mm), cam)
    if sbox is None:
        return
    box = _clip_box(*sbox, cam)
    if box is None:
        return
    inside = (sbox[0] >= 0 and sbox[1] >= 0 and sbox[2] < cam.width_px - 1 and sbox[3] < cam.height_px - 1)
    if sbox[2] - sbox[0] < TINY_FRUIT_PX:
        _draw_tiny_fruit(frame, fruit, light, sbox, float(c[2]), _fruit_crown_light(scene, fruit))
        return
    x0, y0, x1, y1 = box
    xs, ys = _ray_grid(cam, x0, x1, y0, y1, np.float32)
    disc, dc, dd, c, a = _spheroid_rays(fruit, cam, xs, ys)
    hit = disc > 0
    n_hit = int(np.count_nonzero(hit))
    frame.silhouette_px[fruit.obj_id] = n_hit if inside else fruit_silhouette_px(fruit, cam)
    if not n_hit:
        return
    if sbox[2] - sbox[0] < SMALL_FRUIT_PX:
        _fill_small_fruit(frame, fruit, light, box, hit, float(c[2]), _fruit_crown_light(scene, fruit))
        return
    iy, ix = np.nonzero(hit)
    dd_h = dd[iy, ix].astype(np.float64)
    t = (dc[iy, ix] - np.sqrt(disc[iy, ix].astype(np.float64))) / dd_h
    dpatch = frame.depth[y0:y1, x0:x1]
    front = t < dpatch[iy, ix]
    iy, ix, t = iy[front], ix[front], t[front]
    if not len(t):
        return
    xs, ys = xs.astype(np.float64), ys.astype(np.float64)
    qx = xs[0, ix] * t - c[0]
    qy = ys[iy, 0] * t - c[1]
    qz = t - c[2]
    along = qx * a[0] + qy * a[1] + qz * a[2]
    px_, py_, pz_ = qx - along * a[0], qy - along * a[1], qz - along * a[2]
    re2, rp2 = fruit.r_equator_mm ** 2, fruit.r_polar_mm ** 2
    nx, ny, nz = px_ / re2 + along * a[0] / rp2, py_ / re2 + along * a[1] / rp2, pz_ / re2 + along * a[2] / rp2
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    # Surface coordinates fixed to the fruit: latitude along its axis, longitude around it.
    f1w, f2w = perpendicular_basis(fruit.axis)
    f1, f2 = cam.dir_to_cam(f1w), cam.dir_to_cam(f2w)
    lat = np.clip(along / fruit.r_polar_mm, -1.0, 1.0)
    lon = np.arctan2(px_ * f2[0] + py_ * f2[1] + pz_ * f2[2], px_ * f1[0] + py_ * f1[1] + pz_ * f1[2])
    u = (lon * fruit.r_equator_mm + fruit.tex_offset[0]).astype(np.float32)
    v = (along + fruit.tex_offset[1]).astype(np.float32)
    n = tx.sample(("bark", "foliage", "speckle"), u, v, texel_mm=scene.style.fruit_texel_mm,
                  variant=scene.style.texture_variant)
    streak, blotch = n[:, 0], n[:, 1]
    dots = np.clip(n[:, 2] - 2.0, 0.0, 1.0)
    bd = cam.dir_to_cam(fruit.blush_dir)
    radial = np.stack([qx, qy, qz], axis=-1) / np.sqrt(qx * qx + qy * qy + qz * qz + 1e-9)[:, None]
    side = radial @ bd
    w_blush = np.clip((fruit.blush_amount * 1.7 - 0.7) + 0.6 * side + 0.25 * streak + 0.15 * blotch, 0.0, 1.0)
    shade = lambert(nx, ny, nz, light) * _fruit_crown_light(scene, fruit)
    cavity = 1.0 - 0.45 * np.clip((np.abs(lat) - 0.82) / 0.18, 0.0, 1.0)
    # Specular highlight: the apple's waxy skin, towards the sun (sharp) or the sky (broad, overcast).
    vx, vy, vz = -xs[0, ix] * t, -ys[iy, 0] * t, -t
    vn = np.sqrt(vx * vx + vy * vy + vz * vz)
    src = light.sun if light.sunny else light.up
    hx, hy, hz = src[0] + vx / vn, src[1] + vy / vn, src[2] + vz / vn
    hn = np.sqrt(hx * hx + hy * hy + hz * hz)
    spec_cos = np.maximum((nx * hx + ny * hy + nz * hz) / hn, 0.0)
    spec = (0.45 * spec_cos ** 60) if light.sunny else (0.12 * spec_cos ** 8)
    col = np.empty((len(t), 3))
    for k in range(3):
        base = fruit.base_color[k] + (fruit.blush_color[k] - fruit.base_color[k]) * w_blush
        base = base * (1.0 + 0.35 * dots) * cavity
        col[:, k] = (base * shade + spec) * light.tint[k]
    frame.rgb[y0:y1, x0:x1][iy, ix] = np.clip(col * 255.0 + 0.5, 0, 255).astype(np.uint8)
    frame.ids[y0:y1, x0:x1][iy, ix] = fruit.obj_id
    dpatch[iy, ix] = t
