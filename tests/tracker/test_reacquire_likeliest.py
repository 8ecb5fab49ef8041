"""A drone back after a short gap gets its own old ID, not the ID of a drone lost long ago
whose wide prediction also gates it.

A flight overlaid on itself at time offsets puts drones on one path: when one of them is
briefly unseen, the ID of another, retired seconds earlier, is still re-acquirable, and its
prediction has grown so wide that the returning drone lies deep inside its gate.
"""

from __future__ import annotations

import numpy as np

import tracker.reacquisition as reacquisition
from geometry.builders import parallel_stereo_rig
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections

FPS = 25.0
RADIUS_M, SPEED_MPS = 15.0, 8.0
LEAD_S = 7.0  # drone A flies the circle this far ahead of drone B


def _on_circle(t: float) -> np.ndarray:
    """A horizontal circle 45 m in front of the rig (m, world); ``t`` in s."""
    a = SPEED_MPS * t / RADIUS_M
    return np.array([RADIUS_M * np.cos(a), 45.0 + RADIUS_M * np.sin(a), 5.0])


def _ids_of_b(seconds: float = 13.0) -> tuple[set[int], set[int]]:
    """IDs drone B is reported under before and after its 1.2 s gap (10.0-11.2 s); drone A
    (the same circle, ``LEAD_S`` ahead) leaves the data at 4 s."""
    rig = parallel_stereo_rig(baseline_m=4.0, focal_px=1400.0, width=1920, height=1080)
    rng = np.random.default_rng(5)
    tracker = MultiDroneTracker(rig, TrackerConfig(pixel_sigma_px=1.0))
    before, after = set(), set()
    for k in range(int(round(seconds * FPS)) + 1):
        t = k / FPS
        points = []
        if t < 4.0:
            points.append(_on_circle(t + LEAD_S))
        b_seen = not (10.0 <= t < 11.2)
        if b_seen:
            points.append(_on_circle(t))
        views = {}
        for cam in rig.cameras:
            px = cam.project(np.array(points).reshape(-1, 3)) + rng.normal(0.0, 1.0, (len(points), 2))
            views[cam.name] = CameraDetections(px, np.zeros((len(px), 2)), np.ones(len(px)))
        r = tracker.step(FrameDetections(frame=k, time_s=t, views=views))
        rep = r.reported()
        if not b_seen or len(r.track_ids[rep]) == 0:
            continue
        near = np.linalg.norm(r.states[rep, :3] - _on_circle(t), axis=1) < 1.0
        ids = set(r.track_ids[rep][near].tolist())
        if 5.0 < t < 10.0:
            before |= ids
        if t > 12.0:
            after |= ids
    return before, after


def test_a_briefly_unseen_drone_keeps_its_id_beside_a_long_retired_one() -> None:
    before, after = _ids_of_b()
    assert len(before) == 1, before
    assert after == before, f"drone B came back as {after}, was {before}"


def test_the_nearest_by_distance_alone_takes_the_retired_id(monkeypatch) -> None:
    """The case is a real test: ranked by Mahalanobis distance alone (the likelihood's
    determinant dropped), drone B takes drone A's old ID."""

    likeliest = reacquisition.likeliest_pairs

    def by_distance(rows, cols, d2, logdet, gate):
        return likeliest(rows, cols, d2, np.zeros_like(logdet), gate)

    monkeypatch.setattr(reacquisition, "likeliest_pairs", by_distance)
    before, after = _ids_of_b()
    assert len(before) == 1 and after != before


def test_likeliest_pairs_prefers_the_tight_prediction() -> None:
    # one new track, two old ones: a wide prediction at d2 1 (log det 45), a tight one at d2 6
    r, c = reacquisition.likeliest_pairs(
        np.array([0, 0]), np.array([0, 1]), np.array([1.0, 6.0]), np.array([45.0, 3.0]), 16.8
    )
    assert r.tolist() == [0] and c.tolist() == [1]
    # both matched when they can be
    r, c = reacquisition.likeliest_pairs(
        np.array([0, 0, 1]), np.array([0, 1, 1]), np.array([1.0, 6.0, 2.0]), np.array([45.0, 3.0, 3.0]), 16.8
    )
    assert sorted(zip(r.tolist(), c.tolist())) == [(0, 0), (1, 1)]
