"""Tests for tracker.imm: the batched IMM against filterpy's IMMEstimator, step by step.

Each track of the batch is also run through its own ``filterpy.kalman.IMMEstimator`` built
from ``KalmanFilter``s with the same transition, process noise, measurement matrix and
noise, the same initial per-model states and the same Markov matrix; combined state,
covariance and mode probabilities must agree to 1e-8 after every update, and each model's
prediction after every predict.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import IMMEstimator, KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.errors import InputError
from tracker import imm
from tracker.motion import cv_process_noise

DT_S = 1.0 / 30.0
SIGMA_M = 0.05
TOL = 1e-8


def position_measure(positions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The linear measurement z = position: h = p, dh/dp = I."""
    return positions.copy(), np.broadcast_to(np.eye(3), (positions.shape[0], 3, 3)).copy()


def manoeuvring_flight(rng: np.random.Generator, steps: int) -> np.ndarray:
    """Positions (steps, 3): cruise, a hard turn (about 15 m/s²), cruise again."""
    p, v = rng.uniform(-5, 5, 3), rng.normal(0, 3, 3)
    out = []
    for k in range(steps):
        a = np.array([-v[1], v[0], 0.0]) * 2.0 if steps // 3 <= k < 2 * steps // 3 else np.zeros(3)
        v = v + a * DT_S
        p = p + v * DT_S
        out.append(p.copy())
    return np.asarray(out)


def assert_close(actual, expected) -> None:
    scale = max(1.0, float(np.abs(expected).max()))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=TOL * scale)


def model_set(r: int, config: imm.ImmConfig) -> tuple[np.ndarray, np.ndarray]:
    F, Q = imm.imm_models(DT_S, config)
    if r == 3:  # a second, gentler CA model
        F = np.concatenate([F, F[1:]])
        Q = np.concatenate([Q, Q[1:] * 0.05])
    return F, Q


def filterpy_imm(F, Q, x0, P0, mu0, M) -> IMMEstimator:
    filters = []
    for j in range(F.shape[0]):
        kf = KalmanFilter(dim_x=9, dim_z=3)
        kf.F, kf.Q = F[j].copy(), Q[j].copy()
        kf.H = np.hstack([np.eye(3), np.zeros((3, 6))])
        kf.R = np.eye(3) * SIGMA_M**2
        kf.x, kf.P = x0[j].copy(), P0[j].copy()
        filters.append(kf)
    return IMMEstimator(filters, mu0.copy(), M.copy())


@pytest.mark.parametrize("r", [2, 3])
def test_batched_imm_equals_filterpy_imm_estimator_every_step(r: int) -> None:
    rng = np.random.default_rng(7 + r)
    config = imm.ImmConfig()
    F, Q = model_set(r, config)
    M = imm.mode_transition_matrix(DT_S, (4.0, 1.0, 2.0)[:r])
    N, steps = 3, 90
    truth = np.stack([manoeuvring_flight(rng, steps) for _ in range(N)])  # (N, steps, 3)
    x = np.zeros((N, r, 9))
    x[:, :, :3] = truth[:, :1] + rng.normal(0, 0.1, (N, r, 3))
    x[:, :, 3:] = rng.normal(0, 1.0, (N, r, 6))
    x[:, 0, 6:] = 0.0
    P = np.broadcast_to(np.diag([0.01] * 3 + [4.0] * 3 + [25.0] * 3), (N, r, 9, 9)).copy()
    mu = rng.dirichlet(np.ones(r), N)
    refs = [filterpy_imm(F, Q, x[i], P[i], mu[i], M) for i in range(N)]
    for k in range(1, steps):
        x0, P0, cbar = imm.mix(x, P, mu, M)
        x, P = imm.predict(x0, P0, F, Q)
        z = truth[:, k] + rng.normal(0, SIGMA_M, (N, 3))
        for i, ref in enumerate(refs):
            ref.predict()
            for j, kf in enumerate(ref.filters):
                assert_close(x[i, j], kf.x)
                assert_close(P[i, j], kf.P)
            ref.update(z[i])
        x, P, loglik, _ = imm.update(x, P, z, position_measure, np.eye(3) * SIGMA_M**2)
        mu = imm.mode_probabilities(cbar, loglik)
        xc, Pc = imm.combine(x, P, mu)
        for i, ref in enumerate(refs):
            assert_close(mu[i], ref.mu)
            assert_close(xc[i], ref.x)
            assert_close(Pc[i], ref.P)
            np.testing.assert_allclose(loglik[i], [kf.log_likelihood for kf in ref.filters], rtol=1e-9)
    assert np.ptp(mu[:, 1]) > 0 or np.max(mu[:, 1]) > 0.5  # the models did not stay at the prior


def test_manoeuvre_raises_the_ca_probability() -> None:
    rng = np.random.default_rng(3)
    config = imm.ImmConfig()
    F, Q = imm.imm_models(DT_S, config)
    truth = manoeuvring_flight(rng, 150)[None]
    x6 = np.concatenate([truth[:, 0], (truth[:, 1] - truth[:, 0]) / DT_S], axis=1)
    x, P, mu = imm.initial_models(x6, np.diag([0.01] * 3 + [1.0] * 3)[None], config)
    ca = []
    for k in range(1, 150):
        x0, P0, cbar = imm.mix(x, P, mu, imm.mode_transition_matrix(DT_S, config.mean_sojourn_secs))
        x, P = imm.predict(x0, P0, F, Q)
        x, P, ll, _ = imm.update(x, P, truth[:, k] + rng.normal(0, 0.01, (1, 3)), position_measure, np.eye(3) * 1e-4)
        mu = imm.mode_probabilities(cbar, ll)
        ca.append(mu[0, 1])
    ca = np.asarray(ca)
    assert ca[60:95].mean() > ca[10:45].mean() + 0.2  # turning (steps 50-100) vs cruising


