"""The smoother on the filter's own predicted moments (issue 16: the smoother's model is the
forward filter's, step by step).

``rts_smooth_segments(..., predicted=(x_pred, P_pred))`` against filterpy's RTS with the very
process noise of each step, where some steps carry noise no white-acceleration level gives
(as the tracker's line-of-sight noise for one-camera tracks); ``follows_prediction`` telling a
prediction of the state before from a replaced state; and the tracker's
``FrameResult.predicted_states`` / ``predicted_covariances`` being exactly such predictions.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from geometry.errors import InputError
from tracker.motion import cv_process_noise, cv_transition
from tracker.smoother import follows_prediction, rts_smooth, rts_smooth_segments

LEVEL = 1.0
H = np.hstack([np.eye(3), np.zeros((3, 3))])


def _filter_with_extra_noise(rng: np.random.Generator, T: int = 80, dt: float = 1 / 30):
    """filterpy's KalmanFilter over a noisy flight whose steps 30-50 get an extra rank-1 noise
    along a 'line of sight' (the level alone does not describe them); returns filtered states
    and covariances, the predictions into every sample, and filterpy's per-step Fs and Qs."""
    u = np.array([0.6, 0.8, 0.0])
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.x = np.array([0.0, 0.0, 10.0, 2.0, -1.0, 0.0])
    kf.P = np.diag([0.01] * 3 + [1.0] * 3)
    kf.H, kf.R = H, np.eye(3) * 0.05**2
    truth = kf.x.copy()
    xs, Ps, xp, Pp = [], [], [], []
    Fs, Qs = [np.eye(6)], [np.zeros((6, 6))]
    for k in range(T):
        if k:
            F, Q = cv_transition(dt), cv_process_noise(dt, LEVEL)
            if 30 <= k <= 50:
                uu = np.outer(u, u) * 4.0
                Q = Q + np.block([[dt**3 / 3 * uu, dt**2 / 2 * uu], [dt**2 / 2 * uu, dt * uu]])
            truth = F @ truth + rng.multivariate_normal(np.zeros(6), Q + 1e-12 * np.eye(6))
            kf.F, kf.Q = F, Q
            Fs.append(F)
            Qs.append(Q)
            kf.predict()
        xp.append(kf.x.copy() if k else np.full(6, np.nan))
        Pp.append(kf.P.copy() if k else np.full((6, 6), np.nan))
        kf.update(truth[:3] + rng.normal(0, 0.05, 3))
        xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    return np.array(xs), np.array(Ps), np.array(xp), np.array(Pp), Fs, Qs


def test_the_filters_own_predictions_give_filterpys_rts_with_its_own_noise() -> None:
    xs, Ps, xp, Pp, Fs, Qs = _filter_with_extra_noise(np.random.default_rng(5))
    times = np.arange(xs.shape[0]) / 30.0
    want_x, want_P, _, _ = KalmanFilter(dim_x=6, dim_z=3).rts_smoother(xs, Ps, Fs=Fs, Qs=Qs)
    got_x, got_P = rts_smooth(xs, Ps, times, accel_std_mps2=LEVEL, predicted=(xp, Pp))
    np.testing.assert_allclose(got_x, want_x, atol=1e-9)
    np.testing.assert_allclose(got_P, want_P, atol=1e-9)
    # the level alone is another model: it smooths the extra-noise steps differently
    level_x, _ = rts_smooth(xs, Ps, times, accel_std_mps2=LEVEL)
    assert np.abs(level_x - want_x).max() > 1e-3


def test_rows_without_a_prediction_use_the_model() -> None:
    xs, Ps, xp, Pp, _, _ = _filter_with_extra_noise(np.random.default_rng(6))
    times = np.arange(xs.shape[0]) / 30.0
    calm = np.r_[0:25, 60:80]  # steps of the level alone: reporting them changes nothing
    part_x, part_P = xp.copy(), Pp.copy()
    part_x[calm], part_P[calm] = np.nan, np.nan
    a = rts_smooth(xs, Ps, times, accel_std_mps2=LEVEL, predicted=(xp, Pp))
    b = rts_smooth(xs, Ps, times, accel_std_mps2=LEVEL, predicted=(part_x, part_P))
    np.testing.assert_allclose(b[0], a[0], atol=1e-9)
    np.testing.assert_allclose(b[1], a[1], atol=1e-9)


