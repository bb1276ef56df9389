"""The ground plane refined on the pixels: it must undo a wrong row slope that the dense map's staircase gives."""

import cv2
import numpy as np

from applepheno.device.stereo.plane_refine import refine_plane

H, W = 700, 900
TRUE_PLANE = (0.0015, 0.0100, -2.0)  # d = a x + b y + c: the ground coming nearer row by row


def _texture(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (H, W)).astype(np.float32), (0, 0), 1.5)
    return cv2.normalize(img, None, 20, 235, cv2.NORM_MINMAX).astype(np.uint8)


def _ultrawide_of(main: np.ndarray, plane, baseline_dir) -> np.ndarray:
    """The second view of a textured plane: the point at p in main is at p - d(p) * baseline_dir."""
    bx, by = baseline_dir
    qy, qx = np.mgrid[0:H, 0:W].astype(np.float64)
    px, py = qx.copy(), qy.copy()
    for _ in range(6):  # p = q + d(p) * b, solved by fixed point (the plane's slope is 1 %)
        d = plane[0] * px + plane[1] * py + plane[2]
        px, py = qx + d * bx, qy + d * by
    return cv2.remap(main, px.astype(np.float32), py.astype(np.float32), cv2.INTER_CUBIC)


def _samples():
    ys, xs = np.mgrid[420:680:2, 40:860:2]  # a strip of rows near the bottom, as below a tree's base
    return xs.ravel().astype(float), ys.ravel().astype(float)


def _d(plane, x, y):
    return plane[0] * x + plane[1] * y + plane[2]


def test_a_wrong_row_slope_is_undone_on_either_baseline():
    xs, ys = _samples()
    main = _texture(1)
    for baseline_dir in ((0.0, 1.0), (-1.0, 0.0)):
        uw = _ultrawide_of(main, TRUE_PLANE, baseline_dir)
        # what a staircase fit over one step gives: the row slope a third low, right at the strip's middle
        start = (TRUE_PLANE[0], TRUE_PLANE[1] * 0.67, TRUE_PLANE[2] + TRUE_PLANE[1] * 0.33 * 550)
        assert np.abs(_d(start, xs, ys) - _d(TRUE_PLANE, xs, ys)).max() > 0.4
        r = refine_plane(main, uw, baseline_dir, start, xs, ys)
        assert r.reason is None, r.reason
        assert abs(r.plane[1] / TRUE_PLANE[1] - 1) < 0.02, (baseline_dir, r.plane)
        assert np.abs(_d(r.plane, xs, ys) - _d(TRUE_PLANE, xs, ys)).max() < 0.05


def test_brightness_differences_between_the_cameras_do_not_move_the_plane():
    xs, ys = _samples()
    main = _texture(2)
    uw = cv2.convertScaleAbs(_ultrawide_of(main, TRUE_PLANE, (0.0, 1.0)), alpha=0.8, beta=25)
    start = (TRUE_PLANE[0], TRUE_PLANE[1] * 1.3, TRUE_PLANE[2] - TRUE_PLANE[1] * 0.3 * 550)
    r = refine_plane(main, uw, (0.0, 1.0), start, xs, ys)
    assert r.plane is not None and abs(r.plane[1] / TRUE_PLANE[1] - 1) < 0.02


def test_two_unrelated_photos_or_too_few_pixels_are_refused():
    xs, ys = _samples()
    r = refine_plane(_texture(3), _texture(4), (0.0, 1.0), TRUE_PLANE, xs, ys)
    assert r.plane is None and r.reason
    few = refine_plane(_texture(3), _texture(3), (0.0, 1.0), TRUE_PLANE, xs[:50], ys[:50])
    assert few.plane is None and "too few" in few.reason


def test_a_real_wall_from_two_wrong_starts_comes_to_one_plane_near_the_truth():
    """Middlebury Teddy (real photos, quarter resolution): a 160 x 120 px patch of the background wall, whose
    ground-truth disparity is planar to 0.18 px rms. Started 0.5 px off in slope or in offset, the refinement
    lands on the same plane, within 0.2 px (mean) of the plane fitted to the truth."""
    from pathlib import Path

    from applepheno.device.stereo.middlebury import load_middlebury

    scene = load_middlebury(Path(__file__).resolve().parents[1].parent / "shared" / "data" / "stereo" / "middlebury"
                            / "Teddy")
    ys, xs = np.mgrid[0:120, 60:220]
    ok = np.isfinite(scene.disp0[0:120, 60:220]) & scene.nonoccluded[0:120, 60:220]
    xs, ys = xs[ok].astype(float), ys[ok].astype(float)
    a = np.column_stack([xs, ys, np.ones_like(xs)])
    truth, *_ = np.linalg.lstsq(a, scene.disp0[0:120, 60:220][ok], rcond=None)
    mx, my = xs.mean(), ys.mean()
    starts = [(truth[0] + 0.004, truth[1] - 0.004, truth[2] - 0.004 * mx + 0.004 * my),
              (truth[0], truth[1], truth[2] + 0.5)]
    planes = []
    for start in starts:
        r = refine_plane(scene.im0, scene.im1, (1.0, 0.0), start, xs, ys)  # right image: x - d
        assert r.reason is None and r.ncc > 0.95
        planes.append(np.array(r.plane))
    assert np.abs(a @ planes[0] - a @ planes[1]).max() < 0.02
    assert np.abs(a @ planes[0] - a @ truth).mean() < 0.2
