"""Tests for tracker.smoother: the batched RTS smoother against filterpy's, on single tracks.

The filtered inputs come from filterpy's own ``KalmanFilter`` run on a noisy 3D track with
predict-only (coasting) spans, as the tracker reports them. ``KalmanFilter.rts_smoother``
takes one transition and one process noise per step (``Fs[k]`` leads into sample ``k``),
so irregular sampling is compared against the reference loop too.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.errors import InputError
from tracker.motion import cv_process_noise, cv_transition
from tracker.smoother import rts_smooth, rts_smooth_segments

ACCEL_STD_MPS2 = 3.0
H = np.hstack([np.eye(3), np.zeros((3, 3))])


def filtered_track(
    rng: np.random.Generator, times_s: np.ndarray, *, coast_prob: float = 0.2, sigma_m: float = 0.05
) -> tuple[np.ndarray, np.ndarray, list, list]:
    """Filter a random CV-ish flight with filterpy: states, covariances, Fs, Qs per sample."""
    T = times_s.size
    truth = np.zeros((T, 6))
    truth[0] = np.concatenate([rng.uniform(-10, 10, 3), rng.normal(0, 2, 3)])
    for k in range(1, T):
        dt = times_s[k] - times_s[k - 1]
        truth[k] = cv_transition(dt) @ truth[k - 1] + rng.multivariate_normal(
            np.zeros(6), cv_process_noise(dt, 1.0) + 1e-12 * np.eye(6)
        )
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.x = truth[0] + np.concatenate([rng.normal(0, 0.1, 3), rng.normal(0, 1, 3)])
    kf.P = np.diag([0.01] * 3 + [4.0] * 3)
    kf.H, kf.R = H, np.eye(3) * sigma_m**2
    xs, Ps, Fs, Qs = [], [], [np.eye(6)], [np.zeros((6, 6))]
    for k in range(T):
        if k > 0:
            dt = times_s[k] - times_s[k - 1]
            kf.F, kf.Q = cv_transition(dt), cv_process_noise(dt, ACCEL_STD_MPS2)
            Fs.append(kf.F.copy())
            Qs.append(kf.Q.copy())
            kf.predict()
        if k == 0 or rng.random() >= coast_prob:
            kf.update(truth[k, :3] + rng.normal(0, sigma_m, 3))
        xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    return np.asarray(xs), np.asarray(Ps), Fs, Qs


def reference(xs, Ps, Fs, Qs) -> tuple[np.ndarray, np.ndarray]:
    kf = KalmanFilter(dim_x=6, dim_z=3)
    x, P, _, _ = kf.rts_smoother(xs, Ps, Fs=Fs, Qs=Qs)
    return x, P


def assert_close(actual, expected, tol=1e-9):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=tol)


def test_constant_dt_equals_filterpy() -> None:
    rng = np.random.default_rng(1)
    times = np.arange(120) / 30.0
    xs, Ps, Fs, Qs = filtered_track(rng, times)
    x_ref, P_ref = reference(xs, Ps, Fs, Qs)
    x_s, P_s = rts_smooth(xs, Ps, times, accel_std_mps2=ACCEL_STD_MPS2)
    assert_close(x_s, x_ref)
    assert_close(P_s, P_ref)
    assert not np.allclose(x_s, xs)  # the smoother did something


def test_irregular_dt_and_coasting_span_equal_filterpy() -> None:
    rng = np.random.default_rng(2)
    times = np.cumsum(np.concatenate([[0.0], rng.uniform(0.005, 0.1, 99)]))
    times[50:] += 0.3  # a dropped-frames gap
    xs, Ps, Fs, Qs = filtered_track(rng, times, coast_prob=0.4)
    x_ref, P_ref = reference(xs, Ps, Fs, Qs)
    x_s, P_s = rts_smooth(xs, Ps, times, accel_std_mps2=ACCEL_STD_MPS2)
    assert_close(x_s, x_ref)
    assert_close(P_s, P_ref)


def test_segments_equal_tracks_smoothed_one_by_one() -> None:
    rng = np.random.default_rng(3)
    lengths = np.array([40, 1, 17, 0, 63])
    times = np.concatenate([np.arange(n) / 30.0 + rng.uniform(0, 5) for n in lengths])
    tracks = [filtered_track(rng, np.arange(n) / 30.0) for n in lengths if n]
    x = np.concatenate([t[0] for t in tracks])
    P = np.concatenate([t[1] for t in tracks])
    x_s, P_s = rts_smooth_segments(x, P, times, lengths, accel_std_mps2=ACCEL_STD_MPS2)
    start = 0
    for n in lengths:
        if n:
            xe, Pe = rts_smooth(
                x[start : start + n], P[start : start + n], times[start : start + n], accel_std_mps2=ACCEL_STD_MPS2
            )
            assert_close(x_s[start : start + n], xe, 1e-12)
            assert_close(P_s[start : start + n], Pe, 1e-12)
        start += n


def test_last_sample_is_the_filtered_one_and_smoothing_shrinks_covariance() -> None:
    rng = np.random.default_rng(4)
    times = np.arange(60) / 30.0
    xs, Ps, _, _ = filtered_track(rng, times)
    x_s, P_s = rts_smooth(xs, Ps, times, accel_std_mps2=ACCEL_STD_MPS2)
    np.testing.assert_array_equal(x_s[-1], xs[-1])
    # P_{k|T} <= P_{k|k}: the difference is positive semi-definite
    assert np.all(np.linalg.eigvalsh(Ps[:-1] - P_s[:-1]) > -1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 40), coast=st.floats(0.0, 0.9), dt_max=st.floats(0.001, 0.5))
def test_smoothed_covariances_are_symmetric_positive_definite(seed, n, coast, dt_max) -> None:
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.0, dt_max, n))
    xs, Ps, _, _ = filtered_track(rng, times, coast_prob=coast)
    _, P_s = rts_smooth(xs, Ps, times, accel_std_mps2=ACCEL_STD_MPS2)
    np.testing.assert_array_equal(P_s, np.swapaxes(P_s, 1, 2))
    assert np.all(np.linalg.eigvalsh(P_s) > 0)


def test_empty_and_single_row() -> None:
    x, P = rts_smooth(np.zeros((0, 6)), np.zeros((0, 6, 6)), np.zeros(0), accel_std_mps2=1.0)
    assert x.shape == (0, 6) and P.shape == (0, 6, 6)
    x1, P1 = rts_smooth(np.ones((1, 6)), np.eye(6)[None], np.zeros(1), accel_std_mps2=1.0)
    np.testing.assert_array_equal(x1, np.ones((1, 6)))
    np.testing.assert_array_equal(P1, np.eye(6)[None])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"x": np.zeros((3, 5))}, r"x must have shape \(R, 6\)"),
        ({"P": np.zeros((3, 6))}, r"P must have shape \(3, 6, 6\)"),
        ({"times_s": np.array([0.0, 0.2, 0.1])}, r"must not decrease within a segment: row 2"),
        ({"lengths": np.array([2, 2])}, r"adding up to 3 rows"),
        ({"accel_std_mps2": 0.0}, r"accel_std_mps2 must be finite and > 0"),
    ],
)
def test_bad_input_is_named(kwargs, message) -> None:
    args = {
        "x": np.zeros((3, 6)),
        "P": np.broadcast_to(np.eye(6), (3, 6, 6)),
        "times_s": np.array([0.0, 0.1, 0.2]),
        "lengths": np.array([3]),
        "accel_std_mps2": 1.0,
    } | kwargs
    with pytest.raises(InputError, match=message):
        rts_smooth_segments(
            args["x"], args["P"], args["times_s"], args["lengths"], accel_std_mps2=args["accel_std_mps2"]
        )


def test_time_may_restart_between_segments() -> None:
    P = np.broadcast_to(np.eye(6), (4, 6, 6))
    x, _ = rts_smooth_segments(
        np.zeros((4, 6)), P, np.array([0.0, 1.0, 0.0, 1.0]), np.array([2, 2]), accel_std_mps2=1.0
    )
    assert x.shape == (4, 6)
