"""The coordinated-turn mean used to predict dormant tracks: exact on a circle."""

from __future__ import annotations

import numpy as np

from tracker.prediction import turning_means


def test_turning_means_follow_the_circle_and_fall_back_to_a_straight_line() -> None:
    w, v, dt = 0.4, 6.0, 2.5  # rad/s, m/s, s
    # on a circle of radius v / w about the origin, counter-clockwise, starting at (v/w, 0)
    x = np.array([[v / w, 0.0, 10.0, 0.0, v, 0.5], [1.0, 2.0, 3.0, 1.0, -1.0, 0.0]])
    out = turning_means(x, np.array([w, 0.0]), np.array([dt, dt]))
    a = w * dt
    np.testing.assert_allclose(
        out[0], [v / w * np.cos(a), v / w * np.sin(a), 10.0 + 0.5 * dt, -v * np.sin(a), v * np.cos(a), 0.5], atol=1e-12
    )
    np.testing.assert_allclose(out[1], [1.0 + dt, 2.0 - dt, 3.0, 1.0, -1.0, 0.0], atol=1e-12)


def _one_view_range_std(fps: float, seconds_one_view: float) -> tuple[float, float, float]:
    """A drone at 40 m crossing at 8 m/s, seen by both cameras for 2 s, then by the left one
    alone: (range std, range-rate std along the left camera's ray, the track's |v|) at the end."""
    from geometry.builders import parallel_stereo_rig
    from tracker.config import TrackerConfig
    from tracker.multi_tracker import MultiDroneTracker
    from tracker.types import CameraDetections, FrameDetections

    rig = parallel_stereo_rig(baseline_m=2.0, focal_px=1200.0, width=1920, height=1080)
    rng = np.random.default_rng(3)
    tracker = MultiDroneTracker(rig, TrackerConfig(pixel_sigma_px=1.0))
    p0, v = np.array([-8.0, 40.0, 2.0]), np.array([8.0, 0.0, 0.0])
    n = int(round((2.0 + seconds_one_view) * fps))
    for k in range(n + 1):
        t = k / fps
        p = (p0 + v * t)[None]
        views = {}
        for cam in rig.cameras:
            if cam.name == "right" and t > 2.0:
                continue
            px = cam.project(p) + rng.normal(0.0, 1.0, (1, 2))
            views[cam.name] = CameraDetections(px, np.zeros((1, 2)), np.ones(1))
        r = tracker.step(FrameDetections(frame=k, time_s=t, views=views))
    assert r.track_ids.size == 1 and r.reported().all(), "the track must be kept through the one-view stretch"
    u = r.states[0, :3] - rig.camera("left").center_world
    u /= np.linalg.norm(u)
    P = r.covariances[0]
    return float(np.sqrt(u @ P[:3, :3] @ u)), float(np.sqrt(u @ P[3:, 3:] @ u)), float(np.linalg.norm(r.states[0, 3:]))


def test_a_one_view_range_grows_like_a_held_manoeuvre_at_any_frame_rate() -> None:
    """One camera measures bearing only: an unseen manoeuvre along its ray is held, so after
    T s the range-rate std is about σ_u T (σ_u = |v| · unseen_turn_rate here), the same at
    25 and 60 fps. (Per-frame white noise would give σ_u sqrt(T / fps): 8 x smaller at 60 fps.)"""
    T = 1.5
    slow, fast = _one_view_range_std(25.0, T), _one_view_range_std(60.0, T)
    sigma_u = fast[2] * 0.3  # TrackerConfig().unseen_turn_rate_radps
    for range_std, rate_std, _ in (slow, fast):
        assert rate_std >= 0.7 * sigma_u * T
        assert range_std >= 0.7 * sigma_u * T**2 / np.sqrt(6.0)
    assert abs(fast[1] / slow[1] - 1.0) < 0.25 and abs(fast[0] / slow[0] - 1.0) < 0.25
