"""Behaviour of MultiDroneTracker on small hand-built sequences (noise-controlled, seeded)."""

from __future__ import annotations

import numpy as np
import pytest

from geometry.builders import parallel_stereo_rig
from geometry.errors import InputError
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections, TrackStatus

RIG = parallel_stereo_rig(baseline_m=1.0, focal_px=960.0, width=1920, height=1080)


def _frame(
    k: int,
    t: float,
    positions: np.ndarray,
    rng: np.random.Generator,
    *,
    sigma: float = 0.5,
    hide: dict[str, np.ndarray] | None = None,
    cameras=("left", "right"),
) -> FrameDetections:
    views = {}
    for name in cameras:
        cam = RIG.camera(name)
        keep = cam.is_visible(positions)
        if hide and name in hide:
            keep &= ~hide[name]
        px = cam.project(positions[keep]) + rng.normal(0.0, sigma, (int(keep.sum()), 2))
        views[name] = CameraDetections(px, np.full((px.shape[0], 2), 8.0), np.ones(px.shape[0]))
    return FrameDetections(frame=k, time_s=t, views=views)


def _line_flight(n: int = 3, seconds: float = 4.0, fps: float = 30.0):
    p0 = np.column_stack([np.linspace(-3, 3, n), np.full(n, 12.0), np.linspace(-1, 1, n)])
    v = np.tile([0.5, 0.3, 0.0], (n, 1))
    times = np.arange(int(seconds * fps)) / fps
    return [(t, p0 + v * t) for t in times], v


def _nearest_ids(result, truth_positions):
    rep = result.reported()
    d = np.linalg.norm(result.states[rep, None, :3] - truth_positions[None], axis=2)
    return result.track_ids[rep][d.argmin(axis=0)], d.min(axis=0)


def test_tracks_are_confirmed_after_m_of_n_and_follow_the_drones():
    rng = np.random.default_rng(0)
    cfg = TrackerConfig(pixel_sigma_px=0.5, confirm_hits=3, confirm_window=5)
    tracker = MultiDroneTracker(RIG, cfg)
    flight, v = _line_flight()
    results = [tracker.step(_frame(k, t, p, rng)) for k, (t, p) in enumerate(flight)]
    assert not results[1].reported().any()  # 2 stereo hits: still tentative
    assert results[2].reported().sum() == 3  # the third hit confirms
    ids, dist = _nearest_ids(results[-1], flight[-1][1])
    assert len(set(ids.tolist())) == 3 and np.all(dist < 0.3)
    for r in results[10:]:  # the same three IDs throughout
        assert set(r.track_ids[r.reported()].tolist()) == set(ids.tolist())
    vel = results[-1].states[results[-1].reported(), 3:]
    assert np.allclose(vel, v[0], atol=0.25)


def test_one_camera_keeps_a_confirmed_track_alive_with_its_id():
    rng = np.random.default_rng(1)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5, max_coast_secs=0.5))
    flight, _ = _line_flight(n=2, seconds=5.0)
    hidden = np.array([True, False])
    ids_before = None
    for k, (t, p) in enumerate(flight):
        gap = 1.5 <= t < 3.5  # 2 s without the right camera for drone 0: longer than max_coast
        r = tracker.step(_frame(k, t, p, rng, hide={"right": hidden} if gap else None))
        ids, dist = _nearest_ids(r, p) if r.reported().sum() == 2 else (None, None)
        if t < 1.5 and ids is not None:
            ids_before = ids
        if gap and t > 1.6:
            assert ids is not None and np.array_equal(ids, ids_before), f"t={t:.2f}: IDs changed"
            assert dist[0] < 1.0
            row = np.flatnonzero(r.track_ids == ids[0])[0]
            assert r.status[row] == TrackStatus.CONFIRMED and r.camera_masks[row] == 0b01  # left only
    assert ids_before is not None


