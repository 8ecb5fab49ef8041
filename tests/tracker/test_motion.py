"""Tests for tracker.motion: the constant-velocity transition and its process noise."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise

from tracker.motion import cv_process_noise, cv_transition
from tracker.types import POS, VEL


@pytest.mark.parametrize("dt_secs", [1e-3, 1.0 / 30.0, 0.04, 0.1, 0.5, 1.0, 2.5])
@pytest.mark.parametrize("accel_std_mps2", [0.1, 3.0, 12.5])
def test_process_noise_equals_filterpy(dt_secs: float, accel_std_mps2: float) -> None:
    expected = Q_discrete_white_noise(dim=2, dt=dt_secs, var=accel_std_mps2**2, block_size=3, order_by_dim=False)
    Q = cv_process_noise(dt_secs, accel_std_mps2)
    assert Q.shape == (6, 6)
    np.testing.assert_allclose(Q, expected, rtol=1e-13, atol=0.0)


def test_process_noise_is_the_covariance_of_a_constant_acceleration_step() -> None:
    # Q = σ² G G' per axis with G = [dt²/2, dt]: one random constant acceleration per step.
    rng = np.random.default_rng(3)
    dt, sigma = 0.07, 2.0
    a = rng.normal(0.0, sigma, size=(200_000, 3))
    w = np.hstack([0.5 * dt * dt * a, dt * a])  # state increment from the acceleration alone
    empirical = w.T @ w / w.shape[0]
    Q = cv_process_noise(dt, sigma)
    np.testing.assert_allclose(empirical, Q, atol=0.02 * np.abs(Q).max())


def test_process_noise_is_symmetric_positive_semidefinite() -> None:
    Q = cv_process_noise(0.2, 1.5)
    np.testing.assert_array_equal(Q, Q.T)
    assert np.linalg.eigvalsh(Q).min() > -1e-15


def test_transition_propagates_constant_velocity_exactly() -> None:
    rng = np.random.default_rng(11)
    for dt in (0.0, 0.01, 1.0 / 30.0, 0.25, 3.0):
        x = rng.normal(0.0, 10.0, size=6)
        out = cv_transition(dt) @ x
        np.testing.assert_allclose(out[POS], x[POS] + dt * x[VEL], rtol=1e-15, atol=1e-13)
        np.testing.assert_array_equal(out[VEL], x[VEL])


def test_transition_composes_over_time() -> None:
    # F(a) F(b) = F(a + b): predicting in two steps equals one step over the sum.
    np.testing.assert_allclose(cv_transition(0.3) @ cv_transition(0.45), cv_transition(0.75), atol=1e-15)
    np.testing.assert_array_equal(cv_transition(0.0), np.eye(6))


def test_shrunk_acceleration_passes_a_strong_signal_and_drops_noise() -> None:
    from tracker.motion import ACCEL_EVIDENCE_K as k
    from tracker.motion import shrunk_acceleration

    m = np.array([[3.0, 4.0, 0.0], [0.1, 0.0, 0.0], [1.5, 0.0, 0.0]])
    var = np.array([1.0, 1.0, 1.0])  # |m|² = 25 ≫ 1, 0.01 ≪ 1, and 2.25: a typical noise-only draw
    a, a_var = shrunk_acceleration(m, var)
    np.testing.assert_allclose(a[0], m[0] * (25.0 - k) / 25.0)
    np.testing.assert_array_equal(a[1:], 0.0)
    assert a_var[0] == pytest.approx((25.0 - k) / 25.0 / 3.0) and a_var[1] == a_var[2] == 0.0
    # noise alone (|m|² ~ var χ²₃ / 3) feeds an input on few frames
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, np.sqrt(1.0 / 3.0), (20000, 3))
    passed = np.any(shrunk_acceleration(noise, np.ones(20000))[0] != 0.0, axis=1).mean()
    assert passed < 0.05


def test_acceleration_input_moves_the_prediction_and_widens_it() -> None:
    from tracker.motion import acceleration_input

    dt = 0.1
    a = np.array([[2.0, 0.0, -1.0]])
    gain, spread = acceleration_input(dt)
    moved = a[:, [0, 1, 2, 0, 1, 2]] * gain  # what the input adds to a state [p, v]
    np.testing.assert_allclose(moved[0, :3], 0.5 * dt * dt * a[0])  # p += a dt²/2
    np.testing.assert_allclose(moved[0, 3:], dt * a[0])  # v += a dt
    G = np.vstack([0.5 * dt * dt * np.eye(3), dt * np.eye(3)])
    np.testing.assert_allclose(spread, G @ G.T, rtol=1e-15)
    assert np.linalg.eigvalsh(spread).min() > -1e-18  # a covariance shape: PSD


def test_turn_rate_evidence_is_the_weighted_least_squares_of_the_horizontal_components() -> None:
    from tracker.motion import turn_rate_evidence

    rng = np.random.default_rng(4)
    n = 50
    A = rng.normal(size=(n, 3, 3))
    C = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(3)
    v, a = rng.normal(size=(n, 3)) * 3.0, rng.normal(size=(n, 3))
    info, moment = turn_rate_evidence(v, a, C[:, 0, 0], C[:, 1, 1], C[:, 0, 1], scale=4.0, regulariser=1e-4)
    for k in range(n):
        h = np.array([-v[k, 1], v[k, 0]])
        W = np.linalg.inv(C[k, :2, :2] / 4.0 + 1e-4 * np.eye(2))
        assert info[k] == pytest.approx(h @ W @ h, rel=1e-9)
        assert moment[k] == pytest.approx(h @ W @ a[k, :2], rel=1e-9, abs=1e-12)
    # a track without an update (C = 0) gives finite evidence, which the caller weighs by 0
    info0, moment0 = turn_rate_evidence(v[:1], a[:1], np.zeros(1), np.zeros(1), np.zeros(1))
    assert np.isfinite(info0).all() and np.isfinite(moment0).all()


def test_turn_rate_is_read_off_the_well_measured_direction() -> None:
    # A drone flying along x (range, badly measured: std 3 m/s²) turning at 0.4 rad/s: its
    # centripetal acceleration is along y (cross-range, std 0.1 m/s²). The weighted sums
    # recover the rate to its predicted precision; an unweighted fit is far noisier.
    from tracker.motion import shrunk_turn_rate, turn_rate_evidence

    rng = np.random.default_rng(11)
    w_true, frames = 0.4, 60
    v = np.tile([[4.0, 0.0, 0.0]], (frames, 1))
    h = np.stack([-v[:, 1], v[:, 0], np.zeros(frames)], axis=1)
    C = np.tile(np.diag([9.0, 0.01, 0.01]), (frames, 1, 1))
    errors, plain = [], []
    for _ in range(200):
        a = w_true * h + rng.normal(size=(frames, 3)) * np.sqrt([9.0, 0.01, 0.01])
        info, moment = turn_rate_evidence(v, a, C[:, 0, 0], C[:, 1, 1], C[:, 0, 1])
        errors.append(moment.sum() / info.sum() - w_true)
        plain.append((h * a).sum() / (h * h).sum() - w_true)
        sigma = 1.0 / np.sqrt(info.sum())
    assert abs(np.mean(errors)) < 3 * sigma / np.sqrt(200)
    assert np.std(errors) == pytest.approx(sigma, rel=0.2)
    w, w_var = shrunk_turn_rate(np.array([info.sum()]), np.array([moment.sum()]), 2.0)
    assert w[0] == pytest.approx(w_true, abs=4 * sigma) and 0 < w_var[0] <= sigma**2


def test_shrunk_turn_rate_drops_noise_clips_and_handles_no_evidence() -> None:
    from tracker.motion import shrunk_turn_rate

    info = np.array([100.0, 100.0, 0.0, 100.0])  # var = 0.01 rad²/s²
    moment = np.array([50.0, 2.0, 0.0, 1000.0])  # w = 0.5 (z² = 25), 0.02 (noise), none, 10 (clipped)
    from tracker.motion import TURN_EVIDENCE_K as k

    w, w_var = shrunk_turn_rate(info, moment, 2.0)
    assert w[0] == pytest.approx(0.5 * (1 - k * 0.01 / 0.25)) and w_var[0] == pytest.approx(0.01 * (1 - k / 25))
    assert w[1] == 0.0 and w_var[1] == 0.0
    assert w[2] == 0.0 and w_var[2] == 0.0
    assert w[3] == pytest.approx(2.0 * (1 - k * 0.01 / 4.0))
    # a rate one standard error out is noise: no turn
    assert shrunk_turn_rate(np.array([100.0]), np.array([10.0]), 2.0)[0][0] == 0.0
    assert np.isfinite(w).all() and np.isfinite(w_var).all()


@pytest.mark.parametrize("dt_secs", [1.0 / 30.0, 0.1, 1.0])
def test_acceleration_input_spread_is_the_unit_process_noise(dt_secs: float) -> None:
    # The tracker adds the input's error variance to its white-noise level: Q = σ² · spread.
    from tracker.motion import acceleration_input

    gain, spread = acceleration_input(dt_secs)
    np.testing.assert_allclose(cv_process_noise(dt_secs, 2.5), 2.5**2 * spread, rtol=1e-12)
    np.testing.assert_allclose(gain, [dt_secs**2 / 2] * 3 + [dt_secs] * 3)
