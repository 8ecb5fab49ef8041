"""Tests for tracker.kalman: the batched filter against filterpy, the IEKF, and PD covariances.

The batched functions are checked drone by drone against ``filterpy.kalman.KalmanFilter``
run on the same inputs (the issue asks for exactly this differential test). The image-space
update is an EKF; filterpy's linear filter reproduces it with ``H`` = the Jacobian at the
prior and the effective measurement ``z_eff = z - h(x_prior) + H x_prior``, so that
``z_eff - H x_prior = z - h(x_prior)``.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from geometry.builders import parallel_stereo_rig
from tracker import kalman
from tracker.motion import cv_process_noise, cv_transition

RIG = parallel_stereo_rig(baseline_m=1.2, focal_px=1200.0, width=1920, height=1080)
CAMERAS = RIG.cameras
PIXEL_SIGMA_PX = 1.0
R_PX = np.eye(4) * PIXEL_SIGMA_PX**2
ACCEL_STD_MPS2 = 3.0
REL = 1e-8


def measure(positions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ideal pixels of both cameras stacked: h (K, 4) and d h / d position (K, 4, 3).

    NaN for a point behind a camera, where the projection is undefined.
    """
    hs, Js = [], []
    for cam in CAMERAS:
        with np.errstate(divide="ignore", invalid="ignore"):
            uv, J, depth = cam.project_ideal_jacobian(positions)
        behind = depth <= 0
        uv[behind], J[behind] = np.nan, np.nan
        hs.append(uv)
        Js.append(J)
    return np.concatenate(hs, axis=1), np.concatenate(Js, axis=1)


def assert_rel_close(actual: np.ndarray, expected: np.ndarray, rel: float = REL) -> None:
    """Equal to ``rel`` of each value or of the largest magnitude of ``expected``."""
    scale = float(np.abs(expected).max())
    np.testing.assert_allclose(actual, expected, rtol=rel, atol=rel * scale)