def test_time_comes_from_timestamps_not_frame_counts():
    """A track coasts by seconds: two frames 2 s apart retire it; 60 fast frames of 0.5 s do not."""
    rng = np.random.default_rng(2)
    flight, _ = _line_flight(n=1, seconds=1.0)
    cfg = TrackerConfig(pixel_sigma_px=0.5, max_coast_secs=1.0, reacquire_secs=0.0)

    slow = MultiDroneTracker(RIG, cfg)
    for k, (t, p) in enumerate(flight):
        slow.step(_frame(k, t, p, rng))
    last_t = flight[-1][0]
    empty = {"left": CameraDetections.empty(), "right": CameraDetections.empty()}
    r = slow.step(FrameDetections(frame=len(flight), time_s=last_t + 2.0, views=empty))
    assert r.reported().sum() == 0
    assert any(e.kind == "deleted" for e in r.events)

    fast = MultiDroneTracker(RIG, cfg)
    for k, (t, p) in enumerate(flight):
        fast.step(_frame(k, t, p, rng))
    for j in range(60):  # 60 empty frames within 0.5 s
        r = fast.step(FrameDetections(frame=len(flight) + j, time_s=last_t + 0.5 * (j + 1) / 60, views=empty))
    assert r.reported().sum() == 1 and r.status[r.reported()][0] == TrackStatus.COASTING


def test_ids_are_never_reused():
    rng = np.random.default_rng(3)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5, max_coast_secs=0.2, reacquire_secs=0.0))
    seen: list[int] = []
    t = 0.0
    for burst in range(3):  # a drone appears, vanishes long enough to be deleted, appears elsewhere
        p = np.array([[burst - 1.0, 10.0 + 3 * burst, 0.0]])
        for k in range(10):
            r = tracker.step(_frame(100 * burst + k, t, p, rng))
            t += 1 / 30
        seen.extend(r.track_ids[r.reported()].tolist())
        t += 1.0
    assert len(seen) == 3 and len(set(seen)) == 3 and seen == sorted(seen)


def test_frames_may_hold_only_some_cameras():
    rng = np.random.default_rng(4)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    flight, _ = _line_flight(n=2, seconds=2.0)
    for k, (t, p) in enumerate(flight):
        # the right camera runs at half the rate: every other frame has only the left view
        cams = ("left", "right") if k % 2 == 0 else ("left",)
        r = tracker.step(_frame(k, t, p, rng, cameras=cams))
    ids, dist = _nearest_ids(r, flight[-1][1])
    assert len(set(ids.tolist())) == 2 and np.all(dist < 0.5)


def test_backwards_time_and_unknown_camera_are_input_errors():
    rng = np.random.default_rng(5)
    tracker = MultiDroneTracker(RIG)
    p = np.array([[0.0, 10.0, 0.0]])
    tracker.step(_frame(0, 1.0, p, rng))
    with pytest.raises(InputError, match="before the previous frame"):
        tracker.step(_frame(1, 0.5, p, rng))
    bad = FrameDetections(frame=2, time_s=2.0, views={"middle": CameraDetections.empty()})
    with pytest.raises(InputError, match="unknown camera 'middle'"):
        tracker.step(bad)


def test_empty_frames_and_an_empty_start_are_fine():
    tracker = MultiDroneTracker(RIG)
    r = tracker.step(FrameDetections(frame=0, time_s=0.0, views={}))
    assert r.track_ids.size == 0 and r.states.shape == (0, 6) and r.covariances.shape == (0, 6, 6)


def test_reacquired_track_keeps_its_id():
    """A drone leaving the view and coming back where predicted gets its old ID back."""
    rng = np.random.default_rng(6)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5, max_coast_secs=0.3, reacquire_secs=5.0))
    v = np.array([1.0, 0.0, 0.0])
    first_id = None
    for k in range(150):
        t = k / 30
        p = np.array([[-2.0, 15.0, 0.0]]) + v * t
        hide = {"left": np.array([1.0 <= t < 2.0]), "right": np.array([1.0 <= t < 2.0])}  # 1 s unseen
        r = tracker.step(_frame(k, t, p, rng, hide=hide))
        if k == 25:
            first_id = int(r.track_ids[r.reported()][0])
    assert first_id is not None
    assert r.track_ids[r.reported()].tolist() == [first_id]


def test_covariances_stay_symmetric_positive_definite():
    rng = np.random.default_rng(7)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    flight, _ = _line_flight(n=4, seconds=3.0)
    for k, (t, p) in enumerate(flight):
        hide = {"right": rng.random(4) < 0.3, "left": rng.random(4) < 0.1}
        r = tracker.step(_frame(k, t, p, rng, hide=hide))
        P = r.covariances
        assert np.allclose(P, np.swapaxes(P, 1, 2), atol=1e-12)
        if P.shape[0]:
            assert np.linalg.eigvalsh(P).min() > 0


