"""Point correspondences between two photos of the same scene, for estimating how the camera modules sit.

Both photos are expected at (roughly) one pixel focal, so scale invariance is not what makes the matches
work; distinctive local texture is. SIFT (in OpenCV's main module since 4.4) localises keypoints to a
fraction of a pixel, which is what a rotation estimate good to a few hundredths of a degree needs; AKAZE
and ORB are fallbacks for builds without it.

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
    if name == "sift" and hasattr(cv2, "SIFT_create"):
        return cv2.SIFT_create(nfeatures=max_features), cv2.NORM_L2, "sift"
    if name in ("sift", "akaze"):
        # AKAZE has no feature cap; its threshold is lowered a little so plain scenes still give points.
        return cv2.AKAZE_create(threshold=5e-4), cv2.NORM_HAMMING, "akaze"
    if name == "orb":
        return cv2.ORB_create(nfeatures=max_features, fastThreshold=10), cv2.NORM_HAMMING, "orb"
    raise ValueError(f"unknown detector '{name}' (known: {', '.join(DETECTORS)})")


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


def match_images(img_a: np.ndarray, img_b: np.ndarray, detector: str = "sift", max_features: int = 4000,
                 ratio: float = 0.8, mask_a: np.ndarray | None = None,
                 mask_b: np.ndarray | None = None) -> Matches:
    """Detect, describe and match two images (ratio test + mutual check)."""
    pts_a, desc_a, used = detect(to_gray(img_a), detector, max_features, mask_a)
    pts_b, desc_b, _ = detect(to_gray(img_b), used, max_features, mask_b)
    _, norm, _ = make_detector(used, max_features)
    ia, ib = mutual_ratio_matches(desc_a, desc_b, norm, ratio)
    return Matches(pts_a[ia], pts_b[ib], len(pts_a), len(pts_b), used)
