"""Batched multi-view triangulation and its first-order covariance.

Method: the linear (DLT) triangulation of Hartley & Zisserman, *Multiple View
Geometry*, 2nd ed., sec. 12.2, in its inhomogeneous form for all points at once (see
``_dlt`` for why not the SVD), then a few damped Gauss–Newton steps on the reprojection error (the maximum-likelihood
estimate under Gaussian pixel noise, H&Z sec. 12.1 and appendix A6). The covariance is
the first-order propagation of pixel noise through that estimate (H&Z sec. 5.2.3):
``Cov(X) = (J^T J)^-1 sigma^2``.

All inputs are ideal (undistorted) pixels and ``(V, 3, 4)`` projection matrices
``K [R | t]`` (``Camera.projection``).
"""

from __future__ import annotations

import math

import numpy as np

from geometry.errors import InputError

_MAX_DAMPING = 1e12
_EYE3 = np.eye(3)
# Stop once every proposed step is below this, relative to the largest coordinate
# (0.3 mm at 30 m). Gauss-Newton converges about quadratically here (small residuals),
# so the error left after such a step is orders of magnitude smaller still; running
# on would cost a full iteration per frame for nothing the tracker can use.
_STEP_TOL = 1e-5
_MIN_REL_DET = 1e-14  # information matrices this close to singular give NaN covariance
_NO_JACOBIAN = np.zeros((0, 0, 2, 3))  # what _reprojection returns where the Jacobian is not wanted
_NO_JACOBIAN.setflags(write=False)


