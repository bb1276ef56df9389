"""Where and how wide the stem is read in the main photo: probes placed from the stem's boxes, and the widths
their silhouette edges give (the union as the widest row of a scan down its box, the trunk 10 cm above it)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from applepheno.device.geometry import Intrinsics, trunk_diameter_from_box
from applepheno.device.measure.phenotypes import (
    STEM_FROM_DEPTH,
    MeasureOptions,
    ObjectDepth,
    lean_of,
    select_target,
    stem_depth,
)
from applepheno.device.measure.refine import stem_width
from applepheno.device.stereo.virtual_focal import VirtualPair


@dataclass(frozen=True)
class StemProbe:
    """Where to read the stem's width in the main photo: a band of rows about (x, y), along the lean."""

    x_px: float
    y_px: float
    expected_width_px: float  # horizontal width the boxes suggest
    band_px: float
    lean_deg: float
    lean_sign: float  # +1: the stem's top leans to +x
    up_px_per_mm: tuple[float, float] = (0.0, 0.0)  # image step of 1 mm up the stem (x, y); 0: not known

    def moved_up(self, mm: float) -> StemProbe:
        dx, dy = self.up_px_per_mm
        return replace(self, x_px=self.x_px + mm * dx, y_px=self.y_px + mm * dy)


@dataclass(frozen=True)
class StemEdges:
    """Horizontal stem widths (main-photo px) read from silhouette edges at the probes, None where unread."""

    trunk_width_px: float | None
    trunk_probe: StemProbe | None
    graft_width_px: float | None
    graft_probe: StemProbe | None
    # the trunk read at its lowest boxes' centres instead of above the union: a second reading for a trunk
    # whose first fails the check against the union
    trunk_boxes_width_px: float | None = None
    trunk_boxes_probe: StemProbe | None = None
    trunk_reads: int = 1  # how many of the trunk's probes found an edge pair


def _trunk_probe(x_px: float, y_px: float, box_diameter_px: float, lean_deg: float, lean_sign: float) -> StemProbe:
    """A trunk probe: the horizontal width a box-solved diameter shows at this lean, and a band of 0.8 of it."""
    d_px = box_diameter_px / max(math.cos(math.radians(lean_deg)), 0.5)
    return StemProbe(x_px, y_px, d_px, max(3.0, 0.8 * d_px), lean_deg, lean_sign)


def stem_probes(objects: list[ObjectDepth], cam: Intrinsics,
                opts: MeasureOptions | None = None) -> tuple[StemProbe | None, list[StemProbe]]:
    """Where the trunk (trunk_height_mm above the graft) and the graft union should be read."""
    opts = opts or MeasureOptions()
    objects = select_target(objects, cam)
    trunks = [o for o in objects if o.cls_name == "trunk"]
    grafts = [o for o in objects if o.cls_name == "graft"]
    depth, _ = stem_depth(objects)
    if depth is None:
        depth = next((o.depth_mm for o in objects if o.depth_mm is not None), None)
    lean, sign = lean_of(trunks)
    a = math.radians(lean)
    graft = max(grafts, key=lambda g: g.score) if grafts else None
    trunk_probe = None
    if trunks and depth is not None:
        order = sorted(trunks, key=lambda t: t.box[3], reverse=True)
        px_per_mm = cam.focal_px / depth
        up = (sign * px_per_mm * math.sin(a), -px_per_mm * math.cos(a))
        if graft is not None:
            gx, gy = graft.center
            x, y = gx + opts.trunk_height_mm * up[0], gy + opts.trunk_height_mm * up[1]
        else:
            x, y = order[0].center
        # The expected width sets the edge search window: take it from the trunk boxes at the probe's row
        # (the lowest box often takes in the graft union's bulge and would double the window).
        at_row = [t for t in trunks if t.box[1] <= y <= t.box[3]] or order[:1]
        trunk_probe = replace(_trunk_probe(x, y, float(np.median([trunk_diameter_from_box(t.width, t.height, lean)
                                                                  for t in at_row])), lean, sign), up_px_per_mm=up)
    graft_probes = []
    if graft is not None:
        gx, gy = graft.center
        h = graft.height
        # A scan down the union: its widest row is the graft itself, wherever the box was drawn.
        for f in np.linspace(-0.4, 0.4, 9):
            graft_probes.append(StemProbe(gx - sign * f * h * math.tan(a), gy + f * h,
                                          graft.width / max(math.cos(a), 0.5), max(3.0, 0.08 * h), lean, sign))
    return trunk_probe, graft_probes


def trunk_probes_without_graft(objects: list[ObjectDepth], cam: Intrinsics, n: int = 3) -> list[StemProbe]:
    """Probes at the centres of the target's lowest `n` trunk boxes, for a stem whose graft was not detected."""
    target = select_target(objects, cam)
    trunks = sorted((o for o in target if o.cls_name == "trunk" and o.match_reason != STEM_FROM_DEPTH),
                    key=lambda t: t.box[3], reverse=True)
    lean, sign = lean_of(trunks)
    return [_trunk_probe(*t.center, trunk_diameter_from_box(t.width, t.height, lean), lean, sign) for t in trunks[:n]]


