"""A camera that lost a track gives it back only on two consistent detections.

After seconds in one view a track's range is dead-reckoned: its gate in the other camera is
a long stretch of the epipolar line. One clutter point there must not collapse the range
onto the wrong depth; the drone's own return (two consistent detections) must restore it.
"""

from __future__ import annotations

import numpy as np

from geometry.builders import parallel_stereo_rig
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections

FPS = 30.0
P0, V = np.array([-6.0, 40.0, 2.0]), np.array([4.0, 0.0, 0.0])  # m, m/s: 40 m out, crossing
BASELINE_M = 1.0


def _run(clutter_at_s: float | None, right_back_s: float | None, seconds: float = 5.0):
    """Both cameras for 1.5 s, then the left alone (the right one back at ``right_back_s``);
    a single clutter point in the right image at ``clutter_at_s``, on the track's epipolar
    line 1.5 σ beyond its predicted range. Returns per frame (time, track count, error of
    the first track, m, its camera mask, its ID) and the clutter's offset (m)."""
    rig = parallel_stereo_rig(baseline_m=BASELINE_M, focal_px=1200.0, width=1920, height=1080)
    left, right = rig.camera("left"), rig.camera("right")
    offset_m = 0.0
    rng = np.random.default_rng(5)
    tracker = MultiDroneTracker(rig, TrackerConfig(pixel_sigma_px=1.0))
    out: list[tuple] = []
    last = None  # the previous frame's result
    for k in range(int(round(seconds * FPS)) + 1):
        t = k / FPS
        p = P0 + V * t
        views = {}
        for cam in rig.cameras:
            seen = cam.name == "left" or t < 1.5 or (right_back_s is not None and t >= right_back_s)
            px = cam.project(p[None]) + rng.normal(0.0, 1.0, (1, 2)) if seen else np.zeros((0, 2))
            if cam is right and last is not None and clutter_at_s is not None and abs(t - clutter_at_s) < 0.5 / FPS:
                # 1.5 σ beyond the track's predicted range, on the left camera's ray: inside the gate
                x, P = last.states[0, :3] + last.states[0, 3:] / FPS, last.covariances[0, :3, :3]
                ray = (x - left.center_world) / np.linalg.norm(x - left.center_world)
                offset_m = 1.5 * float(np.sqrt(ray @ P @ ray))
                px = np.concatenate([px, right.project((x + offset_m * ray)[None])])
            views[cam.name] = CameraDetections(px, np.zeros((len(px), 2)), np.ones(len(px)))
        r = last = tracker.step(FrameDetections(frame=k, time_s=t, views=views))
        err = float(np.linalg.norm(r.states[0, :3] - p)) if r.track_ids.size else np.nan
        out.append(
            (
                t,
                int(r.track_ids.size),
                err,
                int(r.camera_masks[0]) if r.track_ids.size else 0,
                int(r.track_ids[0]) if r.track_ids.size else -1,
            )
        )
    return out, offset_m


def test_one_clutter_point_on_the_epipolar_line_leaves_the_range_alone() -> None:
    rows, offset_m = _run(clutter_at_s=3.5, right_back_s=None)
    assert offset_m > 1.0, f"the clutter point lies only {offset_m:.2f} m from the track"
    after = [r for r in rows if r[0] > 3.5]
    assert all(r[1] >= 1 for r in after), "the track must be kept"
    assert len({r[4] for r in rows if r[0] > 0.5}) == 1, "one ID throughout"
    before = max(r[2] for r in rows if 3.0 < r[0] < 3.5)
    worst = max(r[2] for r in after if r[0] < 4.0)
    assert worst < before + 0.5, f"a clutter point dragged the track {worst:.2f} m off ({before:.2f} m before)"
    assert all(r[3] & 2 == 0 for r in after), "the clutter point must not update the track"


def test_the_drone_coming_back_into_the_second_camera_restores_it() -> None:
    rows, _ = _run(clutter_at_s=None, right_back_s=3.5)
    both = [r for r in rows if r[0] >= 3.5 and r[3] == 3]
    assert both, "the second camera must update the track again"
    first_back = both[0][0]
    assert first_back - 3.5 < 0.1 + 1e-9, f"the second view came back {first_back - 3.5:.2f} s late"
    assert len({r[4] for r in rows if r[0] > 0.5}) == 1, "one ID throughout"
    before = np.mean([r[2] for r in rows if 3.0 < r[0] < 3.5])
    after = np.mean([r[2] for r in rows if r[0] > first_back + 0.5])
    assert after < 0.6 * before, f"the range must be re-established ({before:.2f} m before, {after:.2f} m after)"
