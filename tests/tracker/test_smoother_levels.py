"""The RTS smoother with a per-sample process-noise level (the adaptive tracker's own),
against filterpy's ``rts_smoother`` fed the same per-step ``Q``."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from geometry.errors import InputError
from tracker.motion import cv_process_noise, cv_transition
from tracker.smoother import rts_smooth, rts_smooth_segments


def _filtered(rng: np.random.Generator, times_s: np.ndarray, levels: np.ndarray):
    """A filterpy CV filter whose prediction from sample k uses level ``levels[k]``."""
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.x = np.concatenate([rng.uniform(-5, 5, 3), rng.normal(0, 2, 3)])
    kf.P = np.diag([0.01] * 3 + [4.0] * 3)
    kf.H, kf.R = np.hstack([np.eye(3), np.zeros((3, 3))]), np.eye(3) * 0.05**2
    xs, Ps, Fs, Qs = [], [], [np.eye(6)], [np.zeros((6, 6))]
    for k, t in enumerate(times_s):
        if k:
            dt = t - times_s[k - 1]
            kf.F, kf.Q = cv_transition(dt), cv_process_noise(dt, levels[k - 1])
            Fs.append(kf.F.copy())
            Qs.append(kf.Q.copy())
            kf.predict()
        kf.update(kf.x[:3] + rng.normal(0, 0.05, 3))
        xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    return np.asarray(xs), np.asarray(Ps), Fs, Qs


def test_per_sample_levels_equal_filterpy_with_the_same_steps() -> None:
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.02, 0.06, 80))
    levels = rng.uniform(0.3, 6.0, times.size)
    xs, Ps, Fs, Qs = _filtered(rng, times, levels)
    x_ref, P_ref, _, _ = KalmanFilter(dim_x=6, dim_z=3).rts_smoother(xs, Ps, Fs=Fs, Qs=Qs)
    x_s, P_s = rts_smooth(xs, Ps, times, accel_std_mps2=levels)
    np.testing.assert_allclose(x_s, x_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P_s, P_ref, rtol=0, atol=1e-9)
    # a single level is not the same smoother: the per-sample levels matter
    x_one, _ = rts_smooth(xs, Ps, times, accel_std_mps2=float(levels.mean()))
    assert np.abs(x_one - x_ref).max() > 1e-6


def test_segments_take_per_row_levels_in_row_order() -> None:
    rng = np.random.default_rng(5)
    t1, t2 = np.arange(30) / 30.0, np.arange(20) / 25.0
    l1, l2 = rng.uniform(0.5, 4.0, 30), rng.uniform(0.5, 4.0, 20)
    a, b = _filtered(rng, t1, l1), _filtered(rng, t2, l2)
    x, P = rts_smooth_segments(
        np.concatenate([a[0], b[0]]),
        np.concatenate([a[1], b[1]]),
        np.concatenate([t1, t2]),
        np.array([30, 20]),
        accel_std_mps2=np.concatenate([l1, l2]),
    )
    np.testing.assert_allclose(x[:30], rts_smooth(a[0], a[1], t1, accel_std_mps2=l1)[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(x[30:], rts_smooth(b[0], b[1], t2, accel_std_mps2=l2)[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "levels, message",
    [
        (np.ones(3), r"shape \(4,\)"),
        (np.array([1.0, 0.0, 1.0, 1.0]), "finite and > 0, got 0.0"),
        (np.array([1.0, np.nan, 1.0, 1.0]), "finite and > 0, got nan"),
    ],
)
def test_bad_levels_are_named(levels: np.ndarray, message: str) -> None:
    x, P = np.zeros((4, 6)), np.broadcast_to(np.eye(6), (4, 6, 6)).copy()
    with pytest.raises(InputError, match=message):
        rts_smooth(x, P, np.arange(4) / 30.0, accel_std_mps2=levels)


def test_a_known_input_is_the_prediction_of_an_accelerating_flight() -> None:
    """Exact states of a constant-acceleration flight: with the input they are already
    consistent (the smoother leaves them), without it the smoother pulls them off."""
    t = np.arange(40) / 30.0
    a = np.array([1.5, -0.5, 2.0])
    v0 = np.array([4.0, -1.0, 0.5])
    x = np.concatenate(
        [np.array([1.0, 2.0, 3.0]) + t[:, None] * v0 + 0.5 * t[:, None] ** 2 * a, v0 + t[:, None] * a], axis=1
    )
    P = np.broadcast_to(np.diag([0.01] * 3 + [0.1] * 3), (40, 6, 6)).copy()
    x_in, _ = rts_smooth(x, P, t, accel_std_mps2=0.5, input_mps2=np.tile(a, (40, 1)))
    np.testing.assert_allclose(x_in, x, rtol=0, atol=1e-9)
    x_no, _ = rts_smooth(x, P, t, accel_std_mps2=0.5)
    assert np.abs(x_no - x).max() > 1e-3
    with pytest.raises(InputError, match=r"input_mps2 must have shape \(40, 3\)"):
        rts_smooth(x, P, t, accel_std_mps2=0.5, input_mps2=np.zeros((40, 2)))