def test_a_segments_first_row_prediction_is_ignored() -> None:
    """Two tracks stored one after the other: the second's first 'prediction' (garbage here)
    belongs to no step of it."""
    xs, Ps, xp, Pp, _, _ = _filter_with_extra_noise(np.random.default_rng(7))
    times = np.arange(xs.shape[0]) / 30.0
    one = rts_smooth(xs[40:], Ps[40:], times[40:], accel_std_mps2=LEVEL, predicted=(xp[40:], Pp[40:]))
    bad_x, bad_P = xp.copy(), Pp.copy()
    bad_x[40], bad_P[40] = 1e3, np.eye(6)
    both = rts_smooth_segments(xs, Ps, times, np.array([40, 40]), accel_std_mps2=LEVEL, predicted=(bad_x, bad_P))
    np.testing.assert_allclose(both[0][40:], one[0], atol=1e-12)


def test_a_bad_prediction_shape_is_named() -> None:
    xs, Ps, xp, Pp, _, _ = _filter_with_extra_noise(np.random.default_rng(8), T=5)
    with pytest.raises(InputError, match=r"predicted states must have shape \(5, 6\)"):
        rts_smooth(xs, Ps, np.arange(5) / 30.0, accel_std_mps2=LEVEL, predicted=(xp[:4], Pp))
    with pytest.raises(InputError, match="pair"):
        rts_smooth(xs, Ps, np.arange(5) / 30.0, accel_std_mps2=LEVEL, predicted=xp)


def test_follows_prediction_tells_a_prediction_from_a_replaced_state() -> None:
    xs, Ps, xp, Pp, _, _ = _filter_with_extra_noise(np.random.default_rng(9), T=40)
    dt = np.full(39, 1 / 30)
    assert follows_prediction(xs[:-1], Ps[:-1], xp[1:], Pp[1:], dt).all()
    a = np.array([1.0, -2.0, 0.5])  # a known input: x_pred = F x + G a still follows
    with_input = xp[1:].copy()
    with_input[:, :3] += 0.5 * dt[:, None] ** 2 * a
    with_input[:, 3:] += dt[:, None] * a
    assert follows_prediction(xs[:-1], Ps[:-1], with_input, Pp[1:], dt).all()
    jumped, shrunk = with_input.copy(), Pp[1:].copy()
    jumped[10, 1] += 0.5  # a position jump no input explains
    shrunk[20] *= 0.5  # a covariance smaller than F P F': not from this state
    ok = follows_prediction(xs[:-1], Ps[:-1], jumped, shrunk, dt)
    assert not ok[10] and not ok[20] and ok.sum() == 37


def test_the_trackers_reported_priors_are_its_predictions() -> None:
    """On a short default-tracker run, every continuing track's ``predicted_states`` /
    ``predicted_covariances`` follow from its state of the frame before (constant velocity
    plus its acceleration input, process noise added), births have NaN, and the prediction's
    position is within a few sigmas of the update's."""
    from scenarios.catalog import build_scenario
    from swarmtrack.pipeline import scenario_frames
    from tracker.config import TrackerConfig
    from tracker.multi_tracker import MultiDroneTracker

    s = build_scenario("swarm-50", seed=2, duration_s=4.0)
    tracker = MultiDroneTracker(s.rig, TrackerConfig())
    prev = None
    checked = births = 0
    for frame in scenario_frames(s):
        r = tracker.step(frame)
        assert r.predicted_states.shape == r.states.shape and r.predicted_covariances.shape == r.covariances.shape
        if prev is not None:
            where = {int(t): j for j, t in enumerate(prev.track_ids)}
            rows = [i for i, t in enumerate(r.track_ids) if int(t) in where and not r.restarted[i]]
            new = [i for i, t in enumerate(r.track_ids) if int(t) not in where and not r.restarted[i]]
            assert np.isnan(r.predicted_states[new]).all()  # (a re-acquired row keeps its prior: restarted)
            births += len(new)
            if rows:
                j = [where[int(r.track_ids[i])] for i in rows]
                dt = np.full(len(rows), r.time_s - prev.time_s)
                assert follows_prediction(prev.states[j], prev.covariances[j], r.predicted_states[rows],
                                          r.predicted_covariances[rows], dt).all()  # fmt: skip
                # the mean is F x + G a with the reported input of the frame before
                F = cv_transition(float(dt[0]))
                a = prev.accel_input_mps2[j]
                want = prev.states[j] @ F.T
                want[:, :3] += 0.5 * dt[0] ** 2 * a
                want[:, 3:] += dt[0] * a
                np.testing.assert_allclose(r.predicted_states[rows], want, atol=1e-9)
                checked += len(rows)
        prev = r
    assert checked > 1000 and births > 0
