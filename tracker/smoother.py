"""Rauch–Tung–Striebel fixed-interval smoother for the constant-velocity model, batched.

Given the filtered states of a track — what ``MultiDroneTracker`` reports frame by frame,
coasting frames included (there the filtered state *is* the prediction) — the smoother
runs backwards once and returns ``x_{k|T}``, ``P_{k|T}``: every estimate conditioned on
the whole flight (Rauch, Tung & Striebel 1965; Bar-Shalom, Li & Kirubarajan 2001, §8.6).

Between samples ``k`` and ``k+1`` (times may be irregular, ``dt_k = t_{k+1} - t_k >= 0``)
the model is the tracker's own (``tracker.motion``): ``F_k = cv_transition(dt_k)``,
``Q_k = cv_process_noise(dt_k, σ_k)`` with ``σ_k`` the white-acceleration level the filter
predicted with from sample ``k`` — one level for a fixed-noise filter, or per sample the
adaptive tracker's own (``FrameResult.accel_level_mps2``) — so

    P_{k+1|k} = F_k P_k F_k' + Q_k                    (the filter's prediction)
    C_k       = P_k F_k' P_{k+1|k}⁻¹                  (smoother gain)
    x_{k|T}   = x_k + C_k (x_{k+1|T} - F_k x_k)
    P_{k|T}   = P_k + C_k (P_{k+1|T} - P_{k+1|k}) C_k'

exactly filterpy's ``KalmanFilter.rts_smoother`` (a test checks it to 1e-9). Where the filter
reports its own prediction into a sample (``FrameResult.predicted_states`` and
``predicted_covariances``), ``x_{k+1|k}`` and ``P_{k+1|k}`` are taken as it computed them, every
noise its predictor added included (the line-of-sight noise of a one-camera track, which no
white-acceleration level describes): then the smoother's model is the filter's, step by step.
``F_k`` stays the constant-velocity transition: the filter's prediction is ``F_k x_k`` plus
terms that do not depend on ``x_k`` (its acceleration input). A coasting
sample needs no special case: its ``x_{k+1} = F_k x_k`` and ``P_{k+1} = P_{k+1|k}``, so
the smoother simply carries the later information back across the gap.

Batching. The gains depend only on filtered values, so they are computed for all rows of
all tracks at once; only the two recursions are sequential. Tracks are aligned at their
*last* sample: backward step ``e`` updates the row ``e`` places before each track's end,
for the tracks longer than ``e`` — one vectorised step per row of the longest track.

``P_{k|T}`` stays symmetric positive semi-definite under the recursion whatever the
filtered values (``P_k - C_k P_{k+1|k} C_k'`` is a Schur complement of the joint
covariance of ``x_k`` and ``x_{k+1}``); it is symmetrised after each step against round-off.
"""

from __future__ import annotations

import numpy as np

from geometry.errors import InputError
from tracker.kalman import symmetrize
from tracker.motion import cv_models_batched
from tracker.types import STATE_DIM


