"""A ghost's remnant in a crowded two-camera scene: a confirmed track that keeps one drone's
view in one camera at a range where nothing is, while the drone's view in the other camera
stays free. Its detection is pooled, and the drone's repeating stereo pair replaces it; a
drone that only one camera sees, with clutter on its epipolar line in the other, keeps its
track."""

from __future__ import annotations

import numpy as np

from geometry.builders import parallel_stereo_rig
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections

FPS = 25.0
RIG = parallel_stereo_rig(baseline_m=4.0, focal_px=1400.0, width=1920, height=1080)
DRONE = np.array([2.0, 50.0, 3.0])  # hovering, 50 m in front of the rig (m, world)
# a crowd of hovering drones, 30-90 m: every epipolar line's gate band holds some of them
_rng = np.random.default_rng(1)
_depth = _rng.uniform(30.0, 90.0, 160)
CROWD = np.column_stack([_rng.uniform(-0.3, 0.3, 160) * _depth, _depth, _rng.uniform(-0.15, 0.15, 160) * _depth])


def _frame(k: int, rng: np.random.Generator, hide_right: bool = False, extra_right=None) -> FrameDetections:
    views = {}
    for i, cam in enumerate(RIG.cameras):
        pts = CROWD if hide_right and i == 1 else np.vstack([DRONE, CROWD])
        px = cam.project(pts) + rng.normal(0.0, 1.0, (len(pts), 2))
        if i == 1 and extra_right is not None:
            px = np.vstack([px, extra_right])
        views[cam.name] = CameraDetections(px, np.zeros((len(px), 2)), np.ones(len(px)))
    return FrameDetections(frame=k, time_s=k / FPS, views=views)


def _nearest(r, point: np.ndarray) -> tuple[int, float]:
    shown = r.reported()
    dist = np.linalg.norm(r.states[shown, :3] - point, axis=1)
    i = int(np.argmin(dist))
    return int(r.track_ids[shown][i]), float(dist[i])


def test_a_track_left_at_a_wrong_range_on_one_cameras_ray_is_replaced_by_the_drones_pair() -> None:
    rng = np.random.default_rng(5)
    tracker = MultiDroneTracker(RIG, TrackerConfig())
    n = int(2 * FPS)
    for k in range(n):  # 2 s of both views: a confirmed track at the drone
        r = tracker.step(_frame(k, rng))
    wrong_id, dist = _nearest(r, DRONE)
    assert dist < 0.5
    # the remnant of a wrong pairing: the left camera's bearing, 1.5 times the range
    st = tracker.state
    row = int(np.flatnonzero(st.tracks.ids == wrong_id)[0])
    left = RIG.cameras[0].center_world
    x = st.tracks.x.copy()
    x[row, :3] = left + 1.5 * (DRONE - left)
    x[row, 3:] = 0.0
    st.tracks = st.tracks.with_(x=x)
    for k in range(n, n + int(2 * FPS)):
        r = tracker.step(_frame(k, rng))
    shown = set(r.track_ids[r.reported()].tolist())
    assert wrong_id not in shown, "the track at the wrong range lived on"
    assert _nearest(r, DRONE)[1] < 0.5, "no track at the drone"


def test_a_drone_one_camera_sees_keeps_its_track_through_clutter_on_its_epipolar_line() -> None:
    rng = np.random.default_rng(6)
    tracker = MultiDroneTracker(RIG, TrackerConfig())
    n = int(2 * FPS)
    for k in range(n):
        r = tracker.step(_frame(k, rng))
    drone_id, dist = _nearest(r, DRONE)
    assert dist < 0.5
    for k in range(n, n + int(2 * FPS)):
        # the right camera no longer detects the drone; clutter on its epipolar line at a
        # random range (8-300 m) each frame instead
        left = RIG.cameras[0].project(DRONE[None])
        disparity = 1400.0 * 4.0 / rng.uniform(8.0, 300.0)
        r = tracker.step(_frame(k, rng, hide_right=True, extra_right=left + np.array([[-disparity, 0.0]])))
        assert drone_id in set(r.track_ids[r.reported()].tolist()), f"t = {k / FPS:.2f} s: the drone's track is gone"