def test_masked_entries_change_nothing_and_add_no_likelihood() -> None:
    rng = np.random.default_rng(5)
    N, r = 4, 2
    x = rng.normal(0, 1, (N, r, 9))
    A = rng.normal(0, 0.3, (N, r, 9, 9))
    P = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(9)
    z = rng.normal(0, 1, (N, 3))

    def two_sensors(positions, rows):  # the same position twice, second copy masked out
        h, J = position_measure(positions, rows)
        return np.concatenate([h, h], axis=1), np.concatenate([J, J], axis=1)

    valid = np.zeros((N, 6), bool)
    valid[:, :3] = True
    z6 = np.concatenate([z, rng.normal(0, 50, (N, 3))], axis=1)
    R = np.eye(3) * 0.04
    xa, Pa, lla, _ = imm.update(x, P, z, position_measure, R)
    xb, Pb, llb, _ = imm.update(x, P, z6, two_sensors, np.kron(np.eye(2), R), valid=valid)
    assert_close(xb, xa)
    assert_close(Pb, Pa)
    assert_close(llb, lla)


def test_ca_process_noise_equals_filterpy_continuous_white_noise() -> None:
    dt, q = 0.07, 123.0
    Q = imm.ca_process_noise(dt, q)
    ref = Q_continuous_white_noise(dim=3, dt=dt, spectral_density=q, block_size=3, order_by_dim=False)
    np.testing.assert_allclose(Q, ref, rtol=1e-14, atol=0)


def test_embedded_cv_model_is_the_trackers() -> None:
    dt = 0.05
    F = imm.cv_embedded_transition(dt)
    x = np.arange(9.0)
    np.testing.assert_allclose(F @ x, np.concatenate([x[:3] + dt * x[3:6], x[3:6], np.zeros(3)]))
    Q = imm.cv_embedded_process_noise(dt, 2.5)
    np.testing.assert_array_equal(Q[:6, :6], cv_process_noise(dt, 2.5))
    assert not Q[6:].any() and not Q[:, 6:].any()
    a = np.array([1.0, -2.0, 0.5])
    xa = imm.ca_transition(dt) @ np.concatenate([np.zeros(6), a])
    np.testing.assert_allclose(xa, np.concatenate([0.5 * a * dt**2, a * dt, a]))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), r=st.integers(2, 4), dt=st.floats(0.0, 2.0))
def test_mixing_and_combination_keep_probabilities_and_pd_covariances(seed, r, dt) -> None:
    rng = np.random.default_rng(seed)
    N = 5
    x = rng.normal(0, 3, (N, r, 9))
    A = rng.normal(0, 1, (N, r, 9, 9))
    P = A @ np.swapaxes(A, -1, -2) + 1e-3 * np.eye(9)
    mu = rng.dirichlet(np.ones(r), N)
    M = imm.mode_transition_matrix(dt, rng.uniform(0.1, 5, r))
    np.testing.assert_allclose(M.sum(axis=1), 1.0)
    x0, P0, cbar = imm.mix(x, P, mu, M)
    np.testing.assert_allclose(cbar.sum(axis=1), 1.0)
    # mixing then combining with c̄ is the same mixture as combining the inputs with μ
    xa, Pa = imm.combine(x, P, mu)
    xb, Pb = imm.combine(x0, P0, cbar)
    np.testing.assert_allclose(xb, xa, atol=1e-9)
    np.testing.assert_allclose(Pb, Pa, atol=1e-8)
    assert np.all(np.linalg.eigvalsh(P0) > 0) and np.all(np.linalg.eigvalsh(Pa) > 0)
    mu2 = imm.mode_probabilities(cbar, rng.normal(-1e4, 50, (N, r)))  # all Λ underflow
    assert np.all(np.isfinite(mu2)) and np.allclose(mu2.sum(axis=1), 1.0)


def test_one_hot_combination_is_that_model() -> None:
    x = np.arange(18.0).reshape(1, 2, 9)
    P = np.stack([np.eye(9), 2 * np.eye(9)])[None]
    xc, Pc = imm.combine(x, P, np.array([[0.0, 1.0]]))
    np.testing.assert_array_equal(xc[0], x[0, 1])
    np.testing.assert_array_equal(Pc[0], P[0, 1])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mean_sojourn_secs": (1.0, 0.0)}, "mean_sojourn_secs: must be finite and > 0"),
        ({"initial_mode_probs": (0.5, 0.6)}, "initial_mode_probs: must be >= 0 and sum to 1"),
        ({"mean_sojourn_secs": (1.0, 2.0, 3.0)}, "needs one value per model"),
        ({"ca_jerk_psd_m2s5": float("nan")}, "ca_jerk_psd_m2s5: must be finite"),
    ],
)
def test_config_errors_name_the_field(kwargs, message) -> None:
    with pytest.raises(InputError, match=message):
        imm.ImmConfig(**kwargs)


def test_mode_transition_matrix_rejects_bad_input() -> None:
    with pytest.raises(InputError, match="mean_sojourn_secs"):
        imm.mode_transition_matrix(0.1, (1.0,))
    with pytest.raises(InputError, match="dt_secs"):
        imm.mode_transition_matrix(-0.1, (1.0, 1.0))
