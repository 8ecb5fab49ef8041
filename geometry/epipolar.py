"""Two-view epipolar geometry on ideal (undistorted) pixels.

The fundamental matrix follows Hartley & Zisserman, *Multiple View Geometry*, 2nd ed.,
sec. 9.2 (eq. 9.2 with calibrated cameras): ``F = K_b^-T [t]_x R K_a^-1`` where
``R, t`` map camera-a coordinates into camera b.
"""

from __future__ import annotations

import numpy as np

from geometry.camera import Camera

# A line whose normal (a, b) is this short passes through the epipole; guard the divide.
_MIN_LINE_NORM = 1e-12


def _skew(v: np.ndarray) -> np.ndarray:
    """``[v]_x`` such that ``[v]_x @ w == cross(v, w)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def fundamental_matrix(cam_a: Camera, cam_b: Camera) -> np.ndarray:
    """(3, 3) fundamental matrix with ``x_b^T F x_a = 0`` for ideal pixels.

    ``x_a, x_b`` are homogeneous ideal pixels ``[u, v, 1]`` of the same world point
    in camera a and camera b. ``F`` is scaled to unit Frobenius norm.
    """
    R_rel = cam_b.R @ cam_a.R.T  # x_b = R_rel x_a + t_rel
    t_rel = cam_b.t - R_rel @ cam_a.t
    E = _skew(t_rel) @ R_rel  # essential matrix
    F = cam_b.K_inv.T @ E @ cam_a.K_inv
    norm = np.linalg.norm(F)
    return F / norm if norm > 0 else F


def epipolar_distances(F: np.ndarray, ideal_a: np.ndarray, ideal_b: np.ndarray) -> np.ndarray:
    """(N, M) symmetric point-to-epipolar-line distance in pixels.

    Entry ``[n, m]`` is the mean of (i) the distance of ``ideal_b[m]`` to the line
    ``F x_a[n]`` in image b and (ii) the distance of ``ideal_a[n]`` to the line
    ``F^T x_b[m]`` in image a. Zero for a perfectly consistent pair.

    Parameters
    ----------
    F : (3, 3) fundamental matrix, ``x_b^T F x_a = 0``.
    ideal_a : (N, 2) ideal pixels in image a.
    ideal_b : (M, 2) ideal pixels in image b.

    Notes
    -----
    Either side may be empty: the result is then ``(N, 0)`` or ``(0, M)``.
    """
    a = np.asarray(ideal_a, dtype=np.float64)
    b = np.asarray(ideal_b, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or b.ndim != 2 or b.shape[1] != 2:
        raise ValueError(f"ideal_a and ideal_b must have shape (N, 2), got {a.shape} and {b.shape}")
    F = np.asarray(F, dtype=np.float64)
    # Lines in b from points of a: l_b[n] = F x_a[n]; lines in a: l_a[m] = F^T x_b[m].
    l_b = a @ F[:, :2].T + F[:, 2]  # (N, 3)
    l_a = b @ F[:2, :] + F[2, :]  # (M, 3)
    # algebraic[n, m] = x_b[m]^T F x_a[n]
    algebraic = np.abs(l_b[:, :2] @ b.T + l_b[:, 2:3])
    norm_b = np.maximum(np.hypot(l_b[:, 0], l_b[:, 1]), _MIN_LINE_NORM)
    norm_a = np.maximum(np.hypot(l_a[:, 0], l_a[:, 1]), _MIN_LINE_NORM)
    return 0.5 * algebraic * (1.0 / norm_b[:, None] + 1.0 / norm_a[None, :])


def paired_epipolar_distances(F: np.ndarray, ideal_a: np.ndarray, ideal_b: np.ndarray) -> np.ndarray:
    """(N,) symmetric epipolar distance (px) of each pair ``(ideal_a[n], ideal_b[n])``: the
    diagonal of :func:`epipolar_distances`, without the (N, M) matrix."""
    a = np.asarray(ideal_a, dtype=np.float64)
    b = np.asarray(ideal_b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"ideal_a and ideal_b must both have shape (N, 2), got {a.shape} and {b.shape}")
    F = np.asarray(F, dtype=np.float64)
    l_b = a @ F[:, :2].T + F[:, 2]  # (N, 3) lines in b
    l_a = b @ F[:2, :] + F[2, :]  # (N, 3) lines in a
    e = (b[:, 0] * l_b[:, 0] + b[:, 1] * l_b[:, 1]) + l_b[:, 2]  # x_b' F x_a
    return (
        0.5
        * np.abs(e)
        * (
            1.0 / np.maximum(np.hypot(l_b[:, 0], l_b[:, 1]), 1e-300)
            + 1.0 / np.maximum(np.hypot(l_a[:, 0], l_a[:, 1]), 1e-300)
        )
    )
