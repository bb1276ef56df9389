"""Stem widths from silhouette edges (device/measure/refine.py).

Each test names the mutation of the rule that makes it fail.
"""

import cv2
import numpy as np
import pytest

from applepheno.device.measure.refine import stem_width

BARK_BGR = (40.0, 80.0, 130.0)  # brown
GRASS_BGR = (40.0, 108.5, 74.0)  # green of the same luma: 0.114 B + 0.587 G + 0.299 R


def stem_scene(width_px: float, noise: float = 4.0, seed: int = 0) -> np.ndarray:
    """A vertical stem of `width_px` centred on column 200 (px centres at whole numbers, as in OpenCV) on
    grass, anti-aliased, with sensor noise."""
    rng = np.random.default_rng(seed)
    xs = np.arange(400, dtype=np.float64)
    cover = np.clip(width_px / 2 + 0.5 - np.abs(xs - 200.0), 0.0, 1.0)  # the share of each px the stem covers
    img = np.empty((300, 400, 3))
    for c in range(3):
        img[:, :, c] = GRASS_BGR[c] + cover[None, :] * (BARK_BGR[c] - GRASS_BGR[c])
    img += rng.normal(0.0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_bark_and_grass_of_one_brightness_are_told_apart_in_colour():
    # Mutation caught: reading the edges in grey (the profile's luma), as before the colour projection.
    img = stem_scene(37.0)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    lum_bark = 0.114 * BARK_BGR[0] + 0.587 * BARK_BGR[1] + 0.299 * BARK_BGR[2]
    lum_grass = 0.114 * GRASS_BGR[0] + 0.587 * GRASS_BGR[1] + 0.299 * GRASS_BGR[2]
    assert abs(lum_bark - lum_grass) < 0.5
    g = stem_width(gray, 200.0, 150, 45.0, 40.0)
    assert not g.ok or abs(g.width_px - 37.0) > 3.0  # grey sees noise only: no reading, or a wrong one
    r = stem_width(img, 200.0, 150, 45.0, 40.0)
    assert r.ok and abs(r.width_px - 37.0) < 0.6
    assert abs(r.center_x_px - 200.0) < 0.5


def test_the_colour_reading_is_sub_pixel_over_widths():
    # Mutation caught: the projection on a fixed axis (or none) in place of the stem's own colour contrast,
    # and a whole-px edge (no parabola refinement).
    for w in (12.3, 24.6, 61.5):
        r = stem_width(stem_scene(w, seed=int(w)), 200.0, 150, 1.3 * w, 40.0)
        assert r.ok and abs(r.width_px - w) < 0.35, (w, r)


def test_grey_images_still_read():
    # The grey path stays for callers without colour: a dark stem on a lighter background.
    img = np.full((300, 400), 150, np.uint8)
    img[:, 180:221] = 60
    r = stem_width(img, 200.0, 150, 50.0, 40.0)
    assert r.ok and abs(r.width_px - 41.0) < 0.6


class _Identity:
    """A virtual camera whose image is the main photo itself."""

    main_scale = 1.0

    @staticmethod
    def from_main_px(points):
        return [tuple(p) for p in points]


def test_the_trunk_is_read_in_colour_where_grey_finds_no_edges():
    # Mutation caught: "fallback" reading grey only (the trunk then falls to its box width).
    from types import SimpleNamespace

    from applepheno.device.geometry import Intrinsics
    from applepheno.device.measure.phenotypes import MeasureOptions, ObjectDepth
    from applepheno.device.measure.stem_edges import read_stem_edges

    img = stem_scene(37.0, noise=0.0)  # noiseless: grey is exactly flat, and finds no edge pair by chance
    cam = Intrinsics(1000.0, 200.0, 150.0, 400, 300)
    objects = [ObjectDepth(0, "trunk", (177.0, 20.0, 223.0, 110.0), 0.8, 2000.0),
               ObjectDepth(1, "trunk", (177.0, 110.0, 223.0, 200.0), 0.8, 2000.0),
               ObjectDepth(2, "graft", (170.0, 200.0, 230.0, 280.0), 0.8, 2000.0)]
    vp = SimpleNamespace(main=img, camera=_Identity())
    assert read_stem_edges(vp, objects, cam, MeasureOptions(edge_colour="grey")).trunk_width_px is None
    fallback = read_stem_edges(vp, objects, cam, MeasureOptions(edge_colour="fallback"))
    assert fallback.trunk_width_px is not None and abs(fallback.trunk_width_px - 37.0) < 0.6


def test_without_a_graft_the_trunk_is_the_median_of_the_lowest_boxes():
    # No graft box: nothing anchors the reading 10 cm above the union, and the lowest trunk box often sits on
    # the union's bulge. Mutation caught: reading the lowest box alone (as "lowest" does), or the widest box.
    from types import SimpleNamespace

    from applepheno.device.geometry import Intrinsics
    from applepheno.device.measure.phenotypes import MeasureOptions, ObjectDepth
    from applepheno.device.measure.stem_edges import read_stem_edges

    img = np.full((300, 400, 3), 170, np.uint8)
    img[:220, 182:219] = 60  # the trunk, 37 px
    img[220:, 165:236] = 60  # the union and rootstock below it, 71 px
    cam = Intrinsics(1000.0, 200.0, 150.0, 400, 300)
    objects = [ObjectDepth(0, "trunk", (176.0, 40.0, 224.0, 120.0), 0.8, 2000.0),
               ObjectDepth(1, "trunk", (176.0, 120.0, 224.0, 200.0), 0.8, 2000.0),
               ObjectDepth(2, "trunk", (160.0, 215.0, 240.0, 295.0), 0.8, 2000.0)]
    vp = SimpleNamespace(main=img, camera=_Identity())
    lowest = read_stem_edges(vp, objects, cam, MeasureOptions(trunk_without_graft="lowest"))
    assert lowest.trunk_width_px is not None and abs(lowest.trunk_width_px - 71.0) < 1.0
    median = read_stem_edges(vp, objects, cam, MeasureOptions(trunk_without_graft="median3"))
    assert median.trunk_width_px is not None and abs(median.trunk_width_px - 37.0) < 1.0
    assert median.trunk_probe.y_px < 215  # read on a box of the trunk, not on the union
    # and the per-tree record says where it was read (mutation caught: "100 mm above the graft" with no graft)
    from applepheno.device.measure.phenotypes import measure_tree

    method = measure_tree(objects, cam, edges=median).trunk_diameter.detail["method"]
    assert method == "silhouette edges at the lowest trunk boxes (no graft box)"


def test_a_stem_reads_the_same_wherever_it_sits_in_the_photo():
    # Mutations caught: the band cut from the photo without shifting the sampling maps by the cut's corner, or
    # cut one column short of the last sample's right neighbour. Only the band is converted to float; it must
    # read what the whole photo would.
    img = stem_scene(23.4, seed=3)
    big = np.zeros((300 + 61, 400 + 137, 3), np.uint8)
    big[61:, 137:] = img
    for lean in (0.0, 7.5):
        a = stem_width(img, 201.3, 150.0, 23.0, 40.0, lean_deg=lean)
        b = stem_width(big, 201.3 + 137, 150.0 + 61, 23.0, 40.0, lean_deg=lean)
        assert a.ok and b.ok
        assert a.center_x_px == pytest.approx(200.0, abs=0.15) and a.width_px == pytest.approx(23.4, abs=0.3)
        assert b.width_px == pytest.approx(a.width_px, abs=1e-4)  # float32 maps round 201.3 and 338.3 apart
        assert b.center_x_px == pytest.approx(a.center_x_px + 137, abs=1e-4)
    # The band's last sample lies at x 225.6, so column 226 is its right neighbour: a photo that ends there
    # reads as the whole one does, here with that column bright enough to be taken for the stem's edge.
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    grey[:, 226] = 255
    whole = stem_width(grey, 201.3, 150.0, 23.0, 40.0)
    cut = stem_width(grey[:, :227], 201.3, 150.0, 23.0, 40.0)
    assert whole.ok and cut.ok and cut.width_px == pytest.approx(whole.width_px, abs=1e-4)
    assert not stem_width(grey[:, :226], 201.3, 150.0, 23.0, 40.0).ok  # one column less: refused


def test_the_trunk_read_at_several_heights_keeps_their_median():
    # A bud or a wire at the 10 cm mark gives one probe a wrong edge pair; probes spread over 60 mm about the
    # mark, and their median, do not follow it. Mutation caught: the middle probe's reading kept (as one probe
    # does), or the widest of the probes.
    from types import SimpleNamespace

    from applepheno.device.geometry import Intrinsics
    from applepheno.device.measure.phenotypes import MeasureOptions, ObjectDepth
    from applepheno.device.measure.stem_edges import read_stem_edges

    img = np.full((300, 400, 3), 170, np.uint8)
    img[:220, 190:210] = 60  # the trunk, 20 px (20 mm at 1 m and a focal of 1000 px)
    for y in range(220, 300):  # the union, widest (50 px) at row 250, where its box is centred
        half = round(25 - 0.6 * abs(y - 250))
        img[y, 200 - half:200 + half] = 60
    img[140:161, 185:215] = 60  # a bud 10 cm above the union: 30 px across
    cam = Intrinsics(1000.0, 200.0, 150.0, 400, 300)
    objects = [ObjectDepth(0, "trunk", (186.0, 40.0, 214.0, 120.0), 0.8, 1000.0),
               ObjectDepth(1, "trunk", (186.0, 120.0, 214.0, 210.0), 0.8, 1000.0),
               ObjectDepth(2, "graft", (172.0, 220.0, 228.0, 280.0), 0.8, 1000.0)]
    vp = SimpleNamespace(main=img, camera=_Identity())
    one = read_stem_edges(vp, objects, cam, MeasureOptions(trunk_probes=1))
    assert one.trunk_probe.y_px == pytest.approx(150.0, abs=1.0)  # 100 mm above the union's widest row
    assert one.trunk_width_px == pytest.approx(30.0, abs=1.0)  # on the bud
    five = read_stem_edges(vp, objects, cam, MeasureOptions(trunk_probes=5, trunk_span_mm=60.0))
    assert five.trunk_width_px == pytest.approx(20.0, abs=1.0)
    assert 120.0 <= five.trunk_probe.y_px <= 180.0  # one of the probes spread over 60 mm about the mark
    assert (one.trunk_reads, five.trunk_reads) == (1, 5)  # how many probes found an edge pair
    hidden = img.copy()
    hidden[95:135] = 170  # the stem hidden about the highest probe (row 120, 3 cm above the mark): 4 of 5 read it
    vp_hidden = SimpleNamespace(main=hidden, camera=_Identity())
    assert read_stem_edges(vp_hidden, objects, cam, MeasureOptions(trunk_probes=5)).trunk_reads == 4
