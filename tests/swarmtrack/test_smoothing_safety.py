"""``--smooth`` is safe (issue 16): spans cut at tracker restarts (flagged, or seen in a reported
prior that does not follow), the forward filter's own prediction and input used where the
results carry them, and no smoothed row far from its filtered one unwarned."""

from __future__ import annotations

import numpy as np
import pytest

from swarmtrack.analysis.smoothing import (
    MAX_DEPARTURE_SIGMA,
    WARN_DEPARTURE_SIGMA,
    SmoothingCollector,
    smoothed_tracks,
)
from tracker.motion import cv_process_noise, cv_transition
from tracker.smoother import rts_smooth
from tracker.types import FrameResult, TrackStatus


def _result(frame, time_s, states, P, *, restarted=None, level=None, accel_input=None, predicted=None) -> FrameResult:
    n = len(states)
    z = np.zeros(n)
    kw = dict(
        frame=frame,
        time_s=time_s,
        track_ids=np.arange(1, n + 1, dtype=np.int64),
        status=np.full(n, TrackStatus.CONFIRMED, np.int8),
        states=np.asarray(states, float),
        covariances=np.asarray(P, float),
        age_s=z,
        time_since_update_s=z,
        nis=z,
        nis_dof=np.zeros(n, np.int64),
        camera_masks=np.zeros(n, np.int64),
        accel_level_mps2=None if level is None else np.full(n, float(level)),
        restarted=np.zeros(n, bool) if restarted is None else np.asarray(restarted, bool),
        accel_input_mps2=None if accel_input is None else np.asarray(accel_input, float),
    )
    if predicted is not None:
        kw["predicted_states"], kw["predicted_covariances"] = (np.asarray(a, float) for a in predicted)
    return FrameResult(**kw)


def _line(times: np.ndarray, jump_at: int, jump_m: float) -> np.ndarray:
    """(T, 6) a 2 m/s flight along x whose position jumps by ``jump_m`` in y at row ``jump_at``."""
    x = np.zeros((times.size, 6))
    x[:, 0], x[:, 3] = 2.0 * times, 2.0
    x[jump_at:, 1] += jump_m
    return x


def test_a_restart_cuts_the_span() -> None:
    """A restarted track (same ID, fresh state) is smoothed as two spans: nothing of the new
    state is carried back into the old one. Before the cut, the jump pulled the old rows."""
    times = np.arange(40) / 30.0
    x = _line(times, 20, 4.0)
    P = np.broadcast_to(np.diag([0.01] * 3 + [0.04] * 3), (40, 6, 6)).copy()
    collector = SmoothingCollector()
    for k in range(40):
        collector.add(_result(k, times[k], x[k : k + 1], P[k : k + 1], restarted=[k == 20]))
    warnings: list[str] = []
    out = smoothed_tracks(collector, accel_std_mps2=1.0, on_warning=warnings.append)
    xa, _ = rts_smooth(x[:20], P[:20], times[:20], accel_std_mps2=1.0)
    xb, _ = rts_smooth(x[20:], P[20:], times[20:], accel_std_mps2=1.0)
    np.testing.assert_allclose(out["position"], np.concatenate([xa, xb])[:, :3], atol=1e-12)
    assert np.abs(out["position"][:20, 1]).max() < 1e-9
    assert warnings == []


def test_a_smoothed_row_never_leaves_its_filtered_one_by_more_than_k_sigma_unwarned() -> None:
    """A jump the tracker did not flag: the smoother's model is wrong there. The rows are held
    at k filtered sigmas, and one warning says how many."""
    times = np.arange(40) / 30.0
    x = _line(times, 20, 4.0)
    P = np.broadcast_to(np.diag([0.01] * 3 + [0.04] * 3), (40, 6, 6)).copy()
    collector = SmoothingCollector()
    for k in range(40):
        collector.add(_result(k, times[k], x[k : k + 1], P[k : k + 1]))
    warnings: list[str] = []
    out = smoothed_tracks(collector, accel_std_mps2=1.0, on_warning=warnings.append)
    delta = out["position"] - x[:, :3]
    d = np.sqrt(np.einsum("ri,rij,rj->r", delta, np.linalg.inv(P[:, :3, :3]), delta))
    k = MAX_DEPARTURE_SIGMA
    assert d.max() <= k + 1e-9
    held = out["departure_sigma"] > k
    assert held.sum() > 0 and np.allclose(d[held], k)
    far = int(np.sum(out["departure_sigma"] > max(k, WARN_DEPARTURE_SIGMA)))
    assert 0 < far <= held.sum()
    assert len(warnings) == 1 and f"{far} of 40 rows (1 tracks)" in warnings[0]
    assert f"{WARN_DEPARTURE_SIGMA:g} sigma" in warnings[0]
    np.testing.assert_allclose(out["covariance"][held], P[held, :3, :3])  # the filter's, where held


