"""How much an RTS smoother can gain over its own consistent constant-velocity filter.

In steady state the smoothed position error of the white-acceleration CV model is never below
half the filtered one: the ratio falls towards 0.5 as the process noise shrinks against the
measurement noise and rises with it (Riccati equations below). So a smoothed / causal RMSE of
0.5 is a floor, not a target a correct smoother of the same filter can beat (issue 16's
swarm-50 figure is 0.53 with the filter's own model). The smoother's measured ratio on a
simulated consistent filter matches the Riccati value.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from tracker.motion import cv_process_noise, cv_transition
from tracker.smoother import rts_smooth


def _steady_state_ratio(accel_std_mps2: float, sigma_m: float, dt_s: float) -> float:
    """sqrt(P_smoothed / P_filtered) of position, one axis, position measured with std sigma_m."""
    F = np.array([[1.0, dt_s], [0.0, 1.0]])
    Q = accel_std_mps2**2 * np.array([[dt_s**4 / 4, dt_s**3 / 2], [dt_s**3 / 2, dt_s**2]])
    H, R = np.array([[1.0, 0.0]]), np.array([[sigma_m**2]])
    P_pred = solve_discrete_are(F.T, H.T, Q, R)
    K = P_pred @ H.T / (H @ P_pred @ H.T + R)
    P = (np.eye(2) - K @ H) @ P_pred
    C = P @ F.T @ np.linalg.inv(P_pred)
    P_smooth = solve_discrete_lyapunov(C, P - C @ P_pred @ C.T)  # P_s = P + C (P_s - P_pred) C'
    return float(np.sqrt(P_smooth[0, 0] / P[0, 0]))


@pytest.mark.parametrize("accel_std_mps2", [0.05, 0.6, 3.0, 30.0])
@pytest.mark.parametrize("sigma_m", [1e-3, 1e-2, 0.05, 0.2, 1.0])
def test_the_steady_state_ratio_is_above_one_half(accel_std_mps2: float, sigma_m: float) -> None:
    r = _steady_state_ratio(accel_std_mps2, sigma_m, 1.0 / 30.0)
    assert 0.5 < r < 1.0


def test_the_ratio_falls_towards_one_half_with_less_process_noise() -> None:
    ratios = [_steady_state_ratio(q, 0.05, 1.0 / 30.0) for q in (30.0, 3.0, 0.6, 0.05, 0.001)]
    assert all(a > b for a, b in zip(ratios, ratios[1:]))
    assert ratios[-1] - 0.5 < 0.01


def test_the_smoother_reaches_the_riccati_ratio_on_a_consistent_filter() -> None:
    """A CV flight with white acceleration, its position measured with noise, a Kalman filter
    of exactly that model, then ``rts_smooth``: the RMSE ratio over the middle of the flight
    is the steady-state value (swarm-50's regime: 0.6 m/s², 5 cm, 30 fps)."""
    rng = np.random.default_rng(3)
    T, dt, q, sigma = 4000, 1.0 / 30.0, 0.6, 0.05
    F, Q = cv_transition(dt), cv_process_noise(dt, q)
    truth = np.zeros((T, 6))
    truth[0, 3:] = [2.0, -1.0, 0.5]
    L = np.linalg.cholesky(Q + 1e-18 * np.eye(6))
    for k in range(T - 1):
        truth[k + 1] = F @ truth[k] + L @ rng.standard_normal(6)
    z = truth[:, :3] + sigma * rng.standard_normal((T, 3))
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    x, P = np.concatenate([z[0], truth[0, 3:]]), np.diag([sigma**2] * 3 + [1.0] * 3)
    xs, Ps = np.zeros((T, 6)), np.zeros((T, 6, 6))
    for k in range(T):
        if k:
            x, P = F @ x, F @ P @ F.T + Q
        S = H @ P @ H.T + sigma**2 * np.eye(3)
        K = P @ H.T @ np.linalg.inv(S)
        x, P = x + K @ (z[k] - H @ x), (np.eye(6) - K @ H) @ P
        xs[k], Ps[k] = x, P
    smoothed, _ = rts_smooth(xs, Ps, np.arange(T) * dt, accel_std_mps2=q)
    mid = slice(300, T - 300)
    ratio = np.sqrt(np.mean((smoothed[mid, :3] - truth[mid, :3]) ** 2) / np.mean((xs[mid, :3] - truth[mid, :3]) ** 2))
    expected = _steady_state_ratio(q, sigma, dt)
    assert abs(ratio - expected) < 0.04, (ratio, expected)
