"""Sky, far hedge and ground in one pass of row strips: each ray meets a plane, texture at the hit point;
the ground carries the trees' cast shadows."""

from __future__ import annotations

import math

import cv2
import numpy as np

from applepheno.sim import textures as tx
from applepheno.sim.cameras import ViewCamera
from applepheno.sim.scene import Scene
from applepheno.sim.shading import (
    FAR_MM,
    STRIP_ROWS,
    CamLight,
    Frame,
    _ray_grid,
    lambert,
)
from applepheno.sim.styles import DEFAULT, Style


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
        gain = _ground_fine(gx, gz, frame.depth[y0:y1] / cam.focal_px, wgt, scene.style)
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
    st = scene.style
    var = st.texture_variant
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
            c = tx.sample("clouds", dx * inv, dz * inv, texel_mm=2.5e5, variant=var)
            dens = np.clip((c + 1.6 * lt.cloud_cover - 1.0) * 0.8, 0.0, 1.0) * (dy < 0)
            shade = (0.93 if lt.sunny else 0.8) - 0.12 * np.clip(c, 0, 2)
            for k in range(3):
                rgb[..., k] += (shade - rgb[..., k]) * dens
        if st.hail_net_opacity > 0 and (dy < 0).any():
            _hail_net(rgb, st, dx, dy, dz, (cx, cy, cz), gy, cam.focal_px, lt.ambient)

        # Far hedge: a foliage wall on the plane Z = hedge_z, textured in its (x, height) coordinates.
        th = (scene.hedge_z_mm - cz) / np.maximum(dz, 1e-6)
        hx = cx + th * dx
        hh = gy - (cy + th * dy)  # height above ground
        # Its top: one bump per far tree crown plus irregular foliage.
        wave = scene.hedge_top_mm * (0.9 + 0.1 * np.abs(np.cos(hx * (math.pi / (st.hedge_crown_mm * ts))))) \
            + 120.0 * ts * tx.sample("hills", hx, np.zeros_like(hx), texel_mm=3.0 * ts, variant=var)
        hedge = (dz > 1e-6) & (hh >= 0) & (hh < wave)

        # Ground plane Y = gy, textured in ground coordinates (x along the row, z across).
        tg = (gy - cy) / np.maximum(dy, 1e-6)
        ground = (dy > 1e-6) & ~(hedge & (th < tg))
        hedge &= ~ground

        if hedge.any():
            f = tx.sample("foliage", hx, hh, texel_mm=st.hedge_texel_mm * ts, variant=var)
            f2 = tx.sample("speckle", hx, hh, texel_mm=6.0 * ts, variant=var)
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
                v = (0.55 + 0.16 * f + 0.1 * f2) * (1.0 - st.hedge_shade_low * low) * (0.55 + 0.45 * ground_light)
                base = np.array(st.hedge_rgb, np.float32)
                haze = np.array(lt.sky_horizon, np.float32)
                keep, mix = st.hedge_mix  # aerial perspective: the far rows take on the horizon's colour
                for k in range(3):
                    np.copyto(rgb[..., k], keep * base[k] * v + mix * haze[k], where=hedge)
            np.copyto(depth, th, where=hedge)

        if ground.any():
            gx = cx + tg * dx
            gz = cz + tg * dz
            footprint = tg / cam.focal_px
            col = _ground_color(scene, gx, gz, footprint, shadow_map, shadow_geo)
            if fine:
                col *= _ground_fine(gx, gz, footprint, style=st)[..., None]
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