def test_a_consistent_record_is_not_held(capsys) -> None:
    """States that follow the smoother's model exactly: nothing held, nothing printed."""
    times = np.arange(30) / 30.0
    x = _line(times, 30, 0.0)
    P = np.broadcast_to(np.diag([0.01] * 3 + [0.04] * 3), (30, 6, 6)).copy()
    collector = SmoothingCollector()
    for k in range(30):
        collector.add(_result(k, times[k], x[k : k + 1], P[k : k + 1]))
    out = smoothed_tracks(collector, accel_std_mps2=1.0)
    np.testing.assert_allclose(out["position"], x[:, :3], atol=1e-9)
    assert capsys.readouterr().err == ""


def test_the_filters_own_input_is_used_where_the_results_carry_it() -> None:
    """States built exactly by ``x_{k+1} = F x_k + G a_k`` with a changing input: given that
    input, the RTS smoother leaves them (they are already consistent); the windowed estimate
    of the input (a smoothed version of it) would move them."""
    rng = np.random.default_rng(7)
    T = 60
    times = np.arange(T) / 30.0
    a = np.stack([3.0 * np.sin(4.0 * times), rng.normal(0, 2.0, T), np.zeros(T)], axis=1)
    x = np.zeros((T, 6))
    x[0, 3:] = [1.0, 0.0, 0.5]
    for k in range(T - 1):
        dt = times[k + 1] - times[k]
        x[k + 1] = cv_transition(dt) @ x[k]
        x[k + 1, :3] += 0.5 * dt * dt * a[k]
        x[k + 1, 3:] += dt * a[k]
    P = np.broadcast_to(np.diag([0.01] * 3 + [0.04] * 3), (T, 6, 6)).copy()

    def smooth(with_input: bool) -> np.ndarray:
        collector = SmoothingCollector()
        for k in range(T):
            collector.add(
                _result(
                    k, times[k], x[k : k + 1], P[k : k + 1], level=0.5, accel_input=a[k : k + 1] if with_input else None
                )
            )
        return smoothed_tracks(collector, accel_std_mps2=0.5, on_warning=lambda _: None)["position"]

    np.testing.assert_allclose(smooth(True), x[:, :3], atol=1e-9)
    assert np.abs(smooth(False) - x[:, :3]).max() > 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("name, seed", [("maneuver", 1), ("maneuver", 2), ("maneuver", 3), ("swarm-50", 1)])
def test_smoothing_is_no_worse_than_the_default_causal_tracker(name: str, seed: int) -> None:
    """Issue 16's targets against the default tracker: MOTA and ID switches with ``--smooth``
    no worse than without (benchmarks/bench_smoothing.py prints the figures)."""
    from scenarios.catalog import build_scenario
    from scenarios.metrics import evaluate
    from swarmtrack.pipeline import collect_tracks, scenario_frames
    from tracker.config import TrackerConfig
    from tracker.multi_tracker import MultiDroneTracker

    s = build_scenario(name, seed=seed)
    config = TrackerConfig()
    tracker, collector, results = MultiDroneTracker(s.rig, config), SmoothingCollector(), []
    for frame in scenario_frames(s):
        r = tracker.step(frame)
        collector.add(r)
        results.append(r)
    centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
    causal = evaluate(s.truth, collect_tracks(results), origin_world=centre)
    smooth = evaluate(
        s.truth,
        smoothed_tracks(collector, accel_std_mps2=config.accel_std_mps2, on_warning=lambda _: None),
        origin_world=centre,
    )
    assert smooth.mota >= causal.mota and smooth.num_switches <= causal.num_switches
    assert smooth.position_rmse_m < causal.position_rmse_m


def _noisy_record(times: np.ndarray, extra_from: int, extra_to: int):
    """A consistent 1-track record (a Kalman filter of a 2 m/s flight, positions measured at
    5 cm) whose steps ``extra_from``..``extra_to`` had extra process noise along y: filtered
    states, covariances, and the predictions into each row (NaN for the first)."""
    rng = np.random.default_rng(11)
    T = times.size
    Hm = np.hstack([np.eye(3), np.zeros((3, 3))])
    x, P = np.array([0.0, 0.0, 10.0, 2.0, 0.0, 0.0]), np.diag([0.0025] * 3 + [0.04] * 3)
    xs, Ps, xp, Pp = np.zeros((T, 6)), np.zeros((T, 6, 6)), np.full((T, 6), np.nan), np.full((T, 6, 6), np.nan)
    for k in range(T):
        if k:
            dt = times[k] - times[k - 1]
            F, Q = cv_transition(dt), cv_process_noise(dt, 1.0)
            if extra_from <= k <= extra_to:
                Q = Q + np.diag([0, dt**3 / 3, 0, 0, dt, 0]) * 25.0
            x, P = F @ x, F @ P @ F.T + Q
            xp[k], Pp[k] = x, P
        z = np.array([2.0 * times[k], 0.3 * np.sin(3 * times[k]) * (extra_from <= k <= extra_to), 10.0])
        S = Hm @ P @ Hm.T + 0.0025 * np.eye(3)
        K = P @ Hm.T @ np.linalg.inv(S)
        x, P = x + K @ (z + rng.normal(0, 0.05, 3) - Hm @ x), (np.eye(6) - K @ Hm) @ P
        xs[k], Ps[k] = x, P
    return xs, Ps, xp, Pp