def test_rig_projector_matches_each_camera():
    """The batched projection used for association equals Camera.project_ideal_jacobian."""
    from geometry.builders import look_at_camera
    from geometry.rig import Rig
    from tracker.measurement import RigProjector as _RigProjector

    cams = [
        look_at_camera(f"c{i}", p, (0.0, 30.0, 2.0), focal_px=f, width=1280, height=720)
        for i, (p, f) in enumerate([((-4, 0, 0), 900.0), ((5, 1, 2), 1100.0), ((0, -2, 6), 1400.0)])
    ]
    rig = Rig(tuple(cams))
    pts = np.random.default_rng(8).uniform([-10, 10, -3], [10, 60, 8], (25, 3))
    uv, J, z = _RigProjector(rig.cameras).project([2, 0], pts)
    for k, v in enumerate([2, 0]):
        uv_c, J_c, z_c = rig.cameras[v].project_ideal_jacobian(pts)
        assert np.allclose(uv[k], uv_c, atol=1e-9) and np.allclose(J[k], J_c, atol=1e-12) and np.allclose(z[k], z_c)


def test_adaptive_process_noise_rises_on_a_manoeuvre_and_decays_after():
    rng = np.random.default_rng(9)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    levels: dict[float, float] = {}
    ids_seen: list[int] = []
    p, v = np.array([0.0, 12.0, 0.0]), np.array([0.5, 0.0, 0.0])
    for k in range(180):
        t = k / 30
        # a 0.5 s, 8 m/s² climb braked back to a hover: the drone stays in view
        a = (
            np.array([0.0, 0.0, 8.0])
            if 2.0 <= t < 2.5
            else np.array([0.0, 0.0, -8.0])
            if 2.5 <= t < 3.0
            else np.zeros(3)
        )
        v = v + a / 30
        p = p + v / 30
        r = tracker.step(_frame(k, t, p[None], rng, sigma=0.5))
        ids_seen.extend(r.track_ids[r.reported()].tolist())
        if len(tracker.state.tracks):
            levels[round(t, 3)] = float(tracker.state.tracks.q_scale.max())
    calm_before = min(levels[round(k / 30, 3)] for k in range(40, 60))
    during = max(levels[round(k / 30, 3)] for k in range(60, 90))
    calm_after = levels[round(179 / 30, 3)]
    assert len(set(ids_seen)) == 1  # one track through the manoeuvre
    assert calm_before < 1.5
    assert during > 2.0  # the level went up while the drone accelerated
    assert calm_after < 1.5  # and came back down


def test_fixed_process_noise_when_adaptation_is_off():
    rng = np.random.default_rng(10)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5, adaptive_max_scale=1.0))
    p = np.array([[0.0, 12.0, 0.0]])
    for k in range(60):
        p = p + np.array([[0.0, 0.0, 0.4 * (k > 30)]])  # a jump-like manoeuvre
        tracker.step(_frame(k, k / 30, p, rng, sigma=0.5))
    assert np.all(tracker.state.tracks.q_scale == 1.0)


def _circle_flight(
    cfg: TrackerConfig,
    *,
    range_m: float,
    radius_m: float,
    speed_mps: float,
    frames: int,
    settle_s: float,
    seed: int,
    probe,
) -> tuple[float, list]:
    """A drone circling at ``range_m`` (coordinated turn, σ = 0.5 px): RMS position error after
    ``settle_s`` and ``probe(tracker, t, w)`` sampled on those frames."""
    rng = np.random.default_rng(seed)
    tracker = MultiDroneTracker(RIG, cfg)
    centre, w = np.array([0.0, range_m, 0.0]), speed_mps / radius_m
    errs, probes = [], []
    for k in range(frames):
        t = k / 30
        p = centre + radius_m * np.array([np.cos(w * t), np.sin(w * t), 0.0])
        r = tracker.step(_frame(k, t, p[None], rng, sigma=0.5))
        if t > settle_s and r.reported().any():
            errs.append(np.linalg.norm(r.states[r.reported()][0, :3] - p))
            probes.append(probe(tracker, t, w))
    return float(np.sqrt(np.mean(np.square(errs)))), probes


def test_a_steady_turn_is_tracked_without_lag_by_the_acceleration_estimate():
    # A 20 m-range coordinated turn (|a| = 3 m/s²): the acceleration input follows the
    # centripetal acceleration, and with it fed into the prediction the error is smaller
    # than with the estimate off.
    def accel(tracker, t, w):  # (estimate, truth)
        return tracker.state.tracks.accel_in_mps2[0].copy(), -3.0 * w * w * np.array(
            [np.cos(w * t), np.sin(w * t), 0.0]
        )

    kw = dict(range_m=20.0, radius_m=3.0, speed_mps=3.0, frames=240, settle_s=3.0, seed=21, probe=accel)
    on, probes = _circle_flight(TrackerConfig(pixel_sigma_px=0.5), **kw)
    off, _ = _circle_flight(TrackerConfig(pixel_sigma_px=0.5, accel_tau_s=0.0), **kw)
    a_est, a_true = probes[-1]
    assert np.linalg.norm(a_est - a_true) < 0.4 * np.linalg.norm(a_true)
    assert on < off


