"""A ghost's remnant: a confirmed track that keeps one drone's view in one camera at a range
where nothing is, while the drone's view in the other camera stays free. Its detection is
pooled, and the drone's repeating stereo pair replaces it; a drone that only one camera sees,
with clutter on its epipolar line in the other, keeps its track."""

from __future__ import annotations

import numpy as np

from geometry.builders import parallel_stereo_rig
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections

FPS = 25.0
RIG = parallel_stereo_rig(baseline_m=4.0, focal_px=1400.0, width=1920, height=1080)
DRONE = np.array([2.0, 50.0, 3.0])  # hovering, 50 m in front of the rig (m, world)


def _views(px_by_cam: list[np.ndarray]) -> dict[str, CameraDetections]:
    return {
        cam.name: CameraDetections(px, np.zeros((len(px), 2)), np.ones(len(px)))
        for cam, px in zip(RIG.cameras, px_by_cam)
    }


def _detections(rng: np.random.Generator) -> list[np.ndarray]:
    return [cam.project(DRONE[None]) + rng.normal(0.0, 1.0, (1, 2)) for cam in RIG.cameras]


def test_a_track_left_at_a_wrong_range_on_one_cameras_ray_is_replaced_by_the_drones_pair() -> None:
    rng = np.random.default_rng(5)
    tracker = MultiDroneTracker(RIG, TrackerConfig())
    n = int(FPS)
    for k in range(n):  # 1 s of both views: a confirmed track at the drone
        r = tracker.step(FrameDetections(frame=k, time_s=k / FPS, views=_views(_detections(rng))))
    assert r.reported().sum() == 1
    # the remnant of a wrong pairing: the left camera's bearing, 1.5 times the range
    st = tracker.state
    left = RIG.cameras[0].center_world
    x = st.tracks.x.copy()
    x[0, :3] = left + 1.5 * (DRONE - left)
    x[0, 3:] = 0.0
    st.tracks = st.tracks.with_(x=x)
    wrong_id = int(st.tracks.ids[0])
    near_ids: set[int] = set()
    far_rows = 0
    for k in range(n, n + int(2 * FPS)):
        t = k / FPS
        r = tracker.step(FrameDetections(frame=k, time_s=t, views=_views(_detections(rng))))
        if t > 2.0:  # a second after the surgery
            shown = r.reported()
            dist = np.linalg.norm(r.states[shown, :3] - DRONE, axis=1)
            near_ids |= set(r.track_ids[shown][dist < 0.5].tolist())
            far_rows += int(np.count_nonzero(dist > 5.0))
    assert far_rows == 0, f"the track at the wrong range (ID {wrong_id}) lived on"
    assert near_ids, "no track at the drone"


def test_a_drone_one_camera_sees_keeps_its_track_through_clutter_on_its_epipolar_line() -> None:
    rng = np.random.default_rng(6)
    tracker = MultiDroneTracker(RIG, TrackerConfig())
    ids: set[int] = set()
    for k in range(int(4 * FPS)):
        t = k / FPS
        left, right = _detections(rng)
        if t >= 1.0:  # the right camera no longer detects the drone; clutter on its epipolar
            # line at a random disparity (8-300 m) each frame instead
            disparity = 1400.0 * 4.0 / rng.uniform(8.0, 300.0)
            right = left + np.array([[-disparity, rng.normal(0.0, 1.0)]])
        r = tracker.step(FrameDetections(frame=k, time_s=t, views=_views([left, right])))
        if t >= 0.5:
            shown = r.reported()
            ids |= set(r.track_ids[shown].tolist())
            if t >= 1.0:
                assert shown.sum() == 1, f"t = {t:.2f} s: {shown.sum()} tracks reported"
                assert np.linalg.norm(r.states[shown, :3][0] - DRONE) < 5.0
    assert len(ids) == 1, ids
