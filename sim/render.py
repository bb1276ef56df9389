"""Rasteriser for the orchard scene through one pinhole camera, with an object-id and a depth buffer.

- Background (sky, far hedge, ground) is one pass over the image in row strips: each pixel's ray meets
  the ground plane or the hedge plane, and texture is looked up at the hit point's plane coordinates.
- Tubes (trunk, branches, posts) and fruit are ray-cast per pixel inside their own bounding box, exactly
  (ray vs. tube with its radius profile, ray vs. spheroid), and textured in surface coordinates
  (angle around the axis x height along it; longitude x latitude on the fruit).
- Leaves and wires are flat 3D polygons/segments projected exactly and filled with cv2 (sub-pixel shift).
Everything is drawn far to near; per-pixel primitives also test the depth buffer, so interpenetrating
objects (fruit against branch, trunk against ground) resolve per pixel. Nothing is drawn in screen space:
a point on a surface gets the same colour in both cameras (up to their own shading and sensor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from applepheno.sim import textures as tx
from applepheno.sim.cameras import ViewCamera
from applepheno.sim.scene import ROW_SPACING_MM, Fruit, Leaves, Scene, Tube, cross3, perpendicular_basis

NEAR_MM = 100.0
FAR_MM = 1e9
STRIP_ROWS = 128
SUBPIX = 4  # cv2 fixed-point shift: polygon vertices at 1/16 px
LOD_PX = 3.0  # tubes thinner than this are drawn as flat quads


@dataclass
class Frame:
    """One rendered view: RGB uint8, object ids (Scene.objects index), camera z depth in mm."""

    rgb: np.ndarray
    ids: np.ndarray
    depth: np.ndarray
    silhouette_px: dict[int, int] = field(default_factory=dict)  # fruit id -> unoccluded pixel count


# --- shading ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CamLight:
    """The scene light expressed in one camera's frame."""

    sun: np.ndarray
    up: np.ndarray
    sun_strength: float
    ambient: float
    tint: np.ndarray
    sunny: bool


def cam_light(scene: Scene, cam: ViewCamera) -> CamLight:
    lt = scene.light
    return CamLight(cam.dir_to_cam(lt.sun_dir), cam.dir_to_cam(np.array([0.0, -1.0, 0.0])), lt.sun, lt.ambient,
                    lt.tint, lt.sunny)


def lambert(nx: np.ndarray, ny: np.ndarray, nz: np.ndarray, light: CamLight) -> np.ndarray:
    """Hemisphere ambient plus direct sun for unit normals given as three arrays."""
    up = light.up
    sky = 0.62 + 0.38 * (nx * up[0] + ny * up[1] + nz * up[2])
    s = light.sun
    direct = np.maximum(nx * s[0] + ny * s[1] + nz * s[2], 0.0)
    return light.ambient * sky + light.sun_strength * direct


# --- background ---------------------------------------------------------------------------------------

def _ray_grid(cam: ViewCamera, x0: int, x1: int, y0: int, y1: int, dtype=np.float32):
    xs = ((np.arange(x0, x1, dtype=np.float64) - cam.cx_px) / cam.focal_px).astype(dtype)
    ys = ((np.arange(y0, y1, dtype=np.float64) - cam.cy_px) / cam.focal_px).astype(dtype)
    return xs[None, :], ys[:, None]


def background_step(cam: ViewCamera) -> int:
    """Sampling step of the background pass: sky, hedge and the ground's coarse layers are smooth, so big
    photos compute them on a coarser grid (geometry exact at each sample) and interpolate; the ground's
    fine texture is then added at full resolution. The ultra-wide always samples every pixel: it is the
    coarser camera of the pair, and stereo matching (upsampled to the working focal) sees its every pixel."""
    if cam.name == "ultrawide":
        return 1
    return 4 if cam.width_px > 5000 else 2 if cam.width_px > 400 else 1


