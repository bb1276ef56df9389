"""Small least-squares tools for the rotation fits: SO(3) exponentials, Levenberg-Marquardt over a rotation
and extra parameters, and the parameter covariance."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def exp_batch(w: np.ndarray) -> np.ndarray:
    """Rodrigues for a batch of rotation vectors (H, 3) -> (H, 3, 3)."""
    w = np.atleast_2d(w)
    th = np.linalg.norm(w, axis=1)
    safe = np.where(th < 1e-12, 1.0, th)
    k = w / safe[:, None]
    kx = np.zeros((len(w), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], (1 - np.cos(th))[:, None, None]
    return np.eye(3)[None] + s * kx + c * (kx @ kx)


def so3_exp(w: np.ndarray) -> np.ndarray:
    return exp_batch(np.asarray(w, float).reshape(1, 3))[0]


def levenberg_marquardt(residual, rot0: np.ndarray, basis: np.ndarray, extra0: Sequence[float] = (), iters: int = 30,
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt over rotations exp(basis @ a) @ rot0 and extra parameters (offset, distortion).

    residual(rot, extra) -> residual vector (px). Returns R, extra, residuals, Jacobian (px/rad, px/unit).
    """
    n_rot, h = basis.shape[1], 1e-6
    rot, extra, lam = rot0, np.asarray(extra0, float).copy(), 1e-3

    def jacobian(rot: np.ndarray, extra: np.ndarray) -> np.ndarray:
        cols = [(residual(so3_exp(h * basis[:, j]) @ rot, extra) - residual(so3_exp(-h * basis[:, j]) @ rot, extra))
                / (2 * h) for j in range(n_rot)]
        for j in range(len(extra)):
            e = np.zeros(len(extra))
            e[j] = h
            cols.append((residual(rot, extra + e) - residual(rot, extra - e)) / (2 * h))
        return np.column_stack(cols)

    r = residual(rot, extra)
    cost = float(r @ r)
    for _ in range(iters):
        jac = jacobian(rot, extra)
        a, g = jac.T @ jac, jac.T @ r
        improved = False
        for _ in range(10):
            step = -np.linalg.solve(a + lam * np.diag(np.diag(a) + 1e-12), g)
            cand_rot, cand_extra = so3_exp(basis @ step[:n_rot]) @ rot, extra + step[n_rot:]
            rc = residual(cand_rot, cand_extra)
            cc = float(rc @ rc)
            if cc <= cost:
                rot, extra, r, cost, lam, improved = cand_rot, cand_extra, rc, cc, max(lam / 3, 1e-9), True
                break
            lam *= 4
        if not improved or np.linalg.norm(step) < 1e-11:
            break
    return rot, extra, r, jacobian(rot, extra)


def covariance(jac: np.ndarray, res: np.ndarray) -> np.ndarray:
    dof = max(1, len(res) - jac.shape[1])
    return float(res @ res) / dof * np.linalg.pinv(jac.T @ jac)


def sigma_deg(cov: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """1-sigma of the rotation about x, y, z from the rotation block of a parameter covariance."""
    k = basis.shape[1]
    cov3 = basis @ cov[:k, :k] @ basis.T
    return np.degrees(np.sqrt(np.maximum(np.diag(cov3), 0.0)))