def test_the_filters_reported_priors_are_its_model() -> None:
    """Rows that carry the filter's prior are smoothed with it: the extra noise of some steps
    (as the tracker's line-of-sight noise) is the filter's, though no level shows it."""
    times = np.arange(60) / 30.0
    xs, Ps, xp, Pp = _noisy_record(times, 20, 40)
    want, _ = rts_smooth(xs, Ps, times, accel_std_mps2=1.0, predicted=(xp, Pp))
    level_only, _ = rts_smooth(xs, Ps, times, accel_std_mps2=1.0)

    def smooth(with_prior: bool) -> np.ndarray:
        collector = SmoothingCollector()
        for k in range(times.size):
            pred = (xp[k : k + 1], Pp[k : k + 1]) if with_prior else None
            collector.add(
                _result(
                    k, times[k], xs[k : k + 1], Ps[k : k + 1], level=1.0, accel_input=np.zeros((1, 3)), predicted=pred
                )
            )
        return smoothed_tracks(collector, accel_std_mps2=1.0, max_departure_sigma=np.inf, on_warning=lambda _: None)

    np.testing.assert_allclose(smooth(True)["position"], want[:, :3], atol=1e-9)
    np.testing.assert_allclose(smooth(False)["position"], level_only[:, :3], atol=1e-9)
    assert np.abs(want - level_only).max() > 1e-3


def test_a_prior_that_does_not_follow_cuts_the_span_with_a_warning() -> None:
    """A state replaced between two frames without the restart flag: the reported prior of the
    next frame is the prediction of the new state, not of the reported one. The span is cut
    there (as a flagged restart would cut it) and one warning says so."""
    times = np.arange(40) / 30.0
    xs, Ps, xp, Pp = _noisy_record(times, 99, 99)
    xs_jump, xp_jump = xs.copy(), xp.copy()
    xs_jump[20:, 1] += 4.0  # from row 20 on the track is another filter's
    xp_jump[21:, 1] += 4.0  # its predictions too; the prior of row 20 still follows row 19
    xp_jump[20, 1] += 4.0  # ... unless the state was replaced before row 20's update
    collector = SmoothingCollector()
    for k in range(40):
        collector.add(_result(k, times[k], xs_jump[k : k + 1], Ps[k : k + 1], level=1.0, accel_input=np.zeros((1, 3)),
                              predicted=(xp_jump[k : k + 1], Pp[k : k + 1])))  # fmt: skip
    warnings: list[str] = []
    out = smoothed_tracks(collector, accel_std_mps2=1.0, on_warning=warnings.append)
    a, _ = rts_smooth(xs_jump[:20], Ps[:20], times[:20], accel_std_mps2=1.0, predicted=(xp_jump[:20], Pp[:20]))
    b, _ = rts_smooth(xs_jump[20:], Ps[20:], times[20:], accel_std_mps2=1.0, predicted=(xp_jump[20:], Pp[20:]))
    np.testing.assert_allclose(out["position"], np.concatenate([a, b])[:, :3], atol=1e-9)
    assert any("1 steps of 1 tracks" in w and "did not follow" in w for w in warnings)


def test_the_imms_combined_priors_are_followed_and_smoothed() -> None:
    """``--motion imm``: the combined prediction of its two models follows the state before
    (no span cut, no warning that it did not) and smoothing it keeps MOTA and ID switches and
    lowers the RMSE (maneuver seed 1, 6 s: measured 0.16 -> 0.08 m over the full 10 s)."""
    from scenarios.catalog import build_scenario
    from scenarios.metrics import evaluate
    from swarmtrack.pipeline import collect_tracks, scenario_frames
    from tracker.config import TrackerConfig
    from tracker.multi_tracker import MultiDroneTracker

    s = build_scenario("maneuver", seed=1, duration_s=6.0)
    config = TrackerConfig(motion="imm")
    tracker, collector, results = MultiDroneTracker(s.rig, config), SmoothingCollector(), []
    for frame in scenario_frames(s):
        r = tracker.step(frame)
        collector.add(r)
        results.append(r)
    warnings: list[str] = []
    smooth = smoothed_tracks(collector, accel_std_mps2=config.accel_std_mps2, on_warning=warnings.append)
    assert not any("did not follow" in w for w in warnings), warnings
    centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
    causal = evaluate(s.truth, collect_tracks(results), origin_world=centre)
    smoothed = evaluate(s.truth, smooth, origin_world=centre)
    assert smoothed.mota >= causal.mota and smoothed.num_switches <= causal.num_switches
    assert smoothed.position_rmse_m < 0.8 * causal.position_rmse_m