def _coarse_camera(cam: ViewCamera, step: int) -> ViewCamera:
    return ViewCamera(cam.name, cam.focal_px / step, (cam.cx_px + 0.5) / step - 0.5, (cam.cy_px + 0.5) / step - 0.5,
                      -(-cam.width_px // step), -(-cam.height_px // step), cam.r_cam_from_world, cam.center_mm,
                      cam.moved)


def _upsample(img: np.ndarray, step: int, width: int, rows: tuple[int, int], interp=cv2.INTER_LINEAR) -> np.ndarray:
    """Rows y0..y1 of the full-resolution image from a coarse one (pixel-centre aligned)."""
    y0, y1 = rows
    m = np.array([[1.0 / step, 0.0, 0.5 / step - 0.5], [0.0, 1.0 / step, (y0 + 0.5) / step - 0.5]])
    return cv2.warpAffine(img, m, (width, y1 - y0), flags=interp | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def render_background(scene: Scene, cam: ViewCamera, frame: Frame) -> None:
    """Sky with clouds, the far hedge (rows beyond the back row) and the textured ground."""
    step = background_step(cam)
    if step == 1:
        _background_pass(scene, cam, frame.rgb, frame.depth, None, fine=True)
        return
    cc = _coarse_camera(cam, step)
    rgb_c = np.empty((cc.height_px, cc.width_px, 3), np.uint8)
    depth_c = np.empty((cc.height_px, cc.width_px), np.float32)
    geo_c = np.zeros((cc.height_px, cc.width_px, 3), np.float32)  # ground x, ground z, ground weight
    _background_pass(scene, cc, rgb_c, depth_c, geo_c, fine=False)
    w = cam.width_px
    for y0 in range(0, cam.height_px, STRIP_ROWS):
        y1 = min(cam.height_px, y0 + STRIP_ROWS)
        frame.rgb[y0:y1] = _upsample(rgb_c, step, w, (y0, y1))
        frame.depth[y0:y1] = _upsample(depth_c, step, w, (y0, y1), cv2.INTER_NEAREST)
        c0, c1 = max(0, y0 // step - 1), min(cc.height_px, (y1 - 1) // step + 2)
        if not geo_c[c0:c1, :, 2].any():
            continue
        geo = _upsample(geo_c, step, w, (y0, y1))
        gx, gz, wgt = geo[..., 0], geo[..., 1], geo[..., 2]
        gain = _ground_fine(gx, gz, frame.depth[y0:y1] / cam.focal_px, wgt)
        frame.rgb[y0:y1] = cv2.multiply(frame.rgb[y0:y1], cv2.merge([gain, gain, gain]), dtype=cv2.CV_8U)


def _background_pass(scene: Scene, cam: ViewCamera, out_rgb: np.ndarray, out_depth: np.ndarray,
                     out_geo: np.ndarray | None, fine: bool) -> None:
    lt = scene.light
    rt = cam.r_cam_from_world.T.astype(np.float32)  # world from cam
    cx, cy, cz = (float(v) for v in cam.center_mm)
    gy = scene.ground_y_mm
    w = cam.width_px
    ground_light = float(lambert(np.array(0.0), np.array(-1.0), np.array(0.0), CamLight(
        lt.sun_dir, np.array([0.0, -1.0, 0.0]), lt.sun, lt.ambient, lt.tint, lt.sunny)))
    shadow_map, shadow_geo = _shadow_map(scene)
    tint = np.asarray(lt.tint, np.float32) * 255.0
    ts = scene.texel_scale
    for y0 in range(0, cam.height_px, STRIP_ROWS):
        y1 = min(cam.height_px, y0 + STRIP_ROWS)
        xs, ys = _ray_grid(cam, 0, w, y0, y1)
        dx = rt[0, 0] * xs + (rt[0, 1] * ys + rt[0, 2])
        dy = rt[1, 0] * xs + (rt[1, 1] * ys + rt[1, 2])
        dz = rt[2, 0] * xs + (rt[2, 1] * ys + rt[2, 2])
        rgb = np.empty((y1 - y0, w, 3), np.float32)
        depth = np.full((y1 - y0, w), FAR_MM, np.float32)

        # Sky: gradient by elevation, clouds on a plane 1 km up (rays only: the sky is at infinity).
        elev = np.clip(-dy / np.sqrt(dx * dx + dy * dy + dz * dz), 0.0, 1.0)
        g = np.clip(elev * 1.8, 0.0, 1.0) ** 0.7
        for k in range(3):
            rgb[..., k] = lt.sky_horizon[k] + (lt.sky_top[k] - lt.sky_horizon[k]) * g
        if lt.cloud_cover > 0 and (dy < 0).any():
            inv = 1e6 / np.maximum(-dy, 0.02)
            c = tx.sample("clouds", dx * inv, dz * inv, texel_mm=2.5e5)
            dens = np.clip((c + 1.6 * lt.cloud_cover - 1.0) * 0.8, 0.0, 1.0) * (dy < 0)
            shade = (0.93 if lt.sunny else 0.8) - 0.12 * np.clip(c, 0, 2)
            for k in range(3):
                rgb[..., k] += (shade - rgb[..., k]) * dens

        # Far hedge: a foliage wall on the plane Z = hedge_z, textured in its (x, height) coordinates.
        th = (scene.hedge_z_mm - cz) / np.maximum(dz, 1e-6)
        hx = cx + th * dx
        hh = gy - (cy + th * dy)  # height above ground
        # Its top: one bump per far tree crown plus irregular foliage.
        wave = scene.hedge_top_mm * (0.9 + 0.1 * np.abs(np.cos(hx * (math.pi / (1500.0 * ts))))) \
            + 120.0 * ts * tx.sample("hills", hx, np.zeros_like(hx), texel_mm=3.0 * ts)
        hedge = (dz > 1e-6) & (hh >= 0) & (hh < wave)

        # Ground plane Y = gy, textured in ground coordinates (x along the row, z across).
        tg = (gy - cy) / np.maximum(dy, 1e-6)
        ground = (dy > 1e-6) & ~(hedge & (th < tg))
        hedge &= ~ground

        if hedge.any():
            f = tx.sample("foliage", hx, hh, texel_mm=9.0 * ts)
            f2 = tx.sample("speckle", hx, hh, texel_mm=6.0 * ts)
            if scene.landscape:
                # Fields, woods and rocks on a far slope: more contrast, and tiles mixed at incommensurate
                # scales so no pattern repeats within the view (repeats defeat feature matching).
                f3 = tx.sample("hills", hx, hh, texel_mm=9.0 * ts * 6.18)
                f4 = tx.sample("bark_fine", hx, hh, texel_mm=9.0 * ts * 0.414)
                v = np.clip(0.6 + 0.25 * f + 0.15 * f2 + 0.1 * f4, 0.05, 1.5) * (0.55 + 0.45 * ground_light)
                field = np.clip(0.5 + 0.9 * f3, 0.0, 1.0)  # woods (dark green) to fields (straw)
                woods, fields = (0.16, 0.3, 0.1), (0.55, 0.5, 0.32)
                for k in range(3):
                    col = (woods[k] + (fields[k] - woods[k]) * field) * v
                    np.copyto(rgb[..., k], 0.85 * col + 0.15 * lt.sky_horizon[k], where=hedge)
            else:
                low = np.clip(1.0 - hh / (700.0 * ts), 0.0, 1.0)  # trunks and shade at the bottom of far rows
                v = (0.55 + 0.16 * f + 0.1 * f2) * (1.0 - 0.45 * low) * (0.55 + 0.45 * ground_light)
                base = np.array([0.17, 0.29, 0.10], np.float32)
                haze = np.array(lt.sky_horizon, np.float32)
                for k in range(3):
                    np.copyto(rgb[..., k], 0.85 * base[k] * v + 0.15 * haze[k], where=hedge)
            np.copyto(depth, th, where=hedge)

        if ground.any():
            gx = cx + tg * dx
            gz = cz + tg * dz
            footprint = tg / cam.focal_px
            col = _ground_color(scene, gx, gz, footprint, shadow_map, shadow_geo)
            if fine:
                col *= _ground_fine(gx, gz, footprint)[..., None]
            col *= ground_light
            for k in range(3):
                np.copyto(rgb[..., k], col[..., k], where=ground)
            np.copyto(depth, tg, where=ground)
            if out_geo is not None:
                out_geo[y0:y1, :, 0] = gx
                out_geo[y0:y1, :, 1] = gz
                out_geo[y0:y1, :, 2] = ground

        rgb *= tint
        np.clip(rgb + 0.5, 0, 255, out=rgb)
        out_rgb[y0:y1] = rgb.astype(np.uint8)
        out_depth[y0:y1] = depth


def _ground_fine(gx: np.ndarray, gz: np.ndarray, footprint_mm: np.ndarray,
                 weight: np.ndarray | None = None) -> np.ndarray:
    """Fine ground texture (grass blades, soil grain, pebbles) as a brightness gain; it fades where a pixel
    covers several texels, so far ground does not sparkle. `weight` (0..1) scales it (ground pixels)."""
    n = tx.sample(("grass_blades", "soil", "speckle"), gx, gz, texel_mm=1.2)
    fade = np.minimum(np.float32(3.6) / np.maximum(footprint_mm, np.float32(1e-3)), np.float32(1.0))
    if weight is not None:
        fade *= weight
    detail = 0.28 * n[..., 0] + 0.1 * n[..., 1] + 0.45 * np.clip(n[..., 2] - 1.8, 0.0, 1.0)
    return 1.0 + fade * detail


def _shadow_map(scene: Scene) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Soft tree shadows on the ground as a small map in ground coordinates (x, z), 40 mm cells."""
    cell = 100.0
    x0, z0 = -16000.0, scene.row_z_mm - 4000.0
    nx, nz = 320, 120
    m = np.ones((nz, nx), np.float32)
    lt = scene.light
    if not lt.sunny:
        strength, off = 0.25, np.zeros(2)  # overcast: a faint ambient-occlusion pool under each tree
    else:
        strength = 0.55
        s = lt.sun_dir
        # Crown centre ~1.6 m up, its shadow falls away from the sun.
        off = -np.array([s[0], s[2]]) / max(-s[1], 0.2) * 1600.0
    zz, xx = np.mgrid[0:nz, 0:nx].astype(np.float32)
    for t in scene.trees:
        if t.row != 0:
            continue
        bx, bz = t.base_mm[0] + off[0], t.base_mm[2] + off[1]
        ix, iz = (bx - x0) / cell, (bz - z0) / cell
        if not (-12 < ix < nx + 12 and -12 < iz < nz + 12):
            continue
        r2 = ((xx - ix) / 6.4) ** 2 + ((zz - iz) / 4.4) ** 2
        m *= 1.0 - strength * np.exp(-r2)
    return m, (x0, z0, cell)


def _ground_color(scene: Scene, gx: np.ndarray, gz: np.ndarray, footprint_mm: np.ndarray,
                  shadow_map: np.ndarray, geo: tuple[float, float, float]) -> np.ndarray:
    """Grass in the alleys, a bare soil strip under each row, tree shadows; (..., 3) float32."""
    # Distance across the row to the nearest row line.
    rel = gz - scene.row_z_mm
    across = np.abs(rel - ROW_SPACING_MM * np.round(rel / ROW_SPACING_MM))
    ts = scene.texel_scale
    edge = tx.sample("grass", gx, gz, texel_mm=30.0 * ts)
    soil_w = np.clip((scene.soil_half_width_mm + 120.0 * edge - across) / 120.0, 0.0, 1.0)
    patch = tx.sample("grass", gx, gz, texel_mm=6.0 * ts)
    soil_n = tx.sample("soil", gx, gz, texel_mm=9.0 * ts)
    x0, z0, cell = geo
    sh = cv2.remap(shadow_map, ((gx - x0) / cell).astype(np.float32), ((gz - z0) / cell).astype(np.float32),
                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
    yellow = np.clip(0.5 + 0.35 * patch, 0.0, 1.0)
    grass_v = 0.8 + 0.16 * patch
    soil_v = 0.85 + 0.15 * soil_n
    out = np.empty(gx.shape + (3,), np.float32)
    grass_a, grass_b = (0.20, 0.36, 0.10), (0.40, 0.42, 0.16)
    soil = (0.42, 0.33, 0.24)
    for k in range(3):
        grass = (grass_a[k] + (grass_b[k] - grass_a[k]) * yellow) * grass_v
        out[..., k] = (grass + (soil[k] * soil_v - grass) * soil_w) * sh
    return out


# --- tubes: trunk, branches, posts ----------------------------------------------------------------------

def _clip_box(x0: float, y0: float, x1: float, y1: float, cam: ViewCamera) -> tuple[int, int, int, int] | None:
    ix0, iy0 = max(0, int(math.floor(x0))), max(0, int(math.floor(y0)))
    ix1, iy1 = min(cam.width_px, int(math.ceil(x1)) + 1), min(cam.height_px, int(math.ceil(y1)) + 1)
    if ix1 <= ix0 or iy1 <= iy0:
        return None
    return ix0, iy0, ix1, iy1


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
    if tube.material == "bark":
        # Plates and blotches at the cm scale, fine grain, a few streaks, horizontal lenticels: texture in
        # every direction, because our phones' baselines are vertical and matching runs along the trunk.
        n = tx.sample(("soil", "bark_fine", "bark", "foliage"), u, v, texel_mm=0.6)
        plates, fine, streak, blotch = n[:, 0], n[:, 1], n[:, 2], n[:, 3]
        # Grain and lenticels (short horizontal dashes) that a 64 MP photo resolves.
        g = tx.sample(("bark_fine", "speckle"), u * 0.35, v, texel_mm=0.15)
        fine = 0.5 * fine + 0.8 * g[:, 0]
        lent = np.clip(g[:, 1] - 1.7, 0.0, 1.0)
        val = 0.74 + 0.2 * plates + 0.1 * fine + 0.06 * streak + 0.35 * lent
        tint = 1.0 + 0.07 * blotch
    else:
        n1 = tx.sample("speckle", u, v, texel_mm=0.8)
        n3 = tx.sample("soil", u, v, texel_mm=4.0)
        val = 0.9 + 0.08 * n1 + 0.08 * n3
        tint = np.ones_like(val)
    if tube.kind == "trunk":
        # The rootstock below the graft union is a little darker and redder than the scion.
        tree = scene.trees[tube.tree]
        below = np.clip((tree.graft_height_mm - s_hit) / 25.0 + 0.5, 0.0, 1.0)
        val = val * (1.0 - 0.08 * below)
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
    n = tx.sample(("bark", "foliage", "speckle"), u, v, texel_mm=0.35)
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


# --- leaves and wires -----------------------------------------------------------------------------------

LEAF_OUTLINE = 10  # vertices of a leaf's outline


def _leaf_polygons(leaves: Leaves, cam: ViewCamera):
    """Projected leaf outlines (N, V, 2) px, camera-z of centres, normals in the camera frame."""
    ang = np.linspace(0, 2 * math.pi, LEAF_OUTLINE, endpoint=False)
    # A pointed ellipse: narrower towards the tip (u > 0).
    cu = np.cos(ang)
    cv_ = np.sin(ang) * (1.0 - 0.35 * np.clip(cu, 0.0, 1.0))
    center = leaves.center + (leaves.motion_mm if cam.moved else 0.0)
    c = cam.to_cam(center)
    hu = cam.dir_to_cam(leaves.half_u)
    hv = cam.dir_to_cam(leaves.half_v)
    pts = c[:, None, :] + cu[None, :, None] * hu[:, None, :] + cv_[None, :, None] * hv[:, None, :]
    z = pts[..., 2]
    ok = np.all(z > NEAR_MM, axis=1)
    zs = np.where(z > NEAR_MM, z, 1.0)
    px = np.stack([cam.focal_px * pts[..., 0] / zs + cam.cx_px, cam.focal_px * pts[..., 1] / zs + cam.cy_px],
                  axis=-1)
    n = np.cross(hu, hv)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return px, c[:, 2], n, c, ok


def crown_light(points_mm: np.ndarray, tree, sun_dir: np.ndarray, sunny: bool) -> np.ndarray:
    """Light reaching points of a crown: the inside is shaded by the leaves around it, and in sun the side
    facing away from the sun is in the crown's own shadow. A cheap stand-in for ray-traced shadows."""
    rel = np.atleast_2d(points_mm) - tree.trunk.p0
    along = rel @ tree.trunk.axis
    radial = rel - along[:, None] * tree.trunk.axis
    rho = np.sqrt(np.einsum("ij,ij->i", radial, radial))
    light = 0.55 + 0.45 * np.clip(rho / 450.0, 0.0, 1.0)
    if sunny:
        sun_h = np.array([sun_dir[0], 0.0, sun_dir[2]])
        sun_h /= max(float(np.linalg.norm(sun_h)), 1e-6)
        side = (radial @ sun_h) / np.maximum(rho, 1.0)
        light *= 0.78 + 0.22 * np.clip(side, -1.0, 1.0)
    return light


def leaf_draw_items(leaves: Leaves, cam: ViewCamera, light: CamLight, tree=None, scene: Scene | None = None):
    """Visible leaves of one tree: (z, polygon int32, colour tuple, tip line or None)."""
    px, z, n, c, ok = _leaf_polygons(leaves, cam)
    x_lo, x_hi = px[..., 0].min(axis=1), px[..., 0].max(axis=1)
    y_lo, y_hi = px[..., 1].min(axis=1), px[..., 1].max(axis=1)
    ok &= (x_hi >= 0) & (x_lo < cam.width_px) & (y_hi >= 0) & (y_lo < cam.height_px)
    idx = np.nonzero(ok)[0]
    if not len(idx):
        return []
    n, c = n[idx], c[idx]
    # Face the camera; the underside of a leaf is paler.
    facing = np.einsum("ij,ij->i", n, -c) > 0
    n = np.where(facing[:, None], n, -n)
    shade = lambert(n[:, 0], n[:, 1], n[:, 2], light)
    if light.sunny:
        # Sun through a leaf lights its shaded side a little (leaves are translucent).
        back = np.maximum(-(n @ light.sun), 0.0)
        shade = shade + 0.25 * light.sun_strength * back
    if tree is not None and scene is not None:
        shade = shade * crown_light(leaves.center[idx], tree, scene.light.sun_dir, scene.light.sunny)
    col = leaves.color[idx] * shade[:, None] * light.tint[None, :]
    col = np.where(facing[:, None], col, col * 1.12 + 0.03)
    col = np.clip(col * 255.0, 0, 255)
    pts = np.round(px[idx] * (1 << SUBPIX)).astype(np.int32)
    size = np.maximum(x_hi - x_lo, y_hi - y_lo)[idx]
    cols = col.tolist()
    zs = z[idx].tolist()
    items = []
    for j in range(len(idx)):
        vein = None
        if size[j] > 40:
            # Midrib from the base vertex to the tip vertex, a little lighter.
            vein = (pts[j, LEAF_OUTLINE // 2], pts[j, 0], max(1, int(size[j] / 60)))
        items.append((zs[j], pts[j], cols[j], vein))
    return items


def _wire_items(scene: Scene, cam: ViewCamera, light: CamLight, piece_mm: float = 600.0):
    """Wire pieces in view: (z, endpoints in fixed-point px, colour, thickness px)."""
    items = []
    col = [float(v) * 255 * (0.6 + 0.4 * light.ambient) for v in (0.62, 0.63, 0.66)]
    for w in scene.wires:
        n = int(math.ceil(float(np.linalg.norm(w.p1 - w.p0)) / piece_mm))
        s = np.linspace(0.0, 1.0, n + 1)
        pc = cam.to_cam(w.p0[None, :] + s[:, None] * (w.p1 - w.p0)[None, :])
        a, b = pc[:-1], pc[1:]
        ok = (a[:, 2] > NEAR_MM) & (b[:, 2] > NEAR_MM)
        za = np.where(ok, a[:, 2], 1.0)
        zb = np.where(ok, b[:, 2], 1.0)
        qa = np.stack([cam.focal_px * a[:, 0] / za + cam.cx_px, cam.focal_px * a[:, 1] / za + cam.cy_px], -1)
        qb = np.stack([cam.focal_px * b[:, 0] / zb + cam.cx_px, cam.focal_px * b[:, 1] / zb + cam.cy_px], -1)
        lo, hi = np.minimum(qa, qb), np.maximum(qa, qb)
        ok &= (hi[:, 0] >= 0) & (lo[:, 0] < cam.width_px) & (hi[:, 1] >= 0) & (lo[:, 1] < cam.height_px)
        zm = 0.5 * (za + zb)
        thick = np.maximum(1, np.round(2 * w.radius_mm * cam.focal_px / zm)).astype(int)
        fa = np.round(qa * (1 << SUBPIX)).astype(np.int32)
        fb = np.round(qb * (1 << SUBPIX)).astype(np.int32)
        for j in np.nonzero(ok)[0]:
            items.append((float(zm[j]), np.stack([fa[j], fb[j]]), col, int(thick[j])))
    return items


def _in_view(cam: ViewCamera, a: np.ndarray, b: np.ndarray, r_mm: float) -> bool:
    """Conservative test: the segment a-b (camera frame, in front) thickened by r_mm can touch the image."""
    za, zb = a[2], b[2]
    xa, ya = cam.focal_px * a[0] / za + cam.cx_px, cam.focal_px * a[1] / za + cam.cy_px
    xb, yb = cam.focal_px * b[0] / zb + cam.cx_px, cam.focal_px * b[1] / zb + cam.cy_px
    m = cam.focal_px * r_mm / max(min(za, zb) - r_mm, 1.0) + 2.0
    return (max(xa, xb) + m >= 0 and min(xa, xb) - m < cam.width_px and max(ya, yb) + m >= 0
            and min(ya, yb) - m < cam.height_px)


# --- the frame ----------------------------------------------------------------------------------------

def render(scene: Scene, cam: ViewCamera, chunk_mm: float = 250.0) -> Frame:
    """Render the scene through `cam`: RGB (before any sensor effect), ids and depth."""
    frame = Frame(rgb=np.empty((cam.height_px, cam.width_px, 3), np.uint8),
                  ids=np.zeros((cam.height_px, cam.width_px), np.int32),
                  depth=np.empty((cam.height_px, cam.width_px), np.float32))
    render_background(scene, cam, frame)
    light = cam_light(scene, cam)

    # Draw list, each entry (z, order, kind, payload); far to near.
    ops: list[tuple[float, int, str, object]] = []
    for tube in scene.all_tubes():
        # Long tubes (trunk, posts) in chunks, so each chunk's box stays tight around it.
        # A tube thin in the image is one flat quad: chunking it would only cost Python calls.
        ends = cam.to_cam(np.stack([tube.p0, tube.point(tube.length_mm)]))
        r_max = float(tube.r_knots.max())
        if ends[0, 2] > NEAR_MM and ends[1, 2] > NEAR_MM \
                and 2.0 * r_max * cam.focal_px / min(ends[0, 2], ends[1, 2]) < LOD_PX:
            if _in_view(cam, ends[0], ends[1], r_max):
                ops.append((0.5 * float(ends[0, 2] + ends[1, 2]), len(ops), "quad", (tube, 0.0, tube.length_mm)))
            continue
        n = max(1, int(math.ceil(tube.length_mm / (chunk_mm if tube.kind != "branch" else 100.0))))
        edges = np.linspace(0.0, tube.length_mm, n + 1)
        ends = cam.to_cam(tube.p0[None, :] + edges[:, None] * tube.axis[None, :])
        for j in range(n):
            a, b = ends[j], ends[j + 1]
            if a[2] < NEAR_MM or b[2] < NEAR_MM or not _in_view(cam, a, b, r_max):
                continue
            ops.append((0.5 * float(a[2] + b[2]), len(ops), "tube", (tube, float(edges[j]), float(edges[j + 1]))))
    fruits = scene.all_fruits()
    if fruits:
        centers = cam.to_cam(np.stack([f.center + (f.motion_mm if cam.moved else 0.0) for f in fruits]))
        radii = np.array([max(f.r_equator_mm, f.r_polar_mm) for f in fruits])
        for f, c, r in zip(fruits, centers, radii):
            if c[2] - r > NEAR_MM and _in_view(cam, c, c, r):
                ops.append((float(c[2]), len(ops), "fruit", f))
    for tree in scene.trees:
        for z, pts, col, vein in leaf_draw_items(tree.leaves, cam, light, tree, scene):
            ops.append((z, len(ops), "leaf", (pts, col, vein, tree.leaves.obj_id)))
    for z, pts, col, thick in _wire_items(scene, cam, light):
        ops.append((z, len(ops), "wire", (pts, col, thick)))
    ops.sort(key=lambda o: (-o[0], o[1]))

    rgb, ids, depth = frame.rgb, frame.ids, frame.depth
    for z, _, kind, payload in ops:
        if z < NEAR_MM:
            continue
        if kind == "leaf":
            pts, col, vein, oid = payload
            # One call per leaf: cv2.fillPoly on many polygons fills even-odd, leaving holes where leaves overlap.
            cv2.fillConvexPoly(rgb, pts, col, cv2.LINE_8, SUBPIX)
            cv2.fillConvexPoly(ids, pts, oid, cv2.LINE_8, SUBPIX)
            if vein is not None:
                a, b, th = vein
                cv2.line(rgb, tuple(int(v) for v in a), tuple(int(v) for v in b),
                         tuple(min(255.0, v * 1.25 + 8) for v in col), th, cv2.LINE_8, SUBPIX)
            continue
        if kind == "fruit":
            draw_fruit(scene, cam, frame, payload, light)
        elif kind == "tube":
            tube, s_lo, s_hi = payload
            draw_tube_chunk(scene, cam, frame, tube, s_lo, s_hi, light)
        elif kind == "quad":
            tube, s_lo, s_hi = payload
            _draw_tube_quad(cam, frame, tube, s_lo, s_hi, light)
        elif kind == "wire":
            q, col, thick = payload
            a, b = tuple(int(v) for v in q[0]), tuple(int(v) for v in q[1])
            cv2.line(rgb, a, b, col, thick, cv2.LINE_8, SUBPIX)
            cv2.line(ids, a, b, 1, thick, cv2.LINE_8, SUBPIX)
            cv2.line(depth, a, b, z, thick, cv2.LINE_8, SUBPIX)
    return frame
