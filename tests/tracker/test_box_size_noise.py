"""Box-size noise from the data: the fit recovers the relative and the absolute part of a box
side's error from the residuals the size cue sees, a tracker learns them on a flight (also
when the two cameras' focal lengths differ), and what it learns leaves the size-range
plausibility test alone."""

from __future__ import annotations

import numpy as np

from geometry.builders import look_at_camera, parallel_stereo_rig
from geometry.rig import Rig
from tracker.box_size_noise import _fit
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.track_table import CONFIRMED
from tracker.types import CameraDetections, FrameDetections
from tracker.views import LeftoverMatcher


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


def _two_focal_rig(f_a: float, f_b: float) -> Rig:
    """Two cameras 5 m apart looking at a point 45 m ahead, focal lengths ``f_a``, ``f_b`` (px)."""
    target = (0.0, 45.0, 2.0)
    return Rig(
        (
            look_at_camera("a", (-2.5, 0.0, 0.0), target, focal_px=f_a, width=1920, height=1080),
            look_at_camera("b", (2.5, 0.0, 0.0), target, focal_px=f_b, width=1920, height=1080),
        )
    )


def _run(config: TrackerConfig, box_noise: float, rig: Rig | None = None, size_m: float = 0.4) -> MultiDroneTracker:
    """Twenty hovering drones, 30-60 m, boxes of a ``size_m`` drone with ``box_noise`` relative noise."""
    rig = rig or parallel_stereo_rig(baseline_m=5.0, focal_px=1400.0, width=1920, height=1080)
    rng = np.random.default_rng(8)
    drones = np.column_stack([rng.uniform(-15, 15, 20), rng.uniform(30, 60, 20), rng.uniform(-5, 10, 20)])
    tracker = MultiDroneTracker(rig, config)
    for k in range(40):
        views = {}
        for cam in rig.cameras:
            px = cam.project(drones) + rng.normal(0.0, 0.5, (20, 2))
            depth = drones @ cam.R[2] + cam.t[2]
            side = cam.focal_px * size_m / depth * np.exp(rng.normal(0.0, box_noise, 20))
            views[cam.name] = CameraDetections(px, np.column_stack([side, side]), np.ones(20))
        tracker.step(FrameDetections(frame=k, time_s=k / 30.0, views=views))
    return tracker


def test_a_tracker_learns_tight_boxes_and_keeps_the_prior_when_fixed() -> None:
    learned = _run(TrackerConfig(), 0.03)
    assert learned._ctx.matcher.size_sigma < 0.1  # the prior is 0.3
    fixed = _run(TrackerConfig(pixel_noise="fixed", pixel_sigma_px=0.5), 0.03)
    assert fixed._ctx.matcher.size_sigma == TrackerConfig().size_ratio_sigma


def test_cameras_of_different_focal_lengths_are_no_box_noise() -> None:
    """A drone's box sides scale with each camera's focal length: 1000 and 1300 px give boxes
    30 % apart at one depth. The cue divides that out, so exact boxes are learned as exact
    (without it the ratio's ln 1.3 = 0.26 reads as 26 % box noise)."""
    rig = _two_focal_rig(1000.0, 1300.0)
    learned = _run(TrackerConfig(), 0.0, rig=rig)
    assert learned._box_noise.sigma < 0.05
    matcher = learned._ctx.matcher
    X = np.array([[1.0, 40.0, 3.0]])
    za, zb = (float(X[0] @ c.R[2] + c.t[2]) for c in rig.cameras)
    sa, sb = np.array([1000.0 * 0.4 / za]), np.array([1300.0 * 0.4 / zb])
    assert matcher.size_cost_at(X, 0, 1, sa, sb)[0] < 1e-6  # exact boxes of one drone: no mismatch


def test_learned_tight_boxes_keep_the_size_range_allowance() -> None:
    """A 1.1 m drone (the default range ends at 1 m) with exact boxes: the prior's allowance (30 %
    box noise) admits its pairs, and learning that boxes are exact must not take that away, since
    the ratio of two views says nothing of how a box relates to the drone's physical size."""
    rig = parallel_stereo_rig(baseline_m=5.0, focal_px=1400.0, width=1920, height=1080)
    cfg = TrackerConfig()
    X = np.array([[2.0, 40.0, 1.0], [-6.0, 55.0, 4.0]])
    pa, pb = (c.project(X) for c in rig.cameras)
    sa, sb = (1400.0 * 1.1 / (X @ c.R[2] + c.t[2]) for c in rig.cameras)
    matcher = LeftoverMatcher(
        rig.cameras,
        pixel_sigma_px=0.5,
        gate_sigmas=3.0,
        min_range_m=1.0,
        max_range_m=500.0,
        size_ratio_sigma=cfg.size_ratio_sigma,
        size_range_m=(cfg.min_drone_size_m, cfg.max_drone_size_m),
    )
    assert matcher.admissible_pairs(0, 1, pa, pb, sa, sb).all()
    matcher.set_size_sigma(0.02, 0.04)  # what a tracker learns from exact boxes
    assert matcher.admissible_pairs(0, 1, pa, pb, sa, sb).all()
    # and the tracker itself follows such drones after learning exact boxes
    tracker = _run(cfg, 0.0, size_m=1.1)
    assert tracker._box_noise.sigma < 0.05
    assert np.count_nonzero(tracker.state.tracks.status == CONFIRMED) >= 18