def _probe_width(image: np.ndarray, probe: StemProbe, cam) -> float | None:
    """Read one probe in the virtual main image; the width comes back in main-photo px."""
    (x, y), = cam.from_main_px([[probe.x_px, probe.y_px]])
    s = cam.main_scale
    r = stem_width(image, x, y, probe.expected_width_px * s, probe.band_px * s, probe.lean_deg, probe.lean_sign)
    if not r.ok:
        return None
    # An edge pair far from what the boxes say is a branch, a leaf or the ground, not the stem.
    if not 0.6 < r.width_px / (probe.expected_width_px * s) < 1.6:
        return None
    return r.width_px / s


def read_stem_edges(vp: VirtualPair, objects: list[ObjectDepth], main_cam, opts: MeasureOptions) -> StemEdges:
    """Stem widths from silhouette edges: the graft union as the widest row of a scan down its box, the
    trunk `trunk_height_mm` above that row (the paper measures 10 cm above the graft); with no graft box, the
    trunk as the median reading at the lowest trunk boxes (`trunk_without_graft`)."""
    trunk_probe, graft_probes = stem_probes(objects, main_cam, opts)
    if not opts.edges or (trunk_probe is None and not graft_probes):
        return StemEdges(None, trunk_probe, None, None)
    if opts.edge_colour not in ("grey", "fallback", "trunk", "both"):
        raise ValueError(f"edge_colour {opts.edge_colour!r}: expected grey, fallback, trunk or both")
    if opts.trunk_without_graft not in ("lowest", "median3"):
        raise ValueError(f"trunk_without_graft {opts.trunk_without_graft!r}: expected lowest or median3")
    gray = cv2.cvtColor(vp.main, cv2.COLOR_BGR2GRAY) if vp.main.ndim == 3 else vp.main
    graft_image = vp.main if opts.edge_colour == "both" else gray
    trunk_image = vp.main if opts.edge_colour in ("trunk", "both") else gray
    widths = np.array([np.nan if w is None else w
                       for w in (_probe_width(graft_image, p, vp.camera) for p in graft_probes)])
    graft_w, graft_probe = None, None
    if len(widths):
        # Median of three neighbours, so one stray edge pair (a weed, the rootstock's clutter) makes no
        # peak; and the peak is sought in the middle half of the box, which was drawn around the union.
        smooth = np.full(len(widths), np.nan)
        for i in range(len(widths)):
            win = widths[max(0, i - 1):i + 2]
            if np.isfinite(win).sum() >= 2:
                smooth[i] = np.nanmedian(win)
        idx = np.arange(len(widths))
        middle = np.abs(idx - (len(widths) - 1) / 2) <= (len(widths) - 1) / 4
        cand = np.where(middle & np.isfinite(smooth), smooth, -np.inf)
        if np.isfinite(cand).any():
            k = int(np.argmax(cand))
            graft_w, graft_probe = float(smooth[k]), graft_probes[k]
            if trunk_probe is not None:
                centre = graft_probes[len(graft_probes) // 2]
                trunk_probe = replace(trunk_probe, x_px=trunk_probe.x_px + graft_probe.x_px - centre.x_px,
                                      y_px=trunk_probe.y_px + graft_probe.y_px - centre.y_px)

    def read_trunk(probe: StemProbe) -> float | None:
        w = _probe_width(trunk_image, probe, vp.camera)
        if w is None and opts.edge_colour == "fallback" and vp.main.ndim == 3:
            w = _probe_width(vp.main, probe, vp.camera)
        return w

    def median_reading(probes) -> tuple[StemProbe | None, float | None, int]:
        """The probe whose reading is the median of those that found an edge pair, and how many did."""
        read = sorted(((p, w) for p in probes if (w := read_trunk(p)) is not None), key=lambda pw: pw[1])
        return (*read[len(read) // 2], len(read)) if read else (None, None, 0)

    trunk_w, reads = None, 0
    boxes_probe, boxes_w, boxes_reads = (median_reading(trunk_probes_without_graft(objects, main_cam))
                                         if trunk_probe is not None else (None, None, 0))
    if trunk_probe is not None and not graft_probes and opts.trunk_without_graft == "median3":
        trunk_probe, trunk_w, reads = boxes_probe or trunk_probe, boxes_w, boxes_reads
    if trunk_w is None and trunk_probe is not None:
        if opts.trunk_probes > 1 and graft_probes:
            # probes spread about the 10 cm mark
            offsets = np.linspace(-opts.trunk_span_mm / 2, opts.trunk_span_mm / 2, opts.trunk_probes)
            probe, trunk_w, reads = median_reading(trunk_probe.moved_up(float(mm)) for mm in offsets)
            trunk_probe = probe or trunk_probe
        else:
            trunk_w = read_trunk(trunk_probe)
            reads = int(trunk_w is not None)
    return StemEdges(trunk_w, trunk_probe, graft_w, graft_probe, boxes_w, boxes_probe, reads)
