"""Kalman filter steps as pure functions, batched over tracks.

Shapes: states ``x (N, n)``, covariances ``P (N, n, n)``, measurements ``z (N, m)``,
measurement Jacobians ``H (N, m, n)``, measurement noise ``R (m, m)`` or ``(N, m, m)``.
The update uses the Joseph form ``P = (I - KH) P (I - KH)' + K R K'`` so the covariance
stays symmetric positive definite under round-off (the short form ``(I - KH) P`` does not).
"""

from __future__ import annotations

import numpy as np


def symmetrize(P: np.ndarray) -> np.ndarray:
    """Return ``(P + P') / 2`` over the last two axes."""
    return 0.5 * (P + P.swapaxes(-1, -2))


def predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predict a batch: ``x = F x``, ``P = F P F' + Q``."""
    FT = np.ascontiguousarray(F.T)  # batched matmul is much slower on a transposed view
    return x @ FT, symmetrize(F @ P @ FT + Q)


def innovation_covariance(P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``S = H P H' + R``, shape (N, m, m)."""
    return symmetrize(H @ P @ np.swapaxes(H, -1, -2) + R)


def update(
    x: np.ndarray,
    P: np.ndarray,
    innovation: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear(ised) update of a batch given the innovation ``y = z - h(x)``.

    Returns the posterior states, Joseph-form covariances and the normalised innovation
    squared ``NIS = y' S⁻¹ y`` per track (shape (N,)). A measurement row of ``H`` that is
    all zero with a zero innovation carries no information and changes nothing (its block
    of ``S`` decouples): batches may mix tracks seen by different subsets of cameras.
    """
    Ht = np.swapaxes(H, -1, -2)
    PHt = P @ Ht
    S = symmetrize(H @ PHt + R)
    S_inv = symmetrize(np.linalg.inv(S))  # m ≤ 2 × cameras: tiny SPD blocks
    K = PHt @ S_inv  # K = P H' S⁻¹
    x_new = x + (K @ innovation[..., None])[..., 0]
    I_KH = np.eye(x.shape[-1]) - K @ H
    P_new = I_KH @ P @ np.swapaxes(I_KH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
    nis = np.sum(innovation * (S_inv @ innovation[..., None])[..., 0], axis=-1)
    return x_new, symmetrize(P_new), nis


def position_update(
    x: np.ndarray,
    P: np.ndarray,
    innovation: np.ndarray,
    J: np.ndarray,
    R: np.ndarray,
    noise_var: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`update` for a measurement of position alone, ``H = [J 0]`` with ``J (N, m, 3)``.

    Same posterior as ``update(x, P, innovation, [J 0], R)`` (Joseph form included), with
    the products taken over the position block only and the tiny SPD innovation
    covariances inverted in closed form: the per-frame cost of a tracker's update.
    ``noise_var``: the caller's ``R`` is ``noise_var · I`` (saves a product).
    """
    # Transposes are made contiguous once: numpy's batched matmul is several times slower
    # on a transposed view than on a contiguous operand.
    Jt = np.ascontiguousarray(J.swapaxes(-1, -2))
    HP = J @ P[..., :3, :]  # H P (N, m, n)
    S_inv = spd_inverse(HP[..., :3] @ Jt + R)  # S = H P H' + R
    KT = S_inv @ HP  # K' (N, m, n), with K = P H' S⁻¹
    K = np.ascontiguousarray(KT.swapaxes(-1, -2))
    w = S_inv @ innovation[..., None]  # S⁻¹ y (N, m, 1): K y = (H P)' S⁻¹ y, NIS = y' S⁻¹ y
    x_new = x + (w.swapaxes(-1, -2) @ HP)[..., 0, :]
    AP = P - K @ HP  # (I - KH) P
    KRK = (K @ KT) * noise_var if noise_var is not None else K @ (R @ KT)
    P_new = AP - (AP[..., :, :3] @ Jt) @ KT + KRK  # (I - KH) P (I - KH)' + K R K'
    nis = (innovation * w[..., 0]).sum(axis=-1)
    return x_new, symmetrize(P_new), nis


def spd_inverse(S: np.ndarray) -> np.ndarray:
    """Inverses of symmetric positive definite matrices ``S (N, m, m)``.

    2×2 (one camera's pixel) in closed form, which is as accurate as LU there and several
    times faster over a batch of tiny matrices; larger sizes go to ``np.linalg.inv`` (a
    block formula for 4×4 loses digits when two views' errors are nearly collinear, as for a
    far track's range uncertainty).
    """
    if S.shape[-1] == 2:
        return _inverse_2x2(S)
    if S.ndim == 3 and S.shape[0] >= _SWEEP_MIN_BATCH:
        return _sweep_inverse(S)
    return np.linalg.inv(S)  # symmetric to round-off; the Joseph update tolerates that in its gain


_SWEEP_MIN_BATCH = 64  # matrices; smaller batches go to LAPACK


def _sweep_inverse(S: np.ndarray) -> np.ndarray:
    """Inverses of SPD ``S (N, m, m)`` by Gauss–Jordan elimination without pivoting (stable for
    SPD matrices), each entry of every matrix a contiguous (N,) row: one vector operation per
    step instead of a LAPACK call per matrix."""
    A = np.ascontiguousarray(S.transpose(1, 2, 0))  # (m, m, N)
    m = A.shape[0]
    for k in range(m):
        inv_pivot = 1.0 / A[k, k]
        A[k] *= inv_pivot
        col = A[:, k].copy()  # (m, N)
        col[k] = 0.0
        A[:, k] = 0.0
        A[k, k] = inv_pivot
        A -= col[:, None, :] * A[k][None, :, :]
    return np.ascontiguousarray(A.transpose(2, 0, 1))


def _inverse_2x2(S: np.ndarray) -> np.ndarray:
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    out = np.empty_like(S)
    out[..., 0, 0], out[..., 1, 1] = d / det, a / det
    out[..., 0, 1], out[..., 1, 0] = -b / det, -c / det
    return out


def iterated_update(
    x: np.ndarray,
    P: np.ndarray,
    z: np.ndarray,
    measure,
    R: np.ndarray,
    *,
    valid: np.ndarray | None = None,
    first: tuple[np.ndarray, np.ndarray] | None = None,
    iterations: int = 2,
    relin_tol: float = 5.0,
    isotropic_noise: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Iterated extended Kalman update (Bell & Cathey 1993) for a measurement of position.

    Parameters
    ----------
    x, P : (N, n), (N, n, n) predicted states and covariances; position is ``x[:, :3]``.
    z : (N, m) measurements; entries where ``valid`` is False are ignored.
    measure : ``measure(positions (K, 3), rows (K,)) -> (h (K, m), J (K, m, 3))``, the
        predicted measurement of the given track rows and its Jacobian w.r.t. position.
        It should return NaN where the measurement is undefined (a point behind a
        camera); a relinearisation there is skipped (the row keeps its previous iterate).
    R : (m, m) or (N, m, m) measurement noise (block diagonal between invalid and valid entries).
    valid : (N, m) bool, which measurement entries exist (default: all).
    first : optional precomputed ``measure`` at the prediction (saves one evaluation).
    iterations : linearisations (1 = plain EKF). Rows whose step changes the predicted
        measurement by less than ``relin_tol`` are not relinearised again.
    isotropic_noise : the caller's ``R`` is ``σ² I``. Then the step's change of the predicted
        measurement, ``H K y = H P H' S⁻¹ y``, is a contraction of the innovation ``y``, and
        rows with ``|y| <= relin_tol`` are known not to need relinearising without testing.

    Returns
    -------
    (x, P, nis): posterior; NIS of the first linearisation (at the prediction), the
    quantity chi-square gates and consistency checks use.
    """
    rows = np.arange(x.shape[0])
    h0, J0 = first if first is not None else measure(x[:, :3], rows)
    if valid is not None:
        J0 = np.where(valid[..., None], J0, 0.0)
    y0 = _masked(z - h0, valid)
    noise_var = float(R[0, 0]) if isotropic_noise else None
    x_post, P_post, nis = position_update(x, P, y0, J0, R, noise_var)
    if iterations <= 1:
        redo = np.zeros(0, np.int64)
    elif isotropic_noise:
        redo = ((y0 * y0).sum(axis=1) > relin_tol * relin_tol).nonzero()[0]
        if redo.size:
            redo = redo[_relinearise_needed(x[redo, :3], x_post[redo, :3], J0[redo], relin_tol)]
    else:
        redo = _relinearise_needed(x[:, :3], x_post[:, :3], J0, relin_tol).nonzero()[0]
    for _ in range(max(1, iterations) - 1):
        if redo.size == 0:
            break
        x_i = x_post[redo]
        h, J = measure(x_i[:, :3], redo)
        v = None if valid is None else valid[redo]
        if v is not None:
            J = np.where(v[..., None], J, 0.0)
        r_i = _masked(z[redo] - h, v)
        # An iterate where the measurement is undefined (NaN, e.g. behind a camera) keeps
        # the previous one: one bad row must not spoil the batch (np.linalg.inv raises).
        finite = np.all(np.isfinite(r_i), axis=1) & np.all(np.isfinite(J), axis=(1, 2))
        if not np.all(finite):
            redo, x_i, r_i, J = redo[finite], x_i[finite], r_i[finite], J[finite]
            if redo.size == 0:
                break
        # y = z - h(x_i) - H (x_pred - x_i): the Gauss-Newton step written as a KF update.
        y = r_i - (J @ (x[redo, :3] - x_i[:, :3])[..., None])[..., 0]
        x_new, P_new, _ = position_update(x[redo], P[redo], y, J, R[redo] if R.ndim == 3 else R, noise_var)
        moved = _relinearise_needed(x_i[:, :3], x_new[:, :3], J, relin_tol)
        x_post[redo], P_post[redo] = x_new, P_new
        redo = redo[moved]
    return x_post, P_post, nis


def _masked(y: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    return y if valid is None else np.where(valid, y, 0.0)


def _relinearise_needed(before: np.ndarray, after: np.ndarray, J: np.ndarray, tol_px: float) -> np.ndarray:
    """True where the step changes the predicted measurement's Jacobian noticeably.

    The second-order term of a projection over a step δ is about |J δ|²/(2 · scale); we
    use the first-order pixel change ``|J δ|`` against ``tol_px`` as a cheap proxy.
    """
    delta_px = (J @ (after - before)[..., None])[..., 0]
    return np.abs(delta_px).max(axis=1) > tol_px


def timed_iterated_update(
    x: np.ndarray,
    P: np.ndarray,
    z: np.ndarray,
    measure_points,
    R: np.ndarray,
    shift_s: np.ndarray,
    *,
    valid: np.ndarray | None = None,
    iterations: int = 2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Iterated EKF update for pixel measurements taken at their own times.

    Camera ``c`` of a row observed the drone ``shift_s[:, c]`` seconds after the state's
    time, so (constant velocity over the offset) its pixel is ``h_c(x) = π_c(p + δ_c v)``
    and ``H_c = [J_c, δ_c J_c]``, ``J_c`` the projection's Jacobian at the shifted point.
    This is the update of "predict to each observation time, update, predict back" in one
    step, exact for the constant-velocity mean; the process noise over a few milliseconds'
    offset is neglected.

    Parameters
    ----------
    x, P : (N, 6), (N, 6, 6) predicted states ``[p, v]`` and covariances at the state time.
    z : (N, 2C) measured ideal pixels, camera by camera; entries where ``valid`` is False are ignored.
    measure_points : ``f(points (K, C, 3), rows (K,)) -> (h (K, 2C), J (K, 2C, 3))``, each camera's
        pixel of its own point and the Jacobian w.r.t. that point.
    R : (2C, 2C) or (N, 2C, 2C) measurement noise.
    shift_s : (N, C) observation time minus state time (s).
    valid : (N, 2C) bool, which entries exist (default: all).
    iterations : linearisations (1 = plain EKF).

    Returns
    -------
    (x, P, nis): posterior (Joseph form); NIS at the prediction.
    """
    n = x.shape[0]
    shift2 = np.repeat(shift_s, 2, axis=1)[..., None]  # (N, 2C, 1)

    def linearise(states: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        points = states[:, None, :3] + shift_s[rows][..., None] * states[:, None, 3:6]
        h, J = measure_points(points, rows)
        H = np.concatenate([J, J * shift2[rows]], axis=2)
        if valid is not None:
            H = np.where(valid[rows][..., None], H, 0.0)
        return h, H

    rows = np.arange(n)
    h0, H0 = linearise(x, rows)
    y0 = _masked(z - h0, valid)
    x_post, P_post, nis = update(x, P, y0, H0, R)
    for _ in range(max(1, iterations) - 1):
        h, H = linearise(x_post, rows)
        r = _masked(z - h, valid)
        finite = np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(H), axis=(1, 2))
        if not np.any(finite):
            break
        sel = finite.nonzero()[0]
        # y = z - h(x_i) - H (x_pred - x_i): the Gauss-Newton step written as a KF update
        y = r[sel] - (H[sel] @ (x[sel] - x_post[sel])[..., None])[..., 0]
        x_new, P_new, _ = update(x[sel], P[sel], y, H[sel], R[sel] if R.ndim == 3 else R)
        x_post[sel], P_post[sel] = x_new, P_new
    return x_post, P_post, nis


def schmidt_update(
    x: np.ndarray,
    P: np.ndarray,
    innovation: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    ray: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Update of a 2-pixel measurement with the position and velocity along ``ray`` held as
    *consider* parameters (Schmidt–Kalman).

    Shapes: ``x (N, 6)``, ``P (N, 6, 6)``, ``innovation (N, 2)``, ``H (N, 2, 6)``, ``R (N, 2, 2)``,
    ``ray (N, 3)`` unit vectors. The optimal gain ``K = P H' S⁻¹`` loses its components along
    ``ray`` in the position and in the velocity block (``K ← (I - u u') K`` per block): those
    directions are not corrected by this measurement, though their uncertainty still shapes
    the gain of the others. The Joseph form ``(I - KH) P (I - KH)' + K R K'`` is the exact
    covariance for any gain, so ``P`` stays symmetric positive definite and honest. Used for
    bearings from a single camera, which say nothing about the range along its ray.
    """
    PHt = P @ np.swapaxes(H, -1, -2)  # (N, 6, 2)
    S_inv = _inverse_2x2(symmetrize(H @ PHt + R))
    K = PHt @ S_inv
    u = ray[:, :, None]  # (N, 3, 1)
    for block in (slice(0, 3), slice(3, 6)):
        K[:, block] -= u @ (np.swapaxes(u, 1, 2) @ K[:, block])  # (I - u u') K_block
    x_new = x + (K @ innovation[..., None])[..., 0]
    I_KH = np.eye(x.shape[-1]) - K @ H
    P_new = I_KH @ P @ np.swapaxes(I_KH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
    return x_new, symmetrize(P_new)
