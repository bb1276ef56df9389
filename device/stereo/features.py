"""Point correspondences between two photos of the same scene, for estimating how the camera modules sit.

Both photos are expected at (roughly) one pixel focal, so scale invariance is not what makes the matches
work; distinctive local texture is. SIFT (in OpenCV's main module since 4.4) localises keypoints to a
fraction of a pixel, which is what a rotation estimate good to a few hundredths of a degree needs; AKAZE
(where the build has it: OpenCV 5 moved it to contrib) and ORB are fallbacks, coarser by far.

Two filters keep the matches honest before any geometry: Lowe's ratio test (the best descriptor match
must be clearly better than the second best, which removes repeated texture such as leaves, bricks or a
chessboard) and a mutual check (the match must also be the best one in the other direction).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

DETECTORS = ("sift", "akaze", "orb")


@dataclass(frozen=True)
class Matches:
    """Matched keypoint positions, px in the two images; row i of pts_a matches row i of pts_b."""

    pts_a: np.ndarray  # (N, 2) float64
    pts_b: np.ndarray
    n_keypoints_a: int
    n_keypoints_b: int
    detector: str

    def __len__(self) -> int:
        return len(self.pts_a)


def to_gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        gray = img
    elif img.shape[2] == 4:
        gray = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    else:
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if gray.dtype != np.uint8:
        gray = cv2.normalize(gray, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return gray


def make_detector(name: str = "sift", max_features: int = 4000):
    """An OpenCV feature detector/descriptor and the norm its descriptors are compared with."""
    if name not in DETECTORS:
        raise ValueError(f"unknown detector '{name}' (known: {', '.join(DETECTORS)})")
    if name == "sift" and hasattr(cv2, "SIFT_create"):
        return cv2.SIFT_create(nfeatures=max_features), cv2.NORM_L2, "sift"
    if name in ("sift", "akaze") and hasattr(cv2, "AKAZE_create"):  # OpenCV 5 moved AKAZE to contrib
        # AKAZE has no feature cap; its threshold is lowered a little so plain scenes still give points.
        return cv2.AKAZE_create(threshold=5e-4), cv2.NORM_HAMMING, "akaze"
    return cv2.ORB_create(nfeatures=max_features, fastThreshold=10), cv2.NORM_HAMMING, "orb"


def detect(gray: np.ndarray, detector: str = "sift", max_features: int = 4000,
           mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None, str]:
    """Keypoint positions (N, 2) and descriptors of one grey image."""
    det, _, used = make_detector(detector, max_features)
    kps, desc = det.detectAndCompute(gray, mask)
    if used == "akaze" and len(kps) > max_features:
        order = np.argsort([-k.response for k in kps])[:max_features]
        kps, desc = [kps[i] for i in order], desc[order]
    pts = np.array([k.pt for k in kps], dtype=np.float64).reshape(-1, 2)
    return pts, desc, used


def mutual_ratio_matches(desc_a: np.ndarray, desc_b: np.ndarray, norm: int,
                         ratio: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of matches that pass the ratio test a->b and are mutual nearest neighbours."""
    if desc_a is None or desc_b is None or len(desc_a) < 2 or len(desc_b) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    if norm == cv2.NORM_L2:
        return _l2_mutual_ratio(desc_a, desc_b, ratio)
    bf = cv2.BFMatcher(norm)
    ab = bf.knnMatch(desc_a, desc_b, k=2)
    ba = bf.match(desc_b, desc_a)
    best_ba = np.full(len(desc_b), -1)
    for m in ba:
        best_ba[m.queryIdx] = m.trainIdx
    ia, ib = [], []
    for pair in ab:
        if len(pair) < 2:
            continue
        m, n = pair
        if m.distance < ratio * n.distance and best_ba[m.trainIdx] == m.queryIdx:
            ia.append(m.queryIdx)
            ib.append(m.trainIdx)
    return np.array(ia, int), np.array(ib, int)


def _l2_mutual_ratio(desc_a: np.ndarray, desc_b: np.ndarray, ratio: float,
                     rows: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """Ratio test and mutual check from one pass over the distance matrix (a BLAS product per row block),
    instead of two brute-force matcher runs."""
    a_all = np.asarray(desc_a, np.float32)
    b = np.asarray(desc_b, np.float32)
    nb = np.einsum("ij,ij->i", b, b)
    n_a = len(a_all)
    best1 = np.empty(n_a, np.float32)
    best2 = np.empty(n_a, np.float32)
    idx1 = np.empty(n_a, np.int64)
    col_best = np.full(len(b), np.inf, np.float32)
    col_idx = np.full(len(b), -1, np.int64)
    for start in range(0, n_a, rows):
        a = a_all[start:start + rows]
        d2 = np.einsum("ij,ij->i", a, a)[:, None] + nb[None, :] - 2.0 * (a @ b.T)
        r = np.arange(len(a))
        i1 = np.argmin(d2, axis=1)
        v1 = d2[r, i1]
        cm = np.argmin(d2, axis=0)
        cv = d2[cm, np.arange(len(b))]
        better = cv < col_best
        col_best[better], col_idx[better] = cv[better], cm[better] + start
        d2[r, i1] = np.inf
        best1[start:start + len(a)], best2[start:start + len(a)] = v1, d2.min(axis=1)
        idx1[start:start + len(a)] = i1
    d1, d2nd = np.sqrt(np.maximum(best1, 0)), np.sqrt(np.maximum(best2, 0))
    ia = np.arange(n_a)
    keep = (d1 < ratio * d2nd) & (col_idx[idx1] == ia)
    return ia[keep], idx1[keep]


def match_images(img_a: np.ndarray, img_b: np.ndarray, detector: str = "sift", max_features: int = 4000,
                 ratio: float = 0.8, mask_a: np.ndarray | None = None,
                 mask_b: np.ndarray | None = None) -> Matches:
    """Detect, describe and match two images (ratio test + mutual check)."""
    pts_a, desc_a, used = detect(to_gray(img_a), detector, max_features, mask_a)
    pts_b, desc_b, _ = detect(to_gray(img_b), used, max_features, mask_b)
    _, norm, _ = make_detector(used, max_features)
    ia, ib = mutual_ratio_matches(desc_a, desc_b, norm, ratio)
    return Matches(pts_a[ia], pts_b[ib], len(pts_a), len(pts_b), used)
