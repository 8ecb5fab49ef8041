"""Tests for the helpers of benchmarks/bench_random.py (the benchmark itself is a script)."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.bench_random import Scoring, overlay_copies, parse_seeds, within_1m  # noqa: E402
from scenarios.catalog import build_scenario  # noqa: E402


def test_parse_seeds() -> None:
    assert parse_seeds("0-2,5,1000-1001") == [0, 1, 2, 5, 1000, 1001]


def test_within_1m_looks_at_every_track_of_the_frame() -> None:
    truth = SimpleNamespace(frame=np.array([0, 0, 1]), position=np.array([[0.0, 0, 0], [10.0, 0, 0], [0.0, 0, 0]]))
    tracks = {"frame": np.array([1, 0]), "position": np.array([[0.5, 0, 0], [10.9, 0, 0]])}
    assert within_1m(truth, tracks).tolist() == [False, True, True]


def test_match_radius() -> None:
    s = build_scenario("seed-airsim", seed=0, duration_s=0.2, n_drones=1)  # band 3-12 m
    assert Scoring().radius_m(s) == 1.0
    assert Scoring(match_m=2.5).radius_m(s) == 2.5
    assert Scoring(match_frac=0.5).radius_m(s) == 6.0
    assert Scoring(match_frac=0.01).radius_m(s) == 1.0


def test_overlay_copies_are_the_flight_shifted_in_time() -> None:
    s = build_scenario("seed-airsim", seed=3, duration_s=2.0, n_drones=1)
    n = s.meta["n_frames"]
    o = overlay_copies(s, 4)
    assert sorted(np.unique(o.truth.drone_id).tolist()) == [0, 1, 2, 3]
    for k in range(4):
        off = k * n // 8
        mine = o.truth.drone_id == k
        assert np.array_equal(o.truth.frame[mine], np.arange(n - off))
        assert np.allclose(o.truth.position[mine], s.truth.position[off:])  # one drone: row = frame
        assert np.allclose(o.truth.time_s[mine], s.truth.time_s[: n - off])
        det = o.detections.truth_id == k
        base = s.detections.truth_id >= 0
        assert det.sum() == np.count_nonzero(base & (s.detections.frame >= off))
        assert np.allclose(o.detections.time_s[det], s.truth.time_s[o.detections.frame[det]])
    assert np.count_nonzero(o.detections.truth_id < 0) == np.count_nonzero(s.detections.truth_id < 0)
    assert np.all(np.diff(o.detections.frame) >= 0)


def test_overlay_frames_keep_every_copy_s_detections() -> None:
    """A camera slower than the frame clock drops frames; a shifted copy's detections land on
    frames the flight itself dropped, and must still reach the tracker."""
    from swarmtrack.pipeline import scenario_frames

    s = build_scenario("consumer-network", seed=0, duration_s=4.0)
    assert any(s.meta["dropped_frames"].values()), "the case needs cameras that drop frames"
    o = overlay_copies(s, 4)
    delivered = sum(len(v.centers_px) for f in scenario_frames(o) for v in f.views.values())
    assert delivered == o.detections.frame.size
    # a frame is dropped only where no copy delivers: never more drops than the flight had
    for cam, drops in o.meta["dropped_frames"].items():
        assert set(drops) <= set(s.meta["dropped_frames"][cam])
