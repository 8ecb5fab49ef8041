"""A second camera gets back a track whose dead-reckoned range projects outside its image.

After seconds in one view, a track's range is dead-reckoned: in a wide-baseline camera its
prediction can fall outside the image while the drone, inside it, lies well within the
gate. The track must be gated wherever its gate reaches, not only where its prediction
falls, so the returning view resolves the range on the same track.
"""

from __future__ import annotations

import numpy as np

from geometry.builders import parallel_stereo_rig
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections

FPS = 30.0
BASELINE_M, FOCAL_PX = 20.0, 1200.0
U_LEFT_PX = 640.0  # the drone's column in the left image (it flies along that ray)
BOTH_UNTIL_S, RIGHT_BACK_S, END_S = 1.5, 4.0, 6.0


def _range_m(t: float) -> float:
    """Distance along the left camera's ray (m): closing at 5 m/s, then braking at 2 m/s²
    to a hover while only the left camera sees it."""
    if t <= BOTH_UNTIL_S:
        return 55.0 - 5.0 * t
    b = min(t - BOTH_UNTIL_S, 2.5)
    return 55.0 - 5.0 * BOTH_UNTIL_S - (5.0 * b - 0.5 * 2.0 * b * b)


def _run():
    rig = parallel_stereo_rig(baseline_m=BASELINE_M, focal_px=FOCAL_PX, width=1920, height=1080)
    left, right = rig.camera("left"), rig.camera("right")
    ray = left.R.T @ (np.linalg.inv(left.K) @ np.array([U_LEFT_PX, 540.0, 1.0]))  # world direction
    ray = ray / np.linalg.norm(ray)
    rng = np.random.default_rng(11)
    tracker = MultiDroneTracker(rig, TrackerConfig(pixel_sigma_px=1.0))
    rows = []
    for k in range(int(round(END_S * FPS)) + 1):
        t = k / FPS
        p = left.center_world + _range_m(t) * ray
        views = {}
        for cam in rig.cameras:
            seen = cam is left or t < BOTH_UNTIL_S or t >= RIGHT_BACK_S
            px = cam.project(p[None]) + rng.normal(0.0, 1.0, (1, 2)) if seen else np.zeros((0, 2))
            views[cam.name] = CameraDetections(px, np.zeros((len(px), 2)), np.ones(len(px)))
        r = tracker.step(FrameDetections(frame=k, time_s=t, views=views))
        row = [t, r.track_ids.size, np.nan, 0, -1, np.nan]
        if r.track_ids.size:
            x = r.states[0, :3]
            u_right = right.project(x[None])[0, 0]
            row = [
                t,
                r.track_ids.size,
                float(np.linalg.norm(x - p)),
                int(r.camera_masks[0]),
                int(r.track_ids[0]),
                u_right,
            ]
        rows.append(row)
    return rows, right.project((left.center_world + _range_m(RIGHT_BACK_S) * ray)[None])[0, 0]


def test_the_second_camera_takes_the_track_back_although_its_prediction_is_outside_its_image() -> None:
    rows, u_true = _run()
    assert 0.0 < u_true < 200.0, f"the drone must be inside the right image near its edge (u = {u_true:.0f})"
    at_return = [r for r in rows if RIGHT_BACK_S - 0.2 < r[0] < RIGHT_BACK_S]
    assert at_return and all(r[5] < -30.0 for r in at_return), (
        "the case needs the track's prediction outside the right image when the view returns: "
        f"u = {[round(r[5]) for r in at_return]}"
    )
    both = [r for r in rows if r[0] >= RIGHT_BACK_S and r[3] == 3]
    assert both, "the right camera must update the track again"
    assert both[0][0] - RIGHT_BACK_S < 0.15, f"the second view came back {both[0][0] - RIGHT_BACK_S:.2f} s late"
    assert len({r[4] for r in rows if r[0] > 0.5}) == 1, "one ID throughout"
    assert max(r[1] for r in rows if r[0] > 0.5) == 1, "no second track"
    before = np.mean([r[2] for r in rows if RIGHT_BACK_S - 0.3 < r[0] < RIGHT_BACK_S])
    after = np.mean([r[2] for r in rows if r[0] > RIGHT_BACK_S + 0.5])
    assert after < 0.2 * before, f"the range must be re-established ({before:.2f} m before, {after:.2f} m after)"
