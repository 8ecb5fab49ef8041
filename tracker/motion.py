"""Constant-velocity motion model in 3D: state layout, transition F and process noise Q,
and the estimates of a track's acceleration and turn rate that feed its prediction.

State ``[x, y, z, vx, vy, vz]`` (m, m/s, world frame). Process noise is the discrete
white-noise acceleration model (piecewise-constant acceleration over a step, Bar-Shalom,
Li & Kirubarajan 2001, §6.3.3): per axis ``Q = σa² [[dt⁴/4, dt³/2], [dt³/2, dt²]]``, the
same matrix filterpy's ``Q_discrete_white_noise(dim=2, block_size=3, order_by_dim=False)``
builds (a test checks it).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def cv_transition(dt_secs: float) -> np.ndarray:
    """Transition matrix F (6, 6) of the constant-velocity model over ``dt_secs``."""
    F = np.eye(6)
    F[0, 3] = F[1, 4] = F[2, 5] = dt_secs
    return F


def cv_process_noise(dt_secs: float, accel_std_mps2: float) -> np.ndarray:
    """Process noise Q (6, 6) for white acceleration of std ``accel_std_mps2`` per axis."""
    var = accel_std_mps2 * accel_std_mps2
    dt2 = dt_secs * dt_secs
    q_pp, q_pv, q_vv = 0.25 * dt2 * dt2 * var, 0.5 * dt2 * dt_secs * var, dt2 * var
    Q = np.zeros((6, 6))
    for axis in range(3):
        p, v = axis, axis + 3
        Q[p, p], Q[p, v], Q[v, p], Q[v, v] = q_pp, q_pv, q_pv, q_vv
    return Q


_ONES3 = np.ones(3)


def shrunk_acceleration(mean_mps2: np.ndarray, var_m2s4: np.ndarray, *, with_power: bool = False):
    """Shrunk acceleration estimates and their error variances, batched over tracks.

    ``mean_mps2 (N, 3)`` is a noisy estimate ``m`` of an acceleration (world, m/s²) whose
    noise has total variance ``var_m2s4 (N,)`` (summed over the axes, m²/s⁴). The
    acceleration's own power is estimated by moments, ``τ² = max(|m|² - var, 0)``, and
    ``m`` is shrunk by ``τ² / |m|² ≈ τ² / (τ² + var)`` (James–Stein): noise alone gives
    ``|m|² ≈ var`` and no input, a sustained manoeuvre passes through. Returns the
    shrunk ``(N, 3)`` estimates and their error variance per axis ``(N,)``, the
    Gaussian posterior's ``shrink · var / 3`` (and ``τ² (N,)``, m²/s⁴, with ``with_power``).
    """
    n2 = np.square(mean_mps2) @ _ONES3
    power = np.maximum(n2 - var_m2s4, 0.0)
    shrink = power / np.maximum(n2, 1e-300)
    out = mean_mps2 * shrink[:, None], shrink * var_m2s4 * (1.0 / 3.0)
    return (*out, power) if with_power else out


@lru_cache(maxsize=64)
def acceleration_input(dt_secs: float) -> tuple[np.ndarray, np.ndarray]:
    """How a known acceleration input ``a`` (world, m/s²) held over ``dt_secs`` enters a CV
    prediction of ``[position, velocity]``: ``x += gain · a[[0, 1, 2, 0, 1, 2]]`` with
    ``gain = [dt²/2 (×3), dt (×3)]`` (6,), and an input error of variance ``σ²`` per axis
    (uncorrelated between axes) adds ``σ² · spread`` to ``P``, ``spread = G G'`` (6, 6) with
    ``G = [dt²/2 I; dt I]``. Cached (frame intervals repeat); read-only arrays.
    """
    g = np.array([0.5 * dt_secs * dt_secs, dt_secs])
    gain = np.repeat(g, 3)
    spread = np.kron(np.outer(g, g), np.eye(3))
    gain.setflags(write=False)
    spread.setflags(write=False)
    return gain, spread


def turn_rate_evidence(velocity_mps: np.ndarray, sample_mps2: np.ndarray, cov_xx: np.ndarray, cov_yy: np.ndarray,
                       cov_xy: np.ndarray, *, scale: float = 1.0,
                       regulariser: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """One frame's evidence about each track's horizontal turn rate ``ω`` (rad/s, about +z).

    A coordinated turn accelerates a drone by ``a = ω h`` with ``h = ẑ × v = (-v_y, v_x)``
    (horizontal, m/s). Given this frame's acceleration sample ``a (N, 3)`` (m/s², world)
    whose horizontal components have noise covariance ``C = [[xx, xy], [xy, yy]] / scale``
    (entries ``(N,)``; ``C`` in m²/s⁴), the weighted least-squares evidence is the pair
    ``(hᵀ C⁻¹ h, hᵀ C⁻¹ a_h)`` (s², s): ``ω̂ = Σ hᵀC⁻¹a_h / Σ hᵀC⁻¹h`` over frames, with
    variance ``1 / Σ hᵀC⁻¹h`` (rad²/s²). ``C`` weighs the directions by how well they are
    measured, so a far drone's turn is read off its well-observed cross-range motion, not
    its noisy range. ``regulariser`` (m²/s⁴) is added to the diagonal of ``C`` so a
    singular ``C`` (a track not updated) stays invertible.
    """
    vx, vy = velocity_mps[:, 0], velocity_mps[:, 1]
    reg = regulariser * scale
    c00, c11 = cov_xx + reg, cov_yy + reg
    inv_det = scale / (c00 * c11 - cov_xy * cov_xy)
    u0 = (vy * c11 + vx * cov_xy) * inv_det  # -(C⁻¹ h)[0]
    u1 = (vy * cov_xy + vx * c00) * inv_det  # (C⁻¹ h)[1]
    return u1 * vx + u0 * vy, u1 * sample_mps2[:, 1] - u0 * sample_mps2[:, 0]


def shrunk_turn_rate(info_s2: np.ndarray, moment_s: np.ndarray, max_rate_radps: float) -> tuple[np.ndarray, np.ndarray]:
    """Turn-rate estimates ``(N,)`` rad/s from accumulated evidence (see
    :func:`turn_rate_evidence`): ``ω̂ = moment / info`` clipped to ``±max_rate_radps``,
    shrunk like :func:`shrunk_acceleration` by ``max(1 - var / ω̂², 0)`` (``var = 1 / info``)
    so that noise alone feeds no turn; and their error variance ``shrink · var``
    (rad²/s²). No evidence (``info = 0``) gives 0 and 0."""
    inv = 1.0 / (info_s2 + 1e-300)
    w = np.minimum(np.maximum(moment_s * inv, -max_rate_radps), max_rate_radps)
    z2 = info_s2 * (w * w)  # ω̂² / var
    shrink = np.maximum(z2 - 1.0, 0.0) / np.maximum(z2, 1e-300)
    return w * shrink, shrink * inv
