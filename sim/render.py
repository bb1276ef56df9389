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

import cv2
import numpy as np

from applepheno.sim.background import render_background
from applepheno.sim.cameras import ViewCamera
from applepheno.sim.foliage import _in_view, _wire_items, leaf_draw_items
from applepheno.sim.primitives import (
    _draw_tube_quad,
    draw_fruit,
    draw_tube_chunk,
)
from applepheno.sim.scene import Scene
from applepheno.sim.shading import (
    LOD_PX,
    NEAR_MM,
    SUBPIX,
    Frame,
    cam_light,
)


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
