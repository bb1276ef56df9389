"""Matching on real photographs: the Middlebury 2014 quarter-resolution training pairs.

Templates are cut from im0 at detection-like sizes and matched into im1 (the right camera, so the baseline
direction is (1, 0): x_right = x_left - d). The truth of a template is the median ground-truth disparity over
its non-occluded pixels.

Template selection (seeded, per scene), so that a template has one disparity and something to match:
- sizes 24-96 px squares and 2:1 tall boxes (16x32 to 48x96), positions uniform at random;
- >= 95 % of its pixels non-occluded with known disparity;
- no depth edge inside: ground truth P95 - P5 < 1 px and max - min < 1.5 px over those pixels. (An IQR
  alone lets through a box that is 80 % blank wall and 20 % of a textured object at another depth: the
  object decides the match, the wall the median);
- textured along the baseline: mean |dI/dx| >= 1.5 grey levels / px (Sobel / 8) and intensity std >= 10;
- its whole search segment inside im1; centres >= 12 px apart (distinct places, not one spot many times).

The degraded run makes im1 look like a virtual-focal ultra-wide image: downscaled 3-5x (INTER_AREA), darker
(gain 0.6-0.8, gamma 1.1-1.2), Gaussian noise (2 grey levels), JPEG (quality 90) at the small size, then
brought back to im0's size (INTER_LINEAR, as the virtual focal does). Matching gets target_upsample = the
factor. The floors asserted below sit a few points under what was measured (see the report printed with -s).
"""

from pathlib import Path

import cv2
import numpy as np
import pytest

from applepheno.device.stereo.matching import match_box
from applepheno.device.stereo.middlebury import load_middlebury

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "stereo" / "middlebury"
SCENES = ("Adirondack", "Motorcycle", "Piano", "Teddy")
SIZES = [(24, 24), (32, 32), (48, 48), (64, 64), (96, 96), (16, 32), (24, 48), (32, 64), (48, 96)]  # (w, h)
BAND_PX = 2.0  # Middlebury's own vertical residual is up to ~0.5 px (calib.txt dymax)


def pick_templates(scene, n: int, rng: np.random.Generator, tries: int = 20000):
    gray = cv2.cvtColor(scene.im0, cv2.COLOR_BGR2GRAY).astype(np.float32)
    grad_x = np.abs(cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)) / 8.0
    h_img, w_img = gray.shape
    out, centres = [], []
    for _ in range(tries):
        if len(out) == n:
            break
        w, h = SIZES[rng.integers(len(SIZES))]
        x, y = int(rng.integers(0, w_img - w)), int(rng.integers(0, h_img - h))
        known = scene.nonoccluded[y:y + h, x:x + w]
        if known.mean() < 0.95:
            continue
        gt = scene.disp0[y:y + h, x:x + w][known]
        p5, p95 = np.percentile(gt, [5, 95])
        if p95 - p5 >= 1.0 or gt.max() - gt.min() >= 1.5:
            continue
        if gray[y:y + h, x:x + w].std() < 10 or grad_x[y:y + h, x:x + w].mean() < 1.5:
            continue
        if x - gt.max() - BAND_PX - 2 < 0:
            continue
        c = (x + w / 2, y + h / 2)
        if any(abs(c[0] - a) < 12 and abs(c[1] - b) < 12 for a, b in centres):
            continue
        centres.append(c)
        out.append(((x, y, x + w, y + h), float(np.median(gt))))
    return out


def degrade_like_ultrawide(img: np.ndarray, factor: float, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    small = cv2.resize(img, (round(w / factor), round(h / factor)), interpolation=cv2.INTER_AREA)
    small = small.astype(np.float32) / 255.0
    small = rng.uniform(0.6, 0.8) * small ** rng.uniform(1.1, 1.2)
    small = small * 255.0 + rng.normal(0.0, 2.0, small.shape)
    small = np.clip(small, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    small = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def run_scene(name: str, seed: int, degraded: bool, n: int = 100):
    scene = load_middlebury(DATA / name)
    rng = np.random.default_rng(seed)
    factor = float(rng.uniform(3.0, 5.0))
    target = degrade_like_ultrawide(scene.im1, factor, rng) if degraded else scene.im1
    extra = {"target_upsample": factor} if degraded else {}
    rows = []
    for box, truth in pick_templates(scene, n, rng):
        r = match_box(scene.im0, target, box, (1.0, 0.0), 0.0, float(scene.ndisp), band_px=BAND_PX, **extra)
        err = abs(r.disparity_px - truth) if r.disparity_px is not None else np.inf
        rows.append((err, r.ok, r.reason))
    return rows


def summarise(rows) -> dict:
    err = np.array([r[0] for r in rows])
    ok = np.array([r[1] for r in rows])
    return {
        "n": len(rows),
        "accepted": float(ok.mean()),
        "ok_within_0.5": float((ok & (err < 0.5)).mean()),  # the strict number: rejected count as misses
        "within_0.5": float((err < 0.5).mean()),  # the best candidate, accepted or not
        "within_1": float((err < 1.0).mean()),
        "ok_within_1": float((ok & (err < 1.0)).mean()),
        "accepted_within_1": float((err[ok] < 1.0).mean()) if ok.any() else 0.0,
        "median_err": float(np.median(err)),
    }


@pytest.fixture(scope="module")
def results():
    out = {}
    for degraded in (False, True):
        rows_all = []
        for i, name in enumerate(SCENES):
            rows = run_scene(name, 100 + i, degraded)
            out[(name, degraded)] = summarise(rows)
            rows_all += rows
        out[("all", degraded)] = summarise(rows_all)
    for (name, degraded), s in out.items():
        print(f"\nmiddlebury {'degraded' if degraded else 'clean':8s} {name:10s} "
              + " ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in s.items()))
    return out


def test_clean_pairs_within_half_px(results):
    s = results[("all", False)]
    assert s["n"] >= 250
    assert s["ok_within_0.5"] >= 0.90, s
    for name in SCENES:
        assert results[(name, False)]["ok_within_0.5"] >= 0.80, (name, results[(name, False)])


def test_degraded_ultrawide_like_target(results):
    s = results[("all", True)]
    # Measured (seeds 100-103): accepted and < 0.5 px 0.64, any < 0.5 px 0.67, < 1 px 0.88, accepted 0.95,
    # of the accepted 0.90 within 1 px. Sub-pixel accuracy is lost mostly to the 3-5x downscaling itself
    # (without noise and JPEG 0.75 within 0.5 px; downscaled 2-3x 0.85); JPEG q90 costs ~7 points more.
    assert s["ok_within_0.5"] >= 0.55, s
    assert s["within_1"] >= 0.83, s
    assert s["accepted_within_1"] >= 0.85, s  # what is accepted is mostly right


@pytest.mark.parametrize("pair", [("Adirondack", "Motorcycle"), ("Teddy", "Piano"), ("Motorcycle", "Teddy")])
def test_template_from_another_scene_is_rejected(pair):
    """Real photographs of different scenes (the 'two photos of different scenes' input).

    A single box can still find a chance look-alike (measured 4-9 % of boxes over these pairs), so the
    pipeline should judge a pair by its share of accepted matches, not by one.
    """
    a = load_middlebury(DATA / pair[0])
    b = load_middlebury(DATA / pair[1])
    rng = np.random.default_rng(7)
    rows = [match_box(a.im0, b.im1, box, (1.0, 0.0), 0.0, 70.0, band_px=BAND_PX)
            for box, _ in pick_templates(a, 80, rng)]
    rejected = np.mean([not r.ok for r in rows])
    assert rejected >= 0.85, rejected