def _check(projections: np.ndarray, points: np.ndarray, last: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    P = np.asarray(projections, dtype=np.float64)
    x = np.asarray(points, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (3, 4):
        raise ValueError(f"projections must have shape (V, 3, 4), got {P.shape}")
    if last == 2 and (x.ndim != 3 or x.shape[1:] != (P.shape[0], 2)):
        raise ValueError(f"{name} must have shape (N, {P.shape[0]}, 2), got {x.shape}")
    if last == 3 and (x.ndim != 2 or x.shape[1] != 3):
        raise ValueError(f"{name} must have shape (N, 3), got {x.shape}")
    return P, x


def _valid_mask(valid: np.ndarray | None, shape: tuple[int, int], default: np.ndarray) -> np.ndarray:
    if valid is None:
        return default
    mask = np.asarray(valid, dtype=bool)
    if mask.shape != shape:
        raise ValueError(f"valid must have shape {shape}, got {mask.shape}")
    return mask & default


def _adjugate3(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Adjugate (N, 3, 3) and determinant (N,) of a batch of 3x3 matrices (closed form).

    ``inv(H) = adj(H) / det(H)``; unlike LAPACK this never raises: a singular row
    just has ``det == 0``.
    """
    a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 0, 2]
    d, e, f = H[:, 1, 0], H[:, 1, 1], H[:, 1, 2]
    g, h, i = H[:, 2, 0], H[:, 2, 1], H[:, 2, 2]
    adj = np.empty_like(H)
    adj[:, 0, 0] = e * i - f * h
    adj[:, 0, 1] = c * h - b * i
    adj[:, 0, 2] = b * f - c * e
    adj[:, 1, 0] = f * g - d * i
    adj[:, 1, 1] = a * i - c * g
    adj[:, 1, 2] = c * d - a * f
    adj[:, 2, 0] = d * h - e * g
    adj[:, 2, 1] = b * g - a * h
    adj[:, 2, 2] = a * e - b * d
    det = a * adj[:, 0, 0] + b * adj[:, 1, 0] + c * adj[:, 2, 0]
    return adj, det


def _solve3(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Solve ``H x = g`` for (N, 3, 3) H and (N, 3) g; singular rows give inf/NaN."""
    try:
        return np.linalg.solve(H, g[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        # LAPACK refuses the whole batch for one exactly singular matrix; go row-wise exact.
        adj, det = _adjugate3(H)
        with np.errstate(divide="ignore", invalid="ignore"):
            return (adj @ g[:, :, None])[:, :, 0] / det[:, None]


def _reprojection(P: np.ndarray, X: np.ndarray, *, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (N, V, 2), their Jacobian (N, V, 2, 3) w.r.t. X (an empty array with
    ``jacobian=False``), and depth (N, V)."""
    V = P.shape[0]
    M = P[:, :, :3]  # (V, 3, 3)
    p = (X @ M.reshape(3 * V, 3).T + P[:, :, 3].reshape(-1)).reshape(-1, V, 3)
    w = p[..., 2:3]
    uv = p[..., :2] / w
    if not jacobian:
        return uv, _NO_JACOBIAN, w[..., 0]
    # d(p_i / w)/dX = (M_i - (p_i / w) M_3) / w
    J = (M[:, :2, :] - uv[..., None] * M[:, 2:3, :]) / w[..., None]
    return uv, J, w[..., 0]


def _dlt(P: np.ndarray, x: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Linear triangulation (H&Z 12.2), inhomogeneous form ``X_4 = 1``.

    Each valid view contributes the rows ``u P_3 - P_1`` and ``v P_3 - P_2`` of
    ``A [X; 1] = 0``; rows are scaled to unit norm and missing views zeroed. The
    least-squares solution comes from the 3x3 normal equations rather than an SVD
    of A: a batched SVD costs milliseconds for 1000 points, and the one case the
    homogeneous form handles better, a point at infinity, is no drone.
    """
    N, V = x.shape[:2]
    A = x[..., :, None] * P[None, :, 2:3, :] - P[None, :, :2, :]  # (N, V, 2, 4)
    norm = np.sqrt(np.sum(A * A, axis=-1, keepdims=True))
    A = np.where(W[:, :, None, None], A / np.maximum(norm, 1e-300), 0.0).reshape(N, 2 * V, 4)
    A3t = np.swapaxes(A[:, :, :3], 1, 2)  # (N, 3, 2V)
    return _solve3(A3t @ A[:, :, :3], -(A3t @ A[:, :, 3:4])[:, :, 0])


def _evaluate(
    P: np.ndarray, x: np.ndarray, W: np.ndarray, X: np.ndarray, *, jacobian: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (N, 2V), Jacobian (N, 2V, 3) (both zero at invalid views) and cost (N,);
    ``jacobian=False``: the residuals' Jacobian is not needed (returned as an empty array)."""
    uv, J, w = _reprojection(P, X, jacobian=jacobian)
    N = X.shape[0]
    r = np.where(W[..., None], uv - x, 0.0).reshape(N, -1)
    J = np.where(W[..., None, None], J, 0.0).reshape(N, -1, 3) if jacobian else J
    cost = np.einsum("ij,ij->i", r, r)
    # A point behind (or in the plane of) a camera that saw it is never an improvement;
    # a NaN cost needs nothing: NaN < c is False, so such a step is rejected anyway.
    cost[np.any(np.where(W, w, 1.0) <= 0.0, axis=1)] = np.inf
    return r, J, cost


def _refine(P: np.ndarray, x: np.ndarray, W: np.ndarray, X: np.ndarray, iters: int) -> np.ndarray:
    """Damped Gauss–Newton (Levenberg–Marquardt, H&Z A6.2) on the squared reprojection error.

    A step is kept only where it lowers the cost, so the error never increases; the
    damping grows on rejection and shrinks on acceptance. Stops early once every
    accepted step is below ``_STEP_TOL`` relative to the largest coordinate.
    """
    r, J, cost = _evaluate(P, x, W, X)
    lam = np.full(X.shape[0], 1e-9)
    for it in range(iters):
        Jt = np.swapaxes(J, 1, 2)
        JtJ = Jt @ J
        scale = JtJ.trace(axis1=1, axis2=2) * (1.0 / 3.0)
        delta = _solve3(JtJ + (lam * scale)[:, None, None] * _EYE3, -(Jt @ r[:, :, None])[:, :, 0])
        X_new = X + delta
        last = it == iters - 1
        if last:  # the final step: only the points are needed
            r_new, J_new, cost_new = _evaluate(P, x, W, X_new, jacobian=False)
        else:
            r_new, J_new, cost_new = _evaluate(P, x, W, X_new)
        better = cost_new < cost
        if better.all():  # the usual step: every row improves (the selections below would keep all)
            X, r, J, cost, lam = X_new, r_new, J_new, cost_new, lam * 0.1
        else:
            X = np.where(better[:, None], X_new, X)
            if last:
                break
            r = np.where(better[:, None], r_new, r)
            J = np.where(better[:, None, None], J_new, J)
            cost = np.where(better, cost_new, cost)
            lam = np.where(better, lam * 0.1, np.minimum(lam * 10.0, _MAX_DAMPING))
        # Converged when every proposed step (accepted or not) is negligible.
        if last or np.max(np.abs(delta), initial=0.0, where=np.isfinite(delta)) <= _STEP_TOL * (
            1.0 + np.max(np.abs(X))
        ):
            break
    return X


def triangulate(
    projections: np.ndarray,
    ideal_px: np.ndarray,
    *,
    valid: np.ndarray | None = None,
    refine_iters: int = 5,
) -> np.ndarray:
    """Triangulate N points seen in up to V views.

    Parameters
    ----------
    projections : (V, 3, 4) projection matrices ``K [R | t]`` (world to ideal pixels).
    ideal_px : (N, V, 2) ideal pixels of point n in view v.
    valid : (N, V) bool, optional
        Which observations to use. Default: every observation with finite pixels.
        Non-finite pixels are always ignored.
    refine_iters : int
        Damped Gauss–Newton iterations on the reprojection error after the DLT
        (0 gives the plain DLT).

    Returns
    -------
    (N, 3) world points (m). Rows with fewer than two valid views are NaN.
    """
    P, x = _check(projections, ideal_px, 2, "ideal_px")
    N, V = x.shape[:2]
    finite = np.all(np.isfinite(x), axis=-1)
    W = _valid_mask(valid, (N, V), finite)
    ok = W.sum(axis=1) >= 2
    if not ok.any():
        return np.full((N, 3), np.nan)
    every = bool(ok.all())
    if not every:
        x, W = x[ok], W[ok]
    x = np.where(W[..., None], x, 0.0)  # NaN * 0 is NaN: replace, do not multiply
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        X = _triangulate_rows(P, x, W, refine_iters)
    if every:  # the usual call: every row has two views
        return np.ascontiguousarray(X)
    out = np.full((N, 3), np.nan)
    out[ok] = X
    return out


def _triangulate_rows(P: np.ndarray, x: np.ndarray, W: np.ndarray, refine_iters: int) -> np.ndarray:
    """DLT then refinement for rows that all have at least two valid views."""
    X = _dlt(P, x, W)
    if refine_iters > 0:
        good = np.all(np.isfinite(X), axis=1)
        if np.all(good):
            X = _refine(P, x, W, X, refine_iters)
        elif np.any(good):
            X[good] = _refine(P, x[good], W[good], X[good], refine_iters)
    return X


def triangulation_covariance(
    projections: np.ndarray,
    points: np.ndarray,
    *,
    pixel_sigma_px: float | np.ndarray,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """First-order covariance (N, 3, 3) of triangulated points, in m^2.

    ``Cov = (J^T Σ^-1 J)^-1`` with ``J`` the stacked (2V, 3) Jacobian of the ideal
    pixels of the valid views at the point; for one ``sigma`` this is
    ``(J^T J)^-1 sigma^2``.

    Parameters
    ----------
    projections : (V, 3, 4) projection matrices.
    points : (N, 3) world points (m), e.g. from :func:`triangulate`.
    pixel_sigma_px : float, (V,) or (N, V)
        Standard deviation of each pixel coordinate (px), isotropic.
    valid : (N, V) bool, optional
        Views that observed each point; default all views.

    Returns
    -------
    (N, 3, 3) symmetric matrices. Rows with fewer than two valid views, or a
    singular information matrix, are NaN.
    """
    P, X = _check(projections, points, 3, "points")
    N, V = X.shape[0], P.shape[0]
    W = None if valid is None else _valid_mask(valid, (N, V), np.ones((N, V), dtype=bool))
    if np.ndim(pixel_sigma_px) == 0:  # one sigma for every view (the usual call): no (N, V) broadcast
        sigma = float(pixel_sigma_px)
        if not (math.isfinite(sigma) and sigma > 0):
            raise InputError(f"pixel_sigma_px must be positive and finite, got {pixel_sigma_px!r}")
        scale: float | np.ndarray = sigma
    else:
        sigmas = np.broadcast_to(np.asarray(pixel_sigma_px, dtype=np.float64), (N, V))
        if np.any(~np.isfinite(sigmas) | (sigmas <= 0)):
            raise InputError(f"pixel_sigma_px must be positive and finite, got {pixel_sigma_px!r}")
        scale = sigmas[..., None, None]
    if N == 0:
        return np.full((N, 3, 3), np.nan)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        _, J, _ = _reprojection(P, X)
        Jw = J / scale
        if W is not None:
            Jw = np.where(W[..., None, None], Jw, 0.0)
        Jw = Jw.reshape(N, 2 * V, 3)
        info = np.swapaxes(Jw, 1, 2) @ Jw  # J^T Sigma^-1 J
        adj, det = _adjugate3(info)
        # det relative to the product of the diagonal: a scale-free singularity test
        diag = info[:, 0, 0] * info[:, 1, 1] * info[:, 2, 2]
        ok = np.isfinite(det) & (det > _MIN_REL_DET * diag) & (diag > 0)
    if W is not None:
        ok &= W.sum(axis=1) >= 2
    elif V < 2:
        ok[:] = False
    if ok.all():  # the usual call: every information matrix invertible
        cov = adj / det[:, None, None]
        return 0.5 * (cov + np.swapaxes(cov, 1, 2))
    out = np.full((N, 3, 3), np.nan)
    cov = adj[ok] / det[ok, None, None]
    out[ok] = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return out


def stereo_depth(
    focal_px: float | np.ndarray, baseline_m: float | np.ndarray, disparity_px: float | np.ndarray
) -> float | np.ndarray:
    """Depth ``Z = f B / d`` (m) of a rectified stereo pair.

    Raises
    ------
    InputError
        Any disparity that is not a positive finite number (zero disparity is a
        point at infinity; negative means behind or mismatched).
    """
    d = np.asarray(disparity_px, dtype=np.float64)
    if np.any(~np.isfinite(d) | (d <= 0)):
        raise InputError(f"disparity_px must be > 0, got {disparity_px!r}")
    Z = np.asarray(focal_px, dtype=np.float64) * np.asarray(baseline_m, dtype=np.float64) / d
    return float(Z) if Z.ndim == 0 else Z
