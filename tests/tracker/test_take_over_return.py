"""A drone that comes back into the other cameras after a long one-camera stretch keeps its ID.

Its track's range was dead-reckoned for seconds, so the returning cameras' first detections,
held by its wide gate, start a new track. When one of them then reaches the old track as a
bearing alone, the old track must not look seen by two cameras at the moment the new one,
on its ray, is confirmed: the new track takes the old ID.

The case is a stretch of ``consumer-network`` development seed 4: one 25 fps camera follows
the drone for 8.8 s while the other three lose it.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from scenarios.catalog import build_scenario
from swarmtrack.pipeline import scenario_frames
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker

FIRST, LAST = 4100, 5100  # frames (59.94 fps): the one-camera stretch is 4373-4898


@pytest.mark.slow
def test_the_drone_back_in_every_camera_keeps_its_id() -> None:
    s = build_scenario("consumer-network", seed=4)
    truth = s.truth
    views = np.asarray(truth.visible_views)
    stretch = (truth.frame > 4380) & (truth.frame < 4890)
    assert np.all(views[stretch] == 1), "the case needs a one-camera stretch there"
    tracker = MultiDroneTracker(s.rig, TrackerConfig())
    near: dict[int, set[int]] = {}
    t0 = time.perf_counter()
    for f in scenario_frames(s):
        if f.frame < FIRST:
            continue
        if f.frame > LAST:
            break
        r = tracker.step(f)
        p = truth.position[np.flatnonzero(truth.frame == f.frame)[0]]
        rep = r.reported()
        close = np.linalg.norm(r.states[rep, :3] - p, axis=1) < 1.0
        near[f.frame] = set(r.track_ids[rep][close].tolist())
    assert time.perf_counter() - t0 < 120.0
    before = set().union(*(near[k] for k in range(4300, 4370)))
    after = set().union(*(near[k] for k in range(5000, LAST)))
    assert len(before) == 1, f"one track before the stretch, got {before}"
    assert after, "the drone must be tracked after its return"
    assert after == before, f"its ID must be kept: {before} before the stretch, {after} after"