def test_a_far_turn_is_predicted_by_its_turn_rate():
    # A coordinated turn at 30 m, where range is 30x noisier than cross-range: the
    # acceleration samples along the line of sight are mostly noise, but the turn rate is read
    # off the cross-range motion and the input turns with the velocity. The estimated rate
    # matches the truth, and the error is smaller than with the turn rate off.
    def rate(tracker, t, w):
        return float(tracker.state.tracks.turn_rate[0]) / w

    kw = dict(range_m=30.0, radius_m=6.0, speed_mps=4.0, frames=360, settle_s=4.0, seed=17, probe=rate)
    on, rates = _circle_flight(TrackerConfig(pixel_sigma_px=0.5), **kw)
    off, rates_off = _circle_flight(TrackerConfig(pixel_sigma_px=0.5, turn_tau_s=0.0), **kw)
    assert np.median(rates) == pytest.approx(1.0, abs=0.15) and np.median(rates_off) == 0.0
    assert on < 0.85 * off


def test_one_camera_grows_the_range_at_the_one_view_level_and_keeps_the_manoeuvre_level_across():
    # A confirmed track with a raised manoeuvre level, predicted after a one-camera update: its
    # velocity variance grows at least at the raised level in every direction, and along that
    # camera's line of sight (the unobserved range rate) by the one-view level on top.
    cfg = TrackerConfig(pixel_sigma_px=0.5)

    def growth(cameras):
        rng = np.random.default_rng(5)
        tracker = MultiDroneTracker(RIG, cfg)
        p = np.array([[1.0, 15.0, 0.5]])
        for k in range(30):
            tracker.step(_frame(k, k / 30, p, rng))
        tracker.step(_frame(30, 30 / 30, p, rng, cameras=cameras))
        tracker.state.tracks = tracker.state.tracks.with_(q_scale=np.full(1, 6.0))
        P0 = tracker.state.tracks.P[0].copy()
        tracker.step(FrameDetections(frame=31, time_s=31 / 30, views={}))  # predict only
        los = p[0] - RIG.camera("left").center_world
        los /= np.linalg.norm(los)
        dP = tracker.state.tracks.P[0, 3:, 3:] - P0[3:, 3:]
        return np.linalg.eigvalsh(dP), float(los @ dP @ los)

    raised = (6.0 * cfg.accel_std_mps2 / 30) ** 2  # velocity variance one raised step adds
    eig_one, along_one = growth(("left",))
    eig_two, along_two = growth(("left", "right"))
    assert np.all(eig_two > 0.9 * raised) and np.all(eig_one > 0.9 * raised)
    assert along_two < 1.1 * raised  # two views: no extra along any ray
    assert along_one > along_two + 0.8 * (cfg.one_view_accel_mps2 / 30) ** 2 - raised


def _los_jump_flight(jump_m: float):
    """A drone at 12 m whose left detection is hidden for frames 30-39 while it manoeuvres: a
    2 g swerve sideways (which the one camera left sees) and ``jump_m`` along that camera's
    line of sight (which it cannot see)."""
    right = RIG.camera("right").center_world
    p_start = np.array([0.5, 12.0, 0.2])
    los = (p_start - right) / np.linalg.norm(p_start - right)
    side = np.cross(los, [0.0, 0.0, 1.0])
    frames = []
    for k in range(60):
        u = np.clip((k - 30) / 10.0, 0.0, 1.0)
        p = p_start + los * jump_m * u + side * 1.0 * u * u
        frames.append((k, k / 30, p[None], {"left": np.array([30 <= k < 40])}))
    return frames


