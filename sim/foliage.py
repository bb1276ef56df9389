"""Leaves and wires: flat 3D polygons and segments, projected exactly and filled with cv2 at sub-pixel
precision, shaded by how deep in the crown they sit."""

from __future__ import annotations

import math

import numpy as np

from applepheno.sim.cameras import ViewCamera
from applepheno.sim.scene import Leaves, Scene
from applepheno.sim.shading import (
    NEAR_MM,
    SUBPIX,
    CamLight,
    crown_light,
    lambert,
)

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
