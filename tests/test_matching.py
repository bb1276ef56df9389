"""Template matching on synthetic pairs: known sub-pixel shifts, rejections, awkward boxes."""

import functools

import cv2
import numpy as np
import pytest

from applepheno.device.stereo.matching import (
    CLASS_OPTIONS,
    REASONS,
    MatchOptions,
    disparity_range_px,
    match_box,
    match_boxes,
)

PAD = 80  # px of texture kept beyond the image so a shift never runs out
UP = 8  # textures are rendered UP x finer and area-averaged, so a shift of n fine px is exactly n / UP px


@functools.lru_cache(maxsize=16)
def _hires_texture(h: int, w: int, blur_px: float, seed: int, up: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pad = PAD * up
    hi = rng.random((h * up // 6, (w * up + 2 * pad) // 6)).astype(np.float32)
    hi = cv2.resize(hi, (w * up + 2 * pad, h * up), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(hi, (0, 0), blur_px * up)


def textured_pair(shift_fine: int, size=(240, 320), blur_px=1.2, seed=0, direction=(1.0, 0.0), up=UP):
    """A band-limited random texture and its copy whose content sits at x - shift_fine / up along direction.

    The shift is made at `up` x resolution by whole pixels before area-averaging, so it is exact and free of
    any interpolation kernel's bias (a warpAffine-made shift would test the kernel, not the matcher).
    """
    h, w = size
    if direction[1] != 0:
        h, w = w, h
    pad = PAD * up
    hi = _hires_texture(h, w, blur_px, seed, up)
    a = cv2.resize(hi[:, pad: pad + w * up], None, fx=1 / up, fy=1 / up, interpolation=cv2.INTER_AREA)
    b = cv2.resize(hi[:, pad + shift_fine: pad + shift_fine + w * up], None, fx=1 / up, fy=1 / up,
                   interpolation=cv2.INTER_AREA)
    m, s = a.mean(), a.std()
    a = np.clip((a - m) / s * 40 + 128, 0, 255).astype(np.uint8)
    b = np.clip((b - m) / s * 40 + 128, 0, 255).astype(np.uint8)
    # b(x) = a(x + shift): a's content appears at x - shift in b, i.e. baseline (1, 0). Flip/transpose
    # for the other directions.
    if direction == (-1.0, 0.0):
        a, b = a[:, ::-1].copy(), b[:, ::-1].copy()
    elif direction == (0.0, 1.0):
        a, b = a.T.copy(), b.T.copy()
    elif direction == (0.0, -1.0):
        a, b = a.T[::-1].copy(), b.T[::-1].copy()
    return a, b


DIRECTIONS = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_subpixel_shift_recovered_along_each_direction(direction):
    errs = []
    for n in range(UP):
        truth = 9 + n / UP
        a, b = textured_pair(9 * UP + n, direction=direction)
        h, w = a.shape
        for bw, bh in [(24, 24), (48, 48), (32, 64)]:
            x, y = w // 2 - bw // 2, h // 2 - bh // 2
            r = match_box(a, b, (x, y, x + bw, y + bh), direction, 0, 30)
            assert r.ok, r
            errs.append(r.disparity_px - truth)
    assert np.max(np.abs(errs)) < 0.05, errs


@pytest.mark.parametrize("scale", [0.5, 1.0 / 3.0])
def test_working_scale_returns_input_pixels(scale):
    for n in (0, 3, 5):
        truth = 12 + n / UP
        a, b = textured_pair(12 * UP + n, size=(300, 400), blur_px=2.0)
        r = match_box(a, b, (150, 100, 246, 196), (1.0, 0.0), 0, 40, scale=scale)
        assert r.ok and r.scale == pytest.approx(scale)
        assert abs(r.disparity_px - truth) < 0.1, (scale, r)


def test_large_box_coarse_to_fine_stays_subpixel():
    """Boxes much bigger than the refinement cap are downscaled (trunk, whole tree) and stay accurate."""
    for n in (0, 1, 3):
        truth = 20 + n / 4
        a, b = textured_pair(20 * 4 + n, size=(600, 700), blur_px=3.0, seed=3, up=4)
        for box in [(300, 40, 420, 560), (60, 30, 640, 570)]:
            r = match_box(a, b, box, (1.0, 0.0), 2, 60)
            assert r.ok and r.scale < 1.0, r
            assert abs(r.disparity_px - truth) < 0.15, (box, r)


def test_downscaled_refinement_on_oriented_texture():
    """Diagonal structure (branches, slats) under a box big enough to be refined at half scale.

    The NCC peak is then a diagonal ridge, and a strip sampled off the template's grid put the refined
    peak up to 0.4 px off along it; both sampled on one grid, the error stays at a few hundredths.
    """
    up, h, w = 4, 420, 360
    rng = np.random.default_rng(0)
    big_h, big_w = (h + 80) * up, w * up
    yy, xx = np.mgrid[0:big_h, 0:big_w].astype(np.float32) / up
    noise = cv2.resize(rng.random((big_h // 24, big_w // 24)).astype(np.float32), (big_w, big_h),
                       interpolation=cv2.INTER_CUBIC)
    hi = cv2.GaussianBlur(0.3 * np.sin(2 * np.pi * (xx + yy) / 9.0) + noise, (0, 0), 0.8 * up)

    def view(shift: int) -> np.ndarray:
        v = cv2.resize(hi[40 * up + shift: 40 * up + shift + h * up], None, fx=1 / up, fy=1 / up,
                       interpolation=cv2.INTER_AREA)
        return np.clip((v - hi.mean()) / hi.std() * 40 + 128, 0, 255).astype(np.uint8)

    main = view(0)
    for n in range(up):
        r = match_box(main, view(22 * up + n), (80, 150, 280, 350), (0.0, 1.0), 2, 40)
        assert r.scale == 0.5 and r.ok
        assert abs(r.disparity_px - (22 + n / up)) < 0.1, (n, r)


def test_iterative_peak_removes_parabola_bias():
    """The plain three-point parabola locks toward integers; the refined peak does not (see module doc)."""
    worst = {}
    for mode in ("parabola", "iterative"):
        errs = []
        for n in range(UP):
            a, b = textured_pair(10 * UP + n, blur_px=0.8, seed=5)
            r = match_box(a, b, (140, 100, 188, 148), (1.0, 0.0), 0, 30, subpixel=mode)
            errs.append(r.disparity_px - (10 + n / UP))
        worst[mode] = float(np.max(np.abs(errs)))
    assert worst["iterative"] < 0.01
    assert worst["parabola"] > 2 * worst["iterative"], worst


def test_unrelated_image_is_rejected():
    a, _ = textured_pair(0, seed=1)
    other, _ = textured_pair(0, seed=2)
    rs = match_boxes(a, other, [(x, y, x + 40, y + 40) for x in (60, 140, 220) for y in (40, 120, 180)],
                     baseline_dir=(1.0, 0.0), min_disp_px=0, max_disp_px=40)
    assert all(not r.ok for r in rs), [(r.score, r.second_score, r.reason) for r in rs]
    assert {r.reason for r in rs} <= {"low score", "ambiguous", "flat", "out of range"}


def test_uniform_template_is_textureless():
    flat = np.full((200, 300, 3), 90, np.uint8)
    a, _ = textured_pair(0)
    r = match_box(flat, cv2.cvtColor(a, cv2.COLOR_GRAY2BGR), (100, 50, 160, 110), (1.0, 0.0), 0, 40)
    assert not r.ok and r.reason == "textureless"


def test_tiny_and_outside_boxes():
    a, b = textured_pair(8 * UP)
    r = match_box(a, b, (100, 100, 102.5, 103), (1.0, 0.0), 0, 30)
    assert not r.ok and r.reason == "template too small"
    r = match_box(a, b, (-80, -50, -10, -5), (1.0, 0.0), 0, 30)
    assert not r.ok and r.reason == "template too small" and r.disparity_px is None


def test_box_partly_outside_is_clipped():
    a, b = textured_pair(9 * UP + 3)
    h, w = a.shape
    r = match_box(a, b, (w - 30, -20, w + 40, 40), (1.0, 0.0), 0, 30)
    assert r.template_box == (w - 30, 0, w, 40)
    assert r.ok and abs(r.disparity_px - (9 + 3 / UP)) < 0.05, r


def test_awkward_inputs_do_not_crash():
    """Mixed channels and depths, a target smaller than the search, boxes hanging off the image."""
    rng = np.random.default_rng(3)
    colour = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    cases = [
        (colour, rng.integers(0, 255, (200, 150, 4), dtype=np.uint8), (40, 30, 90, 80)),
        (rng.integers(0, 65535, (90, 90), dtype=np.uint16), colour, (10, 10, 60, 60)),
        (colour, np.full((10, 10, 3), 7, np.uint8), (62.6, -4.4, 132.7, 136.6)),
        (colour, rng.integers(0, 255, (3, 400), dtype=np.uint8), (20, 20, 70, 70)),
    ]
    for a, b, box in cases:
        for direction in [(1.0, 0.0), (0.0, -1.0)]:
            r = match_box(a, b, box, direction, 5, 40, scale=0.3, target_upsample=3.9)
            assert r.ok == (r.reason is None)


def test_random_arguments_never_raise():
    """Seeded fuzz over boxes, ranges, directions, scales and image kinds: a result, never an exception."""
    rng = np.random.default_rng(5)
    imgs = [rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), np.zeros((50, 70), np.uint8),
            rng.integers(0, 65535, (90, 90), dtype=np.uint16), rng.integers(0, 255, (200, 150, 4), dtype=np.uint8),
            rng.integers(0, 255, (3, 400), dtype=np.uint8), rng.integers(0, 255, (1, 1), dtype=np.uint8)]
    for _ in range(600):
        a, b = imgs[rng.integers(len(imgs))], imgs[rng.integers(len(imgs))]
        x1, y1 = rng.uniform(-50, 200, 2)
        w, h = rng.uniform(-5, 200, 2)
        d0 = rng.uniform(-10, 30)
        direction = [(0, 1), (1, 0), (0, -1), (-1, 0), (0.3, 0.95), tuple(rng.normal(size=2))][rng.integers(6)]
        kw = {"scale": float(rng.choice([1.0, 0.5, 1 / 3])), "band_px": float(rng.uniform(0, 5))}
        if rng.random() < 0.3:
            kw["center_frac"] = (float(rng.uniform(0, 1)), float(rng.uniform(0, 1)))
        if rng.random() < 0.3:
            kw["target_upsample"] = float(rng.uniform(1, 5))
        if rng.random() < 0.2:
            kw["smooth_sigma_px"] = 1.0
        r = match_box(a, b, (x1, y1, x1 + w, y1 + h), direction, d0, d0 + rng.uniform(0, 60), **kw)
        assert r.ok == (r.reason is None) and (r.reason is None or r.reason in REASONS)
        assert not r.ok or np.isfinite(r.disparity_px)


def test_disparity_beyond_range_is_out_of_range():
    """Just past the range the NCC still climbs toward the range's end: the peak is not inside it."""
    a, b = textured_pair(24 * UP, blur_px=4.0)
    r = match_box(a, b, (150, 100, 198, 148), (1.0, 0.0), 2, 20)
    assert not r.ok and r.reason == "out of range", r
    # Far past it nothing in the range correlates.
    a, b = textured_pair(60 * UP)
    assert not match_box(a, b, (150, 100, 198, 148), (1.0, 0.0), 2, 20).ok
    # The same pair with the range covering the truth matches.
    r = match_box(a, b, (150, 100, 198, 148), (1.0, 0.0), 2, 70)
    assert r.ok and abs(r.disparity_px - 60) < 0.05


def test_texture_parallel_to_baseline_is_flat():
    """Stripes running along the baseline give no disparity cue (the aperture problem)."""
    y = np.arange(200, dtype=np.float32)[:, None]
    stripes = (128 + 60 * np.sin(y / 3.0) + np.zeros((1, 300), np.float32)).astype(np.uint8)
    r = match_box(stripes, stripes, (100, 60, 148, 108), (1.0, 0.0), 0, 40)
    assert not r.ok and r.reason == "flat", r


def test_repeated_texture_is_ambiguous():
    x = np.arange(400, dtype=np.float32)[None, :]
    yy = np.arange(200, dtype=np.float32)[:, None]
    period = 14.0
    tile = 128 + 50 * np.sin(2 * np.pi * x / period) + 20 * np.sin(yy / 5.0)
    img = tile.astype(np.uint8)
    shifted = np.roll(img, -5, axis=1)
    r = match_box(img, shifted, (200, 60, 240, 100), (1.0, 0.0), 0, 40)
    assert not r.ok and r.reason == "ambiguous", r


def test_centre_crop_picks_the_object_not_its_background():
    """A box that is 3/4 background (another depth): its centre alone gives the object's disparity."""
    bg, bg_t = textured_pair(5 * UP, size=(300, 400), seed=7)
    fg, fg_t = textured_pair(15 * UP, size=(300, 400), seed=8)
    main, target = bg.copy(), bg_t.copy()
    main[120:180, 180:240] = fg[120:180, 180:240]
    target[120:180, 165:225] = fg[120:180, 180:240]  # the object sits 15 px to the left in the target
    box = (150, 90, 270, 210)  # object (60 x 60) in the middle of a 120 x 120 box
    whole = match_box(main, target, box, (1.0, 0.0), 0, 40, max_plateau_px=40, ambiguity_margin=-1,
                      ambiguity_ratio=0)
    centre = match_box(main, target, box, (1.0, 0.0), 0, 40, center_frac=0.45)
    assert abs(whole.disparity_px - 15) > 1  # the background drags the whole box off the object
    assert centre.ok and abs(centre.disparity_px - 15) < 0.1, centre
    assert centre.template_box == (183.0, 123.0, 237.0, 177.0)


def test_centre_crop_per_axis():
    a, b = textured_pair(10 * UP, size=(300, 400))
    r = match_box(a, b, (100, 50, 160, 170), (0.0, 1.0), 0, 30, center_frac=(0.5, 1.0))
    assert r.template_box == (115.0, 50.0, 145.0, 170.0)
    r = match_box(a, b, (100, 50, 160, 170), (1.0, 0.0), 0, 30, **CLASS_OPTIONS["trunk"])
    assert r.template_box == (115.0, 50.0, 145.0, 170.0)
    assert r.ok and abs(r.disparity_px - 10) < 0.05


def test_matched_box_and_disparity_agree():
    for direction in DIRECTIONS:
        a, b = textured_pair(11 * UP + 4, direction=direction)
        h, w = a.shape
        r = match_box(a, b, (w / 2 - 20.3, h / 2 - 20.7, w / 2 + 20.2, h / 2 + 20.4), direction, 0, 30)
        assert r.ok
        t, m = r.template_box, r.matched_box
        c_main = np.array([(t[0] + t[2]) / 2, (t[1] + t[3]) / 2])
        c_tgt = np.array([(m[0] + m[2]) / 2, (m[1] + m[3]) / 2])
        assert np.dot(c_main - c_tgt, direction) == pytest.approx(r.disparity_px)
        assert abs(r.disparity_px - 11.5) < 0.05 and abs(r.cross_px) < 0.05


@pytest.mark.parametrize("direction", [(0.6, 0.8), (-0.8, 0.6)])
def test_slanted_baseline(direction):
    """A baseline off the image axes (a phone whose modules sit diagonally): search along it."""
    rng = np.random.default_rng(11)
    h, w, pad = 200, 240, 40
    hi = rng.random(((h + 2 * pad) * UP // 6, (w + 2 * pad) * UP // 6)).astype(np.float32)
    hi = cv2.resize(hi, ((w + 2 * pad) * UP, (h + 2 * pad) * UP), interpolation=cv2.INTER_CUBIC)
    hi = cv2.GaussianBlur(hi, (0, 0), 1.2 * UP)

    def view(ox: int, oy: int) -> np.ndarray:
        x0, y0 = pad * UP + ox, pad * UP + oy
        a = cv2.resize(hi[y0:y0 + h * UP, x0:x0 + w * UP], None, fx=1 / UP, fy=1 / UP,
                       interpolation=cv2.INTER_AREA)
        return np.clip((a - 0.5) * 400 + 128, 0, 255).astype(np.uint8)

    main = view(0, 0)
    for m in (17, 19, 22):  # d = 5 m / UP, so both components are whole fine px
        d = 5 * m / UP
        fx, fy = round(direction[0] * 5 * m), round(direction[1] * 5 * m)
        target = view(fx, fy)  # content at p in main sits at p - d * direction in target
        r = match_box(main, target, (90, 70, 138, 118), direction, 2, 30)
        assert r.ok and abs(r.disparity_px - d) < 0.05 and abs(r.cross_px) < 0.05, (m, r)


def test_disparity_range_px():
    lo, hi = disparity_range_px(5000.0, 12.0)
    assert (lo, hi) == pytest.approx((6.0, 120.0))
    assert disparity_range_px(5000.0, (0.0, 12.0, 0.0), 2000, 3500) == pytest.approx((5000 * 12 / 3500, 30.0))
    with pytest.raises(ValueError):
        disparity_range_px(5000.0, 12.0, 0, 100)


def test_bad_arguments():
    a, b = textured_pair(8 * UP)
    with pytest.raises(TypeError):
        match_box(a, b, (10, 10, 50, 50), (1.0, 0.0), 0, 20, no_such_option=1)
    with pytest.raises(ValueError):
        match_box(a, b, (10, 10, 50, 50), (0.0, 0.0), 0, 20)
    with pytest.raises(ValueError):
        match_box(a, b, (10, 10, 50, 50), (1.0, 0.0))
    assert MatchOptions.from_kwargs({"min_score": 0.7}).min_score == 0.7