def test_a_track_that_lost_its_second_view_gets_it_back():
    # While only the right camera updates the track, the drone swerves and moves 3 m in range:
    # when the left detection returns it is far outside the track's left gate. The track's
    # raised manoeuvre level says its range may have drifted, and the repeated epipolar match
    # of the free left detection with its right one restores the view, same ID. (Known noise:
    # the restore test keys on the manoeuvre level, which a noise estimate a few percent off
    # moves across its threshold in this staged 5 g jump.)
    rng = np.random.default_rng(3)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5, pixel_noise="fixed"))
    results, truth = [], []
    for k, t, p, hide in _los_jump_flight(3.0):
        results.append(tracker.step(_frame(k, t, p, rng, hide=hide if hide["left"][0] else None)))
        truth.append(p[0])
    ids_before, _ = _nearest_ids(results[29], truth[29][None])
    for r, p in zip(results[50:], truth[50:]):
        rep = r.reported()
        assert r.track_ids[rep].tolist() == ids_before.tolist()  # one track, the same ID
        assert r.camera_masks[rep][0] == 0b11  # both views again
        assert np.linalg.norm(r.states[rep][0, :3] - p) < 0.3


def test_forecast_levels_follow_the_manoeuvre_level():
    # FrameResult.accel_level_mps2 is what a forecast should use: the calm level for a calm
    # stereo track, the raised one while it manoeuvres, whether two cameras update it or one
    # (then its range grows at the one-view level on top, along that camera's ray only).
    rng = np.random.default_rng(8)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5, accel_tau_s=0.0))
    p = np.array([[1.0, 15.0, 0.5]])
    for k in range(30):
        r = tracker.step(_frame(k, k / 30, p, rng))
    level = float(r.accel_level_mps2[r.reported()][0])
    calm = TrackerConfig().accel_std_mps2
    assert level == pytest.approx(calm * float(tracker.state.tracks.q_scale[0]))
    tracker.state.tracks = tracker.state.tracks.with_(q_scale=np.full(1, 6.0))
    r = tracker.step(FrameDetections(frame=30, time_s=1.0, views={}))
    assert float(r.accel_level_mps2[0]) == pytest.approx(6.0 * calm)
    tracker.state.tracks = tracker.state.tracks.with_(q_scale=np.full(1, 6.0), last_views=np.full(1, 0b01))
    r = tracker.step(FrameDetections(frame=31, time_s=31 / 30, views={}))
    assert float(r.accel_level_mps2[0]) == pytest.approx(6.0 * calm)


@pytest.mark.parametrize("steady", [False, True])
def test_something_on_the_epipolar_line_does_not_move_a_calm_single_view_track(steady: bool):
    # The drone's left view is hidden for 2 s while something else sits on the right
    # detection's epipolar line at another range: for one frame (clutter; one fit is no
    # evidence) or frame after frame (another object, an untracked drone; a lost view is
    # sought only for a track whose manoeuvre level shows it may have drifted in range).
    rng = np.random.default_rng(6 if steady else 4)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    p = np.array([[0.5, 12.0, 0.2]])
    for k in range(30):
        tracker.step(_frame(k, k / 30, p, rng))
    right_ray = p[0] - RIG.camera("right").center_world
    other = RIG.camera("left").project((RIG.camera("right").center_world + right_ray * 1.3)[None])  # ~4 m on
    for k in range(30, 90):
        f = _frame(k, k / 30, p, rng, hide={"left": np.array([True])})
        if steady or k == 40:
            f.views["left"] = CameraDetections(other + rng.normal(0.0, 0.5, (1, 2)), np.full((1, 2), 8.0), np.ones(1))
        r = tracker.step(f)
        rep = r.reported()
        assert rep.sum() == 1
        assert np.linalg.norm(r.states[rep][0, :3] - p[0]) < 0.5


def _async_flight_errors(with_times: bool, *, offset_s: float = 0.015, seed: int = 11) -> float:
    """Median position error (m) of a 15 m/s drone at ~20 m whose right image is exposed
    ``offset_s`` after the frame time (the detections say so in ``obs_time_s`` or not)."""
    rng = np.random.default_rng(seed)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    p0, v = np.array([-6.0, 20.0, 0.5]), np.array([15.0, 0.0, 0.0])
    errors = []
    for k in range(24):
        t = k / 30
        views = {}
        for name, dt in (("left", 0.0), ("right", offset_s)):
            p = (p0 + v * (t + dt))[None]
            px = RIG.camera(name).project(p) + rng.normal(0.0, 0.5, (1, 2))
            obs = np.array([t + dt]) if with_times else None
            views[name] = CameraDetections(px, np.zeros((1, 2)), np.ones(1), obs_time_s=obs)
        r = tracker.step(FrameDetections(k, t, views))
        rep = r.reported()
        if k >= 10 and rep.sum() == 1:
            errors.append(np.linalg.norm(r.states[rep][0, :3] - (p0 + v * t)))
    assert len(errors) >= 10
    return float(np.median(errors))