def rts_smooth(
    x: np.ndarray,
    P: np.ndarray,
    times_s: np.ndarray,
    *,
    accel_std_mps2: float | np.ndarray,
    input_mps2: np.ndarray | None = None,
    predicted: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Smooth one track.

    Parameters
    ----------
    x : (T, 6) filtered states ``[x, y, z, vx, vy, vz]`` (m, m/s, world), in time order.
    P : (T, 6, 6) their covariances, symmetric positive definite.
    times_s : (T,) non-decreasing sample times, s.
    accel_std_mps2 : the white-noise acceleration std the filter used (m/s², per axis): one
        value, or (T,) the level of each sample's prediction to the next (the last unused).
    input_mps2 : optional (T, 3) known acceleration (m/s², world) held over each sample's step
        to the next, as a filter with an acceleration input predicts: ``x_{k+1|k} = F x_k + G a_k``
        with ``G = [dt²/2 I; dt I]`` (``tracker.motion.acceleration_input``).
    predicted : optional ``(x_pred (T, 6), P_pred (T, 6, 6))``, the filter's own prediction into
        each sample (see :func:`rts_smooth_segments`).

    Returns
    -------
    (x_smoothed (T, 6), P_smoothed (T, 6, 6)); new arrays, inputs untouched.
    """
    x = np.asarray(x, dtype=np.float64)
    return rts_smooth_segments(
        x,
        P,
        times_s,
        np.array([x.shape[0] if x.ndim == 2 else 0]),
        accel_std_mps2=accel_std_mps2,
        input_mps2=input_mps2,
        predicted=predicted,
    )


def follows_prediction(
    x: np.ndarray,
    P: np.ndarray,
    x_pred: np.ndarray,
    P_pred: np.ndarray,
    dt_s: np.ndarray,
    *,
    mean_rtol: float = 1e-6,
    cov_rtol: float = 1e-2,
) -> np.ndarray:
    """Whether each reported prediction can have come from the state before it by the
    filter's model: ``x_pred = F x + G a`` for some input ``a`` (to ``mean_rtol`` of the state's
    scale) and ``P_pred = F P F' + Q`` with ``Q`` positive semi-definite (its smallest eigenvalue
    above ``-cov_rtol`` times the prediction's scale: the IMM's combined prediction carries its
    acceleration model's cross terms, which leave ``Q`` a little indefinite, ~1e-5 of the scale).

    ``x, P`` (K, 6), (K, 6, 6): filtered states; ``x_pred, P_pred``: the predictions that
    followed them, ``dt_s (K,)`` s later. Returns (K,) bool; False where the filter's state
    was replaced between the two (a restart nobody flagged): a smoother must not link them.
    """
    F, _ = cv_models_batched(dt_s, 1.0)
    d = x_pred - np.einsum("kij,kj->ki", F, x)  # = G a = [dt²/2 a, dt a]
    scale_x = 1.0 + np.abs(x_pred).max(axis=1)
    mean_ok = np.abs(d[:, :3] - 0.5 * dt_s[:, None] * d[:, 3:]).max(axis=1) <= mean_rtol * scale_x
    Q = symmetrize(P_pred - F @ P @ np.swapaxes(F, 1, 2))
    scale_P = np.abs(P_pred).max(axis=(1, 2))
    cov_ok = np.linalg.eigvalsh(Q)[:, 0] >= -cov_rtol * scale_P
    return mean_ok & cov_ok


def rts_smooth_segments(
    x: np.ndarray,
    P: np.ndarray,
    times_s: np.ndarray,
    lengths: np.ndarray,
    *,
    accel_std_mps2: float | np.ndarray,
    input_mps2: np.ndarray | None = None,
    predicted: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Smooth many tracks at once, stored one after the other.

    Parameters
    ----------
    x, P, times_s : (R, 6), (R, 6, 6), (R,): the rows of all segments concatenated; each
        segment's rows are consecutive and in time order.
    lengths : (S,) int, rows per segment (sum = R); zero-length segments are allowed.
    accel_std_mps2 : as in :func:`rts_smooth`: one value or (R,) per row.
    input_mps2 : as in :func:`rts_smooth`, (R, 3) per row, or None (no input).
    predicted : optional ``(x_pred (R, 6), P_pred (R, 6, 6))``, the filter's own prediction
        *into* each row from the row before it in its segment. A row whose pair is finite
        takes them for ``x_{k+1|k}``, ``P_{k+1|k}`` of that step (the level and input of the
        row before are then not used for it); rows with NaN, and each segment's first row
        (no step into it), are ignored: those steps use the model.

    Returns
    -------
    (x_smoothed (R, 6), P_smoothed (R, 6, 6)) in the input row order.

    Raises
    ------
    InputError
        Wrong shapes, non-finite values, lengths that do not add up, time going backwards
        within a segment, or a non-positive or non-finite ``accel_std_mps2``.
    """
    x, P, t, lengths, level = _checked(x, P, times_s, lengths, accel_std_mps2)
    R = x.shape[0]
    if R == 0:
        return x.copy(), P.copy()
    ends = np.cumsum(lengths)
    starts = ends - lengths
    has_next = np.ones(R, bool)
    has_next[ends[lengths > 0] - 1] = False
    k = np.flatnonzero(has_next)  # rows with a successor in their segment
    F, Q = cv_models_batched(t[k + 1] - t[k], level if level.ndim == 0 else level[k])
    x_pred = np.einsum("kij,kj->ki", F, x[k])
    if input_mps2 is not None:  # x_{k+1|k} = F x_k + G a_k
        a = _checked_input(input_mps2, R)[k]
        dt = (t[k + 1] - t[k])[:, None]
        x_pred[:, :3] += 0.5 * dt * dt * a
        x_pred[:, 3:] += dt * a
    P_pred = symmetrize(F @ P[k] @ np.swapaxes(F, 1, 2) + Q)  # P_{k+1|k} = F P F' + Q
    if predicted is not None:  # the filter's own x_{k+1|k}, P_{k+1|k} where it reported them
        own_x, own_P = _checked_predicted(predicted, R)
        own = np.isfinite(own_x[k + 1]).all(axis=1) & np.isfinite(own_P[k + 1]).all(axis=(1, 2))
        x_pred[own] = own_x[k + 1][own]
        P_pred[own] = symmetrize(own_P[k + 1][own])
    # C = P F' P_pred⁻¹, i.e. C' = P_pred⁻¹ F P (both P symmetric): a solve, not an inverse.
    C = np.swapaxes(np.linalg.solve(P_pred, F @ P[k]), 1, 2)
    gain = np.zeros((R, STATE_DIM, STATE_DIM))
    pred_x = np.zeros((R, STATE_DIM))
    pred_P = np.zeros((R, STATE_DIM, STATE_DIM))
    gain[k], pred_x[k], pred_P[k] = C, x_pred, P_pred
    return _backward(x, P, gain, pred_x, pred_P, starts, lengths)