def _hail_net(rgb: np.ndarray, st: Style, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray,
              center_mm: tuple[float, float, float], ground_y_mm: float, focal_px: float, ambient: float) -> None:
    """A hail net: a flat mesh hail_net_height_mm above the ground, blended over the sky in place.

    Only sky pixels are behind it (the hedge and every tree stay below the net; the ground is below the
    camera), and everything drawn later covers it. Where a pixel spans less than half a mesh the threads
    show, with edges smoothed over one pixel; further away the net is a uniform veil of its opacity, and
    near the horizon a ray crosses the threads obliquely, so the veil thickens there.
    """
    cx, cy, cz = center_mm
    up = dy < -1e-6
    t = (ground_y_mm - st.hail_net_height_mm - cy) / np.where(up, dy, -1e-6)  # ray length to the net plane
    nx, nz = cx + t * dx, cz + t * dz
    mesh = np.float32(st.hail_net_mesh_mm)
    pix = np.maximum(t / np.float32(focal_px) / mesh, np.float32(1e-4))  # one pixel's footprint, in meshes
    thread = np.float32(0.12)  # half the thread width, in meshes: 1 - 0.76^2 = 42 % cover when unresolved
    cover_far = np.float32(1.0 - (1.0 - 2.0 * thread) ** 2)
    u, v = nx / mesh, nz / mesh
    du = np.abs(u - np.round(u))
    dv = np.abs(v - np.round(v))
    on = np.clip((thread - np.minimum(du, dv)) / pix + 0.5, 0.0, 1.0)
    resolved = np.clip(0.5 / pix - 0.5, 0.0, 1.0)
    near = (1.0 - resolved) + resolved * on / cover_far
    elev = np.clip(-dy / np.sqrt(dx * dx + dy * dy + dz * dz), 0.05, 1.0)
    alpha = 1.0 - (1.0 - np.clip(st.hail_net_opacity * near, 0.0, 0.98)) ** (1.0 / elev ** 0.5)
    alpha = np.where(up, alpha, 0.0).astype(np.float32)
    lit = 0.55 + 0.45 * min(1.0, ambient / 0.6)  # lit by the sky from above, seen from below
    for k in range(3):
        rgb[..., k] += (np.float32(st.hail_net_rgb[k] * lit) - rgb[..., k]) * alpha


def _ground_fine(gx: np.ndarray, gz: np.ndarray, footprint_mm: np.ndarray,
                 weight: np.ndarray | None = None, style: Style = DEFAULT) -> np.ndarray:
    """Fine ground texture (grass blades, soil grain, pebbles) as a brightness gain; it fades where a pixel
    covers several texels, so far ground does not sparkle. `weight` (0..1) scales it (ground pixels)."""
    texel = style.ground_texel_mm
    n = tx.sample(("grass_blades", "soil", "speckle"), gx, gz, texel_mm=texel, variant=style.texture_variant)
    fade = np.minimum(np.float32(style.ground_fade_mm) / np.maximum(footprint_mm, np.float32(1e-3)), np.float32(1.0))
    if weight is not None:
        fade *= weight
    blades, grain, pebbles = style.ground_detail
    detail = blades * n[..., 0] + grain * n[..., 1] + pebbles * np.clip(n[..., 2] - 1.8, 0.0, 1.0)
    return 1.0 + fade * detail


def _shadow_map(scene: Scene) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Soft tree shadows on the ground as a small map in ground coordinates (x, z), 40 mm cells."""
    cell = 100.0
    x0, z0 = -16000.0, scene.row_z_mm - 4000.0
    nx, nz = 320, 120
    m = np.ones((nz, nx), np.float32)
    lt = scene.light
    if not lt.sunny:
        # overcast: a faint ambient-occlusion pool under each tree
        strength, off = scene.style.overcast_shadow_strength, np.zeros(2)
    else:
        strength = scene.style.sun_shadow_strength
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
    st = scene.style
    var = st.texture_variant
    rel = gz - scene.row_z_mm
    row = st.row_spacing_mm
    across = np.abs(rel - row * np.round(rel / row))
    ts = scene.texel_scale
    edge = tx.sample("grass", gx, gz, texel_mm=30.0 * ts, variant=var)
    soil_w = np.clip((scene.soil_half_width_mm + 120.0 * edge - across) / 120.0, 0.0, 1.0)
    patch = tx.sample("grass", gx, gz, texel_mm=6.0 * ts, variant=var)
    soil_n = tx.sample("soil", gx, gz, texel_mm=9.0 * ts, variant=var)
    x0, z0, cell = geo
    sh = cv2.remap(shadow_map, ((gx - x0) / cell).astype(np.float32), ((gz - z0) / cell).astype(np.float32),
                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
    yellow = np.clip(st.grass_dry[0] + st.grass_dry[1] * patch, 0.0, 1.0)
    grass_v = 0.8 + 0.16 * patch
    soil_v = 0.85 + 0.15 * soil_n
    out = np.empty(gx.shape + (3,), np.float32)
    grass_a, grass_b = st.grass_rgb
    soil = st.soil_rgb
    for k in range(3):
        grass = (grass_a[k] + (grass_b[k] - grass_a[k]) * yellow) * grass_v
        out[..., k] = (grass + (soil[k] * soil_v - grass) * soil_w) * sh
    return out
