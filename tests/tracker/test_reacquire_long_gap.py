"""A drone that leaves every view for several seconds, turns out of sight and comes back
gets its old ID (real flights have no-camera stretches of 1-15 s)."""

from __future__ import annotations

import numpy as np

from geometry.builders import parallel_stereo_rig
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections

FPS = 25.0


def _position(t: float) -> np.ndarray:
    """Straight at 8 m/s along +x until 3 s, then a quarter turn (radius 15 m, ~3 s) and
    straight along +y: 40-60 m in front of the rig (m, world)."""
    v, r = 8.0, 15.0
    p0 = np.array([-20.0, 40.0, 5.0])
    if t <= 3.0:
        return p0 + np.array([v * t, 0.0, 0.0])
    turn_s = 0.5 * np.pi * r / v
    c = p0 + np.array([v * 3.0, r, 0.0])  # the turn's centre
    if t <= 3.0 + turn_s:
        a = v * (t - 3.0) / r
        return c + r * np.array([np.sin(a), -np.cos(a), 0.0])
    return c + np.array([r, 0.0, 0.0]) + np.array([0.0, v * (t - 3.0 - turn_s), 0.0])


def _ids(gap: tuple[float, float], seconds: float = 12.0) -> tuple[set[int], set[int]]:
    """Track IDs reported before and after a stretch ``gap`` (s) with no detection at all."""
    rig = parallel_stereo_rig(baseline_m=4.0, focal_px=1400.0, width=1920, height=1080)
    rng = np.random.default_rng(11)
    tracker = MultiDroneTracker(rig, TrackerConfig(pixel_sigma_px=1.0))
    before, after = set(), set()
    for k in range(int(round(seconds * FPS)) + 1):
        t = k / FPS
        hidden = gap[0] <= t < gap[1]
        views = {}
        for cam in rig.cameras:
            px = np.zeros((0, 2)) if hidden else cam.project(_position(t)[None]) + rng.normal(0.0, 1.0, (1, 2))
            views[cam.name] = CameraDetections(px, np.zeros((len(px), 2)), np.ones(len(px)))
        r = tracker.step(FrameDetections(frame=k, time_s=t, views=views))
        shown = set(r.track_ids[r.reported()].tolist())
        if 1.0 < t < gap[0]:
            before |= shown
        if t > gap[1] + 1.0:
            after |= shown
    return before, after


def test_a_drone_back_after_seven_unseen_seconds_and_a_turn_keeps_its_id() -> None:
    before, after = _ids((2.0, 9.0))
    assert len(before) == 1, before
    assert after == before, f"came back as {after}, was {before}"