def test_each_image_updates_the_track_at_its_own_exposure_time():
    # 15 ms of skew at 15 m/s is 22 cm of motion: on a 1 m baseline at 20 m it shows as a large
    # range error unless each detection is predicted at its own time.
    assert _async_flight_errors(True) < 0.5
    assert _async_flight_errors(False) > 3 * _async_flight_errors(True)


def test_a_camera_clock_offset_in_the_rig_is_applied():
    from dataclasses import replace as dc_replace

    from geometry.rig import Rig

    rig = Rig(cameras=(RIG.camera("left"), dc_replace(RIG.camera("right"), time_offset_s=0.02)))
    tracker = MultiDroneTracker(rig, TrackerConfig())
    frame = FrameDetections(
        0,
        1.0,
        {
            "left": CameraDetections.empty(),
            "right": CameraDetections(np.array([[900.0, 500.0]]), np.zeros((1, 2)), np.ones(1)),
        },
    )
    tracker.step(frame)
    assert tracker.state.det_shift[1].tolist() == [pytest.approx(0.02)]


def test_point_detections_track_as_well_as_boxes():
    # The same flight with boxes and with w = h = 0 (hand-placed points, a point detector):
    # the size cues switch off, they must not turn wrong.
    from dataclasses import replace as dc_replace

    from scenarios.catalog import build_scenario
    from scenarios.metrics import evaluate
    from swarmtrack.pipeline import collect_tracks, frames_from_table

    s = build_scenario("maneuver", seed=2, duration_s=8.0)
    scores = {}
    for kind, det in (
        ("boxes", s.detections),
        ("points", dc_replace(s.detections, sizes_px=np.zeros_like(s.detections.sizes_px))),
    ):
        frames = frames_from_table(
            s.rig, det, n_frames=s.meta["n_frames"], fps=s.meta["params"]["fps"], dropped=s.meta["dropped_frames"]
        )
        tracker = MultiDroneTracker(s.rig, TrackerConfig())
        scores[kind] = evaluate(s.truth, collect_tracks(tracker.step(f) for f in frames))
    assert scores["points"].num_switches <= scores["boxes"].num_switches
    assert scores["points"].mota >= scores["boxes"].mota - 0.01
    assert scores["points"].mota > 0.9


def test_one_view_streaks_count_updates_not_frames_on_a_mixed_rate_rig():
    # The left camera delivers every other frame (half the common clock's rate), the right one
    # every frame but without the drone: the track's one-view streak must grow with each left
    # update, not restart on the frames the left camera does not deliver.
    rng = np.random.default_rng(12)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    p = np.array([[0.5, 12.0, 0.2]])
    for k in range(20):
        tracker.step(_frame(k, k / 60, p, rng))
    streaks = []
    for k in range(20, 40):
        f = _frame(k, k / 60, p, rng, hide={"right": np.array([True])})
        if k % 2:
            del f.views["left"]  # no left image this tick
        tracker.step(f)
        streaks.append(int(tracker.state.tracks.single_streak[0]))
    assert streaks[-1] == 10  # one per left update
    assert all(b >= a for a, b in zip(streaks, streaks[1:]))


def test_restart_flag_marks_reacquisitions_and_only_them_on_a_clean_flight():
    """``FrameResult.restarted`` is set on the frame an old ID takes over a new track's state,
    and nowhere on a drone tracked continuously."""
    rng = np.random.default_rng(6)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5, max_coast_secs=0.3, reacquire_secs=5.0))
    v = np.array([1.0, 0.0, 0.0])
    flagged, reacquired = set(), set()
    for k in range(150):
        t = k / 30
        p = np.array([[-2.0, 15.0, 0.0]]) + v * t
        hide = {"left": np.array([1.0 <= t < 2.0]), "right": np.array([1.0 <= t < 2.0])}
        r = tracker.step(_frame(k, t, p, rng, hide=hide))
        assert r.restarted.shape == r.track_ids.shape and r.restarted.dtype == bool
        flagged |= {(k, int(i)) for i in r.track_ids[r.restarted]}
        reacquired |= {(k, e.track_id) for e in r.events if e.kind == "reacquired"}
    assert reacquired, "the flight should contain a re-acquisition"
    assert flagged == reacquired

    continuous = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    flight, _ = _line_flight(n=3, seconds=2.0)
    for k, (t, p) in enumerate(flight):
        assert not continuous.step(_frame(k, t, p, rng)).restarted.any()