def limit_departure(
    x_filtered: np.ndarray,
    P_filtered: np.ndarray,
    x_smoothed: np.ndarray,
    P_smoothed: np.ndarray,
    *,
    max_sigma: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hold smoothed rows within ``max_sigma`` of their filtered ones (a model-mismatch guard).

    Under the filter's own model the smoothed position differs from the filtered one by an
    error of covariance ``P_k - P_{k|T}`` (the smoothed error is orthogonal to that difference),
    which is smaller than ``P_k``: its Mahalanobis length in the filtered position covariance,
    ``d_k = sqrt(δ' P_pos⁻¹ δ)`` with ``δ = p_{k|T} - p_k``, is then rarely above 3. A larger
    ``d_k`` means the smoother's model is not the filter's there (an input or a restart it does
    not know of); such a row is moved back along ``δ`` onto the ``max_sigma`` ellipsoid
    (position and velocity by the same factor ``max_sigma / d_k``) and keeps the filtered
    covariance, the honest one where the smoother is not trusted.

    Parameters
    ----------
    x_filtered, x_smoothed : (R, 6) states (m, m/s, world).
    P_filtered, P_smoothed : (R, 6, 6) their covariances.
    max_sigma : the bound, in filtered position sigmas (> 0; ``inf``: no hold).

    Returns
    -------
    (x (R, 6), P (R, 6, 6), departure_sigma (R,)): the held states and covariances (new
    arrays) and each row's ``d_k`` before holding; rows with ``d_k > max_sigma`` were held.
    """
    if not max_sigma > 0:  # NaN fails too
        raise InputError(f"max_sigma must be > 0, got {max_sigma}")
    xf, xs = np.asarray(x_filtered, np.float64), np.asarray(x_smoothed, np.float64)
    Pf, Ps = np.asarray(P_filtered, np.float64), np.asarray(P_smoothed, np.float64)
    R = xf.shape[0]
    if (
        xs.shape != xf.shape
        or xf.shape != (R, STATE_DIM)
        or Pf.shape != (R, STATE_DIM, STATE_DIM)
        or Ps.shape != Pf.shape
    ):
        raise InputError(
            f"limit_departure: states must be (R, 6) and covariances (R, 6, 6), got {xf.shape}, {xs.shape}, "
            f"{Pf.shape}, {Ps.shape}"
        )
    if R == 0:
        return xs.copy(), Ps.copy(), np.zeros(0)
    delta = xs - xf
    # d² = δ' P_pos⁻¹ δ by a solve (P_pos symmetric positive definite)
    d = np.sqrt(
        np.maximum(np.einsum("ri,ri->r", delta[:, :3], np.linalg.solve(Pf[:, :3, :3], delta[:, :3, None])[..., 0]), 0.0)
    )
    held = d > max_sigma
    x, P = xs.copy(), Ps.copy()
    if held.any():
        x[held] = xf[held] + (max_sigma / d[held])[:, None] * delta[held]
        P[held] = Pf[held]
    return x, P, d


def _backward(x, P, gain, pred_x, pred_P, starts, lengths) -> tuple[np.ndarray, np.ndarray]:
    """The sequential part: x_{k|T}, P_{k|T} from x_{k+1|T}, P_{k+1|T}, tracks end-aligned."""
    xs, Ps = x.copy(), symmetrize(P)  # the last rows stay the filtered ones, symmetrised
    order = np.argsort(-lengths, kind="stable")  # longest first: the active tracks are a prefix
    last = (starts + lengths - 1)[order]
    n_active_after = np.searchsorted(-lengths[order], -np.arange(1, lengths.max() + 1), side="right")
    for e in range(1, int(lengths.max())):
        rows = last[: n_active_after[e]] - e  # tracks with more than e rows
        C = gain[rows]
        xs[rows] = x[rows] + np.einsum("kij,kj->ki", C, xs[rows + 1] - pred_x[rows])
        Ps[rows] = symmetrize(P[rows] + C @ (Ps[rows + 1] - pred_P[rows]) @ np.swapaxes(C, 1, 2))
    return xs, Ps


def _checked_predicted(predicted, rows: int) -> tuple[np.ndarray, np.ndarray]:
    try:
        x_pred, P_pred = predicted
    except (TypeError, ValueError):
        raise InputError("predicted must be a pair (x_pred, P_pred)") from None
    xp, Pp = np.asarray(x_pred, dtype=np.float64), np.asarray(P_pred, dtype=np.float64)
    if xp.shape != (rows, STATE_DIM) or Pp.shape != (rows, STATE_DIM, STATE_DIM):
        raise InputError(
            f"predicted states must have shape ({rows}, 6) and covariances ({rows}, 6, 6), got {xp.shape}, {Pp.shape}"
        )
    return xp, Pp


def _checked_input(input_mps2: np.ndarray, rows: int) -> np.ndarray:
    a = np.asarray(input_mps2, dtype=np.float64)
    if a.shape != (rows, 3):
        raise InputError(f"input_mps2 must have shape ({rows}, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError("input_mps2 must be finite")
    return a


def _checked(x, P, times_s, lengths, accel_std_mps2):
    x = np.asarray(x, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    t = np.asarray(times_s, dtype=np.float64)
    lengths = np.asarray(lengths)
    n = STATE_DIM
    if x.ndim != 2 or x.shape[1] != n:
        raise InputError(f"x must have shape (R, {n}), got {x.shape}")
    R = x.shape[0]
    if P.shape != (R, n, n):
        raise InputError(f"P must have shape ({R}, {n}, {n}), got {P.shape}")
    if t.shape != (R,):
        raise InputError(f"times_s must have shape ({R},), got {t.shape}")
    if lengths.ndim != 1 or lengths.dtype.kind not in "iu" or np.any(lengths < 0) or int(lengths.sum()) != R:
        raise InputError(f"lengths must be non-negative integers adding up to {R} rows, got {lengths.tolist()[:8]}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P)) and np.all(np.isfinite(t))):
        raise InputError("x, P and times_s must be finite")
    level = np.asarray(accel_std_mps2, dtype=np.float64)
    if level.ndim not in (0, 1) or (level.ndim == 1 and level.shape != (R,)):
        raise InputError(f"accel_std_mps2 must be one value or have shape ({R},), got {level.shape}")
    if not (np.all(np.isfinite(level)) and np.all(level > 0)):
        bad = level if level.ndim == 0 else level[~(np.isfinite(level) & (level > 0))][0]
        raise InputError(f"accel_std_mps2 must be finite and > 0, got {bad}")
    lengths = lengths.astype(np.int64)
    inner = np.ones(R, bool)
    inner[(np.cumsum(lengths) - 1)[lengths > 0]] = False
    back = np.flatnonzero(inner[:-1] & (np.diff(t) < 0)) if R > 1 else np.zeros(0, np.int64)
    if back.size:
        r = int(back[0])
        raise InputError(f"times_s must not decrease within a segment: row {r + 1} at {t[r + 1]} s after {t[r]} s")
    return x, P, t, lengths, level
