"""Box-size noise from the data: the fit recovers the relative and the absolute part of a box
side's error from the residuals the size cue sees, and a tracker learns them on a flight."""

from __future__ import annotations

import numpy as np

from geometry.builders import parallel_stereo_rig
from tracker.box_size_noise import _fit
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import CameraDetections, FrameDetections


def test_the_fit_recovers_both_parts_of_the_box_size_noise() -> None:
    rng = np.random.default_rng(2)
    sa, sb = rng.uniform(3.0, 30.0, 20000), rng.uniform(3.0, 30.0, 20000)
    sigma, kappa = 0.08, 0.5  # 8 % relative, 0.7 px absolute
    q = 1.0 / sa**2 + 1.0 / sb**2
    m = rng.normal(0.0, np.sqrt(2 * sigma**2 + kappa * q))
    m[:500] += 1.0  # merged blobs and wrong pairings: outliers
    s2, k = _fit(m * m, q)
    assert abs(np.sqrt(s2) - sigma) < 0.02
    assert abs(k - kappa) < 0.2


def _run(config: TrackerConfig, box_noise: float) -> MultiDroneTracker:
    """Twenty hovering drones, 30-60 m, boxes of a 0.4 m drone with ``box_noise`` relative noise."""
    rig = parallel_stereo_rig(baseline_m=5.0, focal_px=1400.0, width=1920, height=1080)
    rng = np.random.default_rng(8)
    drones = np.column_stack([rng.uniform(-15, 15, 20), rng.uniform(30, 60, 20), rng.uniform(-5, 10, 20)])
    tracker = MultiDroneTracker(rig, config)
    for k in range(40):
        views = {}
        for cam in rig.cameras:
            px = cam.project(drones) + rng.normal(0.0, 0.5, (20, 2))
            depth = (drones - cam.center_world) @ np.array([0.0, 1.0, 0.0])
            side = 1400.0 * 0.4 / depth * np.exp(rng.normal(0.0, box_noise, 20))
            views[cam.name] = CameraDetections(px, np.column_stack([side, side]), np.ones(20))
        tracker.step(FrameDetections(frame=k, time_s=k / 30.0, views=views))
    return tracker


def test_a_tracker_learns_tight_boxes_and_keeps_the_prior_when_fixed() -> None:
    learned = _run(TrackerConfig(), 0.03)
    assert learned._ctx.matcher.size_sigma < 0.1  # the prior is 0.3
    fixed = _run(TrackerConfig(pixel_noise="fixed", pixel_sigma_px=0.5), 0.03)
    assert fixed._ctx.matcher.size_sigma == TrackerConfig().size_ratio_sigma