def random_drones(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """True states (n, 6) in front of the rig (which looks along +y) and initial estimates."""
    truth = np.column_stack(
        [
            rng.uniform(-6, 6, n),
            rng.uniform(12, 40, n),
            rng.uniform(-3, 3, n),
            rng.normal(0, 1, (n, 3)),
        ]
    )
    estimate = truth + np.concatenate([rng.normal(0, 0.3, (n, 3)), rng.normal(0, 1.0, (n, 3))], axis=1)
    return truth, estimate


def initial_covariances(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random SPD (n, 6, 6) with m-scale positions and m/s-scale velocities, correlated."""
    A = rng.normal(0, 1, (n, 6, 6)) * np.array([0.3, 0.3, 0.3, 1.0, 1.0, 1.0])[:, None]
    return A @ np.swapaxes(A, 1, 2) + np.eye(6) * 0.05


def filterpy_filters(x0: np.ndarray, P0: np.ndarray) -> list[KalmanFilter]:
    filters = []
    for x, P in zip(x0, P0):
        kf = KalmanFilter(dim_x=6, dim_z=4)
        kf.x = x.reshape(6, 1).copy()
        kf.P = P.copy()
        filters.append(kf)
    return filters


def filterpy_ekf_update(kf: KalmanFilter, z: np.ndarray, rows: np.ndarray) -> float:
    """The image-space EKF update on measurement entries ``rows`` as a linear KF; returns NIS."""
    h, J = measure(kf.x[:3, 0][None], np.zeros(1, np.int64))
    H = np.zeros((4, 6))
    H[:, :3] = J[0]
    z_eff = z - h[0] + H @ kf.x[:, 0]
    kf.update(z_eff[rows].reshape(-1, 1), R=R_PX[np.ix_(rows, rows)], H=H[rows])
    return float(kf.mahalanobis) ** 2


def simulate_measurements(rng, truth, dt):
    """Advance the truth by one step of random acceleration and measure it (ideal px + noise)."""
    accel = rng.normal(0, 1.0, (truth.shape[0], 3))
    truth = truth @ cv_transition(dt).T
    truth[:, :3] += 0.5 * dt * dt * accel
    truth[:, 3:] += dt * accel
    z = np.concatenate([cam.project_ideal(truth[:, :3]) for cam in CAMERAS], axis=1)
    return truth, z + rng.normal(0, PIXEL_SIGMA_PX, z.shape)


@pytest.mark.parametrize("masked", [False, True], ids=["both-cameras", "cameras-missing"])
def test_batched_ekf_equals_filterpy_per_drone(masked: bool) -> None:
    rng = np.random.default_rng(20240611 + masked)
    n_drones, n_steps = 7, 50
    truth, x = random_drones(rng, n_drones)
    P = initial_covariances(rng, n_drones)
    filters = filterpy_filters(x, P)
    camera_sets = [np.arange(4), np.arange(0, 2), np.arange(2, 4), np.zeros(0, np.int64)]
    n_partial = 0
    for _ in range(n_steps):
        dt = float(rng.uniform(0.01, 0.15))
        F, Q = cv_transition(dt), cv_process_noise(dt, ACCEL_STD_MPS2)
        truth, z = simulate_measurements(rng, truth, dt)
        x, P = kalman.predict(x, P, F, Q)
        valid = None
        choice = np.zeros(n_drones, np.int64)
        if masked:
            choice = rng.choice(4, size=n_drones, p=[0.5, 0.2, 0.2, 0.1])
            valid = np.zeros((n_drones, 4), bool)
            for i, c in enumerate(choice):
                valid[i, camera_sets[c]] = True
            z = np.where(valid, z, np.nan)  # entries of a missing camera must be ignored
            n_partial += int(np.sum(choice > 0))
        x, P, nis = kalman.iterated_update(x, P, z, measure, R_PX, valid=valid, iterations=1)
        for i, kf in enumerate(filters):
            kf.predict(F=F, Q=Q)
            rows = camera_sets[choice[i]]
            if rows.size:
                assert nis[i] == pytest.approx(filterpy_ekf_update(kf, z[i], rows), rel=1e-7)
            else:
                assert nis[i] == 0.0
            assert_rel_close(x[i], kf.x[:, 0])
            assert_rel_close(P[i], kf.P)
    if masked:
        assert n_partial > 50  # the masked branches were really exercised


def test_linear_update_equals_filterpy() -> None:
    rng = np.random.default_rng(7)
    n_drones, n_steps = 7, 40
    truth, x = random_drones(rng, n_drones)
    P = initial_covariances(rng, n_drones)
    filters = [KalmanFilter(dim_x=6, dim_z=3) for _ in range(n_drones)]
    for kf, xi, Pi in zip(filters, x, P):
        kf.x, kf.P = xi.reshape(6, 1).copy(), Pi.copy()
        kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
    H = np.broadcast_to(filters[0].H, (n_drones, 3, 6))
    for _ in range(n_steps):
        dt = float(rng.uniform(0.01, 0.2))
        F, Q = cv_transition(dt), cv_process_noise(dt, ACCEL_STD_MPS2)
        truth, _ = simulate_measurements(rng, truth, dt)
        B = rng.normal(0, 0.2, (n_drones, 3, 3))
        R = B @ np.swapaxes(B, 1, 2) + 0.01 * np.eye(3)  # a different SPD noise per drone
        z = truth[:, :3] + np.einsum("nij,nj->ni", np.linalg.cholesky(R), rng.normal(size=(n_drones, 3)))
        x, P = kalman.predict(x, P, F, Q)
        x, P, nis = kalman.update(x, P, z - x[:, :3], H, R)
        for i, kf in enumerate(filters):
            kf.predict(F=F, Q=Q)
            kf.update(z[i], R=R[i])
            assert nis[i] == pytest.approx(float(kf.mahalanobis) ** 2, rel=1e-7)
            assert_rel_close(x[i], kf.x[:, 0])
            assert_rel_close(P[i], kf.P)


def test_predict_equals_filterpy_for_a_batch() -> None:
    rng = np.random.default_rng(5)
    _, x = random_drones(rng, 4)
    P = initial_covariances(rng, 4)
    F, Q = cv_transition(0.3), cv_process_noise(0.3, 2.0)
    x_new, P_new = kalman.predict(x, P, F, Q)
    for i in range(4):
        kf = KalmanFilter(dim_x=6, dim_z=1)
        kf.x, kf.P = x[i].reshape(6, 1).copy(), P[i].copy()
        kf.predict(F=F, Q=Q)
        assert_rel_close(x_new[i], kf.x[:, 0], rel=1e-12)
        assert_rel_close(P_new[i], kf.P, rel=1e-12)


# ---------------------------------------------------------------- iterated (IEKF) update
def _new_track_prior() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A fresh track whose range is badly known: true point, prior x (1, 6), P (1, 6, 6), z (1, 4)."""
    truth = np.array([1.5, 22.0, -0.8])
    ray = truth - CAMERAS[0].center_world
    ray /= np.linalg.norm(ray)
    basis = np.linalg.qr(np.column_stack([ray, [1.0, 0, 0], [0, 0, 1.0]]))[0]
    P_pos = basis @ np.diag([7.0**2, 0.05**2, 0.05**2]) @ basis.T  # 7 m along the ray
    x = np.zeros((1, 6))
    x[0, :3] = truth + 9.0 * ray  # 9 m too far: the Jacobian at the prior is ~40 % off
    P = np.zeros((1, 6, 6))
    P[0, :3, :3] = P_pos
    P[0, 3:, 3:] = np.eye(3) * 4.0**2
    z, _ = measure(truth[None], np.zeros(1, np.int64))
    return truth, x, P, z + np.array([[0.3, -0.2, 0.1, 0.4]])


def _map_cost(x_post: np.ndarray, x_prior: np.ndarray, P: np.ndarray, z: np.ndarray) -> float:
    """(x - x̄)' P⁻¹ (x - x̄) + (z - h(x))' R⁻¹ (z - h(x)): what the IEKF minimises."""
    d = x_post - x_prior
    h, _ = measure(x_post[None, :3], np.zeros(1, np.int64))
    r = z - h[0]
    return float(d @ np.linalg.solve(P, d) + r @ np.linalg.solve(R_PX, r))


def test_iterations_lower_the_map_cost_on_a_nonlinear_update() -> None:
    _, x, P, z = _new_track_prior()
    costs = {}
    for iterations in (1, 2, 3):
        x_post, P_post, _ = kalman.iterated_update(x, P, z, measure, R_PX, iterations=iterations)
        costs[iterations] = _map_cost(x_post[0], x[0], P[0], z[0])
        assert np.linalg.eigvalsh(P_post[0]).min() > 0
    assert costs[3] < 0.5 * costs[1]
    assert costs[2] <= costs[1]


def test_iterated_update_converges_to_the_map_estimate() -> None:
    truth, x, P, z = _new_track_prior()
    x_post, _, _ = kalman.iterated_update(x, P, z, measure, R_PX, iterations=30, relin_tol=1e-9)
    L = np.linalg.cholesky(P[0])

    def residuals(state: np.ndarray) -> np.ndarray:
        h, _ = measure(state[None, :3], np.zeros(1, np.int64))
        return np.concatenate([np.linalg.solve(L, state - x[0]), (z[0] - h[0]) / PIXEL_SIGMA_PX])

    ref = least_squares(residuals, x[0], xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    np.testing.assert_allclose(x_post[0], ref, atol=1e-6)
    assert np.linalg.norm(x_post[0, :3] - truth) < 0.5  # and it is the right place


def test_iterated_update_first_linearisation_gives_the_reported_nis() -> None:
    _, x, P, z = _new_track_prior()
    _, _, nis1 = kalman.iterated_update(x, P, z, measure, R_PX, iterations=1)
    _, _, nis3 = kalman.iterated_update(x, P, z, measure, R_PX, iterations=3)
    h, J = measure(x[:, :3], np.zeros(1, np.int64))
    H = np.zeros((4, 6))
    H[:, :3] = J[0]
    y = z[0] - h[0]
    expected = y @ np.linalg.solve(H @ P[0] @ H.T + R_PX, y)
    assert nis1[0] == pytest.approx(expected, rel=1e-10)
    assert nis3[0] == pytest.approx(expected, rel=1e-10)


def test_masked_iterated_update_equals_the_visible_camera_alone() -> None:
    # Tracks seen by camera 0 only: masking camera 1 out equals measuring camera 0 alone.
    _, x, P, z = _new_track_prior()
    x, P, z = np.repeat(x, 3, 0), np.repeat(P, 3, 0), np.repeat(z, 3, 0)
    x[1:, 0] += [0.5, -0.7]
    valid = np.zeros((3, 4), bool)
    valid[:, :2] = True
    got = kalman.iterated_update(x, P, z, measure, R_PX, valid=valid, iterations=3)

    def measure_left(positions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        uv, J, _ = CAMERAS[0].project_ideal_jacobian(positions)
        return uv, J

    want = kalman.iterated_update(x, P, z[:, :2], measure_left, R_PX[:2, :2], iterations=3)
    for a, b in zip(got, want):
        assert_rel_close(a, b, rel=1e-10)


@pytest.mark.parametrize("isotropic", [False, True])
def test_a_row_with_every_entry_masked_comes_back_unchanged(isotropic: bool) -> None:
    """The tracker runs tracks without detections through the batched update with all their
    entries masked: their state and covariance must come back bit for bit, NIS 0, while the
    other rows get the same posterior as an update of those rows alone. The masked rows'
    measurements are garbage (another track's pixels) and must not matter."""
    _, x, P, z = _new_track_prior()
    x, P, z = np.repeat(x, 4, 0), np.repeat(P, 4, 0), np.repeat(z, 4, 0)
    x[1:, 0] += [0.5, -0.7, 0.2]
    P = kalman.symmetrize(P * np.array([1.0, 2.0, 0.5, 3.0])[:, None, None])
    z[2] = z[0] + 40.0  # garbage under the mask
    valid = np.ones((4, 4), bool)
    valid[2] = False
    valid[3, 2:] = False
    got_x, got_P, got_nis = kalman.iterated_update(
        x, P, z, measure, R_PX, valid=valid, iterations=2, isotropic_noise=isotropic
    )
    assert np.array_equal(got_x[2], x[2]) and np.array_equal(got_P[2], P[2]) and got_nis[2] == 0.0
    keep = np.array([0, 1, 3])

    def measure_rows(positions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return measure(positions, keep[rows])

    want = kalman.iterated_update(
        x[keep], P[keep], z[keep], measure_rows, R_PX, valid=valid[keep], iterations=2, isotropic_noise=isotropic
    )
    for a, b in zip((got_x[keep], got_P[keep], got_nis[keep]), want):
        assert_rel_close(a, b, rel=1e-12)


def test_an_undefined_relinearisation_keeps_the_previous_iterate() -> None:
    # Row 0's measurement becomes undefined after the first step (as behind a camera):
    # it keeps its EKF result, and the other rows are iterated as if alone.
    _, x, P, z = _new_track_prior()
    x, P, z = np.repeat(x, 3, 0), np.repeat(P, 3, 0), np.repeat(z, 3, 0)
    x[1:, 0] += [0.4, -0.9]
    first = measure(x[:, :3], np.arange(3))

    def measure_row0_undefined(positions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, J = measure(positions, rows)
        h[rows == 0], J[rows == 0] = np.nan, np.nan
        return h, J

    x_got, P_got, _ = kalman.iterated_update(x, P, z, measure_row0_undefined, R_PX, first=first, iterations=3)
    x_ekf, P_ekf, _ = kalman.iterated_update(x[:1], P[:1], z[:1], measure, R_PX, iterations=1)
    x_it, P_it, _ = kalman.iterated_update(x[1:], P[1:], z[1:], measure, R_PX, iterations=3)
    assert_rel_close(x_got, np.concatenate([x_ekf, x_it]), rel=1e-12)
    assert_rel_close(P_got, np.concatenate([P_ekf, P_it]), rel=1e-12)


def test_per_track_noise_in_the_iterated_update_equals_one_call_per_track() -> None:
    # R (N, m, m): a different noise per track, and only some rows relinearised.
    truth, x, P, z = _new_track_prior()
    x, P, z = np.repeat(x, 3, 0), np.repeat(P, 3, 0), np.repeat(z, 3, 0)
    x[1, :3] = truth + np.array([0.001, 0.0, 0.0])  # nearly right: no relinearisation
    x[2, 0] += 0.6
    R = np.stack([R_PX * s for s in (1.0, 4.0, 0.25)])
    got = kalman.iterated_update(x, P, z, measure, R, iterations=3)
    for i in range(3):
        want = kalman.iterated_update(x[i : i + 1], P[i : i + 1], z[i : i + 1], measure, R[i], iterations=3)
        for a, b in zip(got, want):
            assert_rel_close(a[i : i + 1], b, rel=1e-12)


# ---------------------------------------------------------------- covariance invariants
@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    log_p0=st.floats(-2.0, 6.0),  # initial variances 1e-2 .. 1e6 (huge P)
    log_r=st.floats(-8.0, 2.0),  # position-fix variances 1e-8 .. 1e2 m² (tiny R)
    log_r_px=st.floats(-6.0, 2.0),  # pixel variances 1e-6 .. 1e2 px²
    n_steps=st.integers(20, 80),
)
def test_covariances_stay_symmetric_positive_definite(seed, log_p0, log_r, log_r_px, n_steps) -> None:
    rng = np.random.default_rng(seed)
    truth, x = random_drones(rng, 3)
    P = np.repeat(np.eye(6)[None] * 10.0**log_p0, 3, axis=0)
    H_pos = np.broadcast_to(np.hstack([np.eye(3), np.zeros((3, 3))]), (3, 3, 6))
    for _ in range(n_steps):
        dt = float(10.0 ** rng.uniform(-3, 0))
        accel_std = float(10.0 ** rng.uniform(-2, 1))
        truth, z_px = simulate_measurements(rng, truth, dt)
        x, P = kalman.predict(x, P, cv_transition(dt), cv_process_noise(dt, accel_std))
        _check_spd(P)
        kind = rng.integers(3)
        if kind == 0:  # linear position fix
            R = np.eye(3) * 10.0 ** (log_r + rng.uniform(-1, 1))
            z = truth[:, :3] + rng.normal(0, np.sqrt(R[0, 0]), (3, 3))
            x, P, _ = kalman.update(x, P, z - x[:, :3], H_pos, R)
        elif kind == 1 and _in_front(x):  # image-space IEKF
            R = np.eye(4) * 10.0**log_r_px
            valid = rng.random((3, 4)) < 0.8
            valid[:, 1], valid[:, 3] = valid[:, 0], valid[:, 2]  # whole cameras come and go
            x, P, _ = kalman.iterated_update(x, P, z_px, measure, R, valid=valid, iterations=2)
        _check_spd(P)


def _in_front(x: np.ndarray) -> bool:
    return all(np.all(cam.to_camera(x[:, :3])[:, 2] > 1.0) for cam in CAMERAS)


def _check_spd(P: np.ndarray) -> None:
    assert np.all(np.isfinite(P))
    scale = np.abs(P).max(axis=(1, 2))[:, None, None]
    assert np.all(np.abs(P - np.swapaxes(P, 1, 2)) <= 1e-12 * scale)
    assert np.all(np.linalg.eigvalsh(P) > 0)


@pytest.mark.parametrize("m", [2, 4, 6])
def test_position_update_equals_the_general_update(m: int) -> None:
    """The position-block update is the general Joseph update with ``H = [J 0]``."""
    rng = np.random.default_rng(m)
    N = 40
    A = rng.normal(size=(N, 6, 6))
    P = A @ A.transpose(0, 2, 1) + np.eye(6)
    x, y = rng.normal(size=(N, 6)), rng.normal(size=(N, m))
    J = rng.normal(size=(N, m, 3)) * 50.0
    R = np.eye(m) * 0.3 + np.diag(rng.uniform(0, 1, m))
    H = np.zeros((N, m, 6))
    H[..., :3] = J
    for want, got in zip(kalman.update(x, P, y, H, R), kalman.position_update(x, P, y, J, R)):
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-9 * np.abs(want).max())
    # with R = σ² I, the isotropic shortcut gives the same posterior
    R_iso = np.eye(m) * 0.7
    for want, got in zip(kalman.update(x, P, y, H, R_iso), kalman.position_update(x, P, y, J, R_iso, 0.7)):
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-9 * np.abs(want).max())


@pytest.mark.parametrize("m", [2, 4, 6])
def test_spd_inverse_inverts_ill_conditioned_blocks(m: int) -> None:
    """The closed-form inverse holds on correlated blocks (a far track seen by two cameras:
    its range uncertainty makes the views' pixel errors nearly collinear)."""
    rng = np.random.default_rng(10 + m)
    N = 200
    u = rng.normal(size=(N, m, 1)) * 1e3  # one dominant direction, ~1e6 px²
    S = u @ u.transpose(0, 2, 1) + np.eye(m) * 0.25 + 1e-3 * np.eye(m) * rng.uniform(size=(N, 1, 1))
    S_inv = kalman.spd_inverse(S)
    np.testing.assert_allclose(S_inv, S_inv.transpose(0, 2, 1), rtol=0, atol=1e-6 * np.abs(S_inv).max())
    np.testing.assert_allclose(S_inv, np.linalg.inv(S), rtol=0, atol=1e-6 * np.abs(S_inv).max())


@pytest.mark.parametrize("m", [4, 6])
def test_the_batched_sweep_inverse_equals_lapack_on_innovation_covariances(m: int) -> None:
    """A large batch (the sweep path) gives LAPACK's inverses to ~1e-12, relative, on the
    tracker's innovation covariances ``J P J' + I`` (whitened pixels), including far tracks
    whose range uncertainty dominates; a small batch is LAPACK's own result."""
    rng = np.random.default_rng(20 + m)
    N = 500
    assert N >= kalman._SWEEP_MIN_BATCH
    J = rng.normal(size=(N, m, 3)) * rng.uniform(1.0, 100.0, (N, 1, 1))
    B = rng.normal(size=(N, 3, 3)) * rng.uniform(1e-3, 3.0, (N, 1, 1))
    S = J @ (B @ B.transpose(0, 2, 1)) @ J.transpose(0, 2, 1) + np.eye(m)
    want = np.linalg.inv(S)
    got = kalman.spd_inverse(S)
    assert got.flags.c_contiguous
    scale = np.abs(want).max(axis=(1, 2), keepdims=True)
    assert np.abs(got - want).max(axis=(1, 2), keepdims=True).max() <= 1e-9 * scale.max()
    assert np.all(np.abs(got - want) <= 1e-9 * scale)
    small = S[: kalman._SWEEP_MIN_BATCH - 1]
    assert np.array_equal(kalman.spd_inverse(small), np.linalg.inv(small))


def test_the_isotropic_noise_shortcut_relinearises_the_same_rows():
    # With R = σ² I the step moves the predicted measurement by no more than the innovation,
    # so rows with a small innovation skip the relinearisation test: same posterior either way.
    rng = np.random.default_rng(11)
    truth = np.column_stack([rng.uniform(-3, 3, 40), rng.uniform(8, 40, 40), rng.uniform(-2, 2, 40)])
    x = np.zeros((40, 6))
    x[:, :3] = truth + rng.normal(0, 0.05, (40, 3))
    x[::4, :3] += rng.normal(0, 3.0, (10, 3))  # every fourth far off: large innovations, relinearised
    P = np.tile(np.diag([4.0, 4.0, 4.0, 1.0, 1.0, 1.0]), (40, 1, 1))
    z, _ = measure(truth, np.arange(40))
    z = z + rng.normal(0, PIXEL_SIGMA_PX, z.shape)
    want = kalman.iterated_update(x, P, z, measure, R_PX, iterations=3)
    got = kalman.iterated_update(x, P, z, measure, R_PX, iterations=3, isotropic_noise=True)
    for w, g in zip(want, got):
        np.testing.assert_array_equal(g, w)
    once = kalman.iterated_update(x, P, z, measure, R_PX, iterations=1)
    assert not np.allclose(once[0], want[0])  # some rows were relinearised


def test_timed_update_equals_predicting_to_the_observation_and_back() -> None:
    # One camera observed 12 ms after the state time: the timed update must give the same
    # posterior as predicting to the observation time (no process noise over the offset),
    # updating there, and predicting back.
    rig = parallel_stereo_rig(baseline_m=1.0, focal_px=900.0, width=1280, height=720)
    cam = rig.cameras[0]
    rng = np.random.default_rng(5)
    x = np.array([[0.3, 10.0, 0.5, 4.0, -1.0, 0.5]])
    P = np.diag([0.04, 0.2, 0.04, 1.0, 1.0, 1.0])[None] + 0.01
    delta = 0.012
    z = cam.project_ideal(x[:, :3] + delta * x[:, 3:]) + rng.normal(0.0, 0.5, (1, 2))
    R = np.eye(2) * 0.25

    def measure_points(points, rows):
        uv, J, _ = cam.project_ideal_jacobian(points[:, 0])
        return uv, J

    xt, Pt, _ = kalman.timed_iterated_update(x, P, z, measure_points, R, np.array([[delta]]), iterations=1)
    F = cv_transition(delta)
    xs, Ps = x @ F.T, F @ P @ F.T  # at the observation time
    uv, J, _ = cam.project_ideal_jacobian(xs[:, :3])
    H = np.concatenate([J, np.zeros((1, 2, 3))], axis=2)
    xu, Pu, _ = kalman.update(xs, Ps, z - uv, H, R)
    Fb = cv_transition(-delta)
    np.testing.assert_allclose(xt, xu @ Fb.T, atol=1e-9)
    np.testing.assert_allclose(Pt, Fb @ Pu @ Fb.T, atol=1e-9)
