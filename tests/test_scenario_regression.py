"""Scenario regressions with fixed seeds: the issue's figures, with the margins stated.

These run the whole in-memory pipeline (simulate → track → evaluate). The full-size
figures (3 seeds, lightshow-1000, speed) are in ``benchmarks/bench_core.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from scenarios.catalog import build_scenario
from scenarios.metrics import evaluate, range_error_in_band
from swarmtrack.pipeline import collect_tracks, frames_from_table
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker


def _run(name: str, seed: int, config: dict | None = None, **overrides):
    s = build_scenario(name, seed=seed, **overrides)
    params = s.meta["params"]
    frames = frames_from_table(
        s.rig, s.detections, n_frames=s.meta["n_frames"], fps=params["fps"], dropped=s.meta["dropped_frames"]
    )
    tracker = MultiDroneTracker(s.rig, TrackerConfig(**(config or {})))  # default settings: noise estimated
    results = list(tracker.run(frames))
    centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
    return s, evaluate(s.truth, collect_tracks(results), origin_world=centre)


@pytest.mark.parametrize("seed", [1, 2])
def test_crossing_keeps_identities(seed: int) -> None:
    _, ev = _run("crossing", seed)
    assert ev.num_switches == 0
    assert ev.mota >= 0.97  # the target; measured 0.977 / 0.977 on these seeds


def test_occluded_drone_keeps_its_id_and_stays_within_a_metre() -> None:
    s, ev = _run("occlusion", 1)
    occ = s.meta["occlusions"][0]
    p = ev.pairs
    in_gap = np.isin(p.frame, s.truth.frame[(s.truth.time_s >= occ["t0_s"]) & (s.truth.time_s < occ["t1_s"])])
    mine = p.truth_id == occ["drone_id"]
    assert np.unique(p.track_id[mine]).size == 1
    gap_frames = np.unique(s.truth.frame[(s.truth.time_s >= occ["t0_s"]) & (s.truth.time_s < occ["t1_s"])])
    assert np.unique(p.frame[mine & in_gap]).size == gap_frames.size  # tracked through the whole gap
    assert p.distance_m[mine & in_gap].max() <= 1.0


def test_seed_airsim_range_error_beats_triangulation_by_far() -> None:
    _, ev = _run("seed-airsim", 1, pixel_sigma_px=1.0)
    assert ev.mean_range_error_pct <= 3.0  # target 3 %; measured 2.3 %
    assert ev.num_switches == 0


def test_seed_airsim_paper_band_at_two_pixels() -> None:
    _, ev = _run("seed-airsim", 2, pixel_sigma_px=2.0, range_m=(5.7, 7.7))
    assert range_error_in_band(ev, 5.7, 7.7) <= 4.0  # target 4 % (the paper: 23 %)


def test_swarm50_short_flight_identity_and_consistency() -> None:
    _, ev = _run("swarm-50", 1, duration_s=10.0, pixel_sigma_px=0.5)
    assert ev.mota >= 0.97  # 10 s: the start-up frames weigh three times more than in the 30 s figure
    assert ev.num_switches <= 2
    assert ev.position_rmse_m <= 0.04  # the target; measured 0.035 on this flight
    _, ev1 = _run("swarm-50", 2, duration_s=10.0)
    assert 2.0 <= ev1.mean_nees_confirmed <= 4.5


def test_swarm50_turn_rate_lowers_the_position_error() -> None:
    # The turning part of the acceleration input (tracker.motion.turn_rate_evidence): on a
    # 10 s flight, 0.033 m with it and 0.042 m without (seeds 1 and 2: 19 % and 5 % lower).
    _, on = _run("swarm-50", 3, duration_s=10.0, pixel_sigma_px=0.5)
    _, off = _run("swarm-50", 3, config={"turn_tau_s": 0.0}, duration_s=10.0, pixel_sigma_px=0.5)
    assert on.position_rmse_m <= 0.9 * off.position_rmse_m
    assert on.num_switches <= off.num_switches and on.mota >= off.mota - 0.002


def test_swarm50_merged_blob_keeps_identities() -> None:
    # Seed 5: two drones at 35 and 46 m merge into one blob in the right image for a second
    # while one of them also misses its left detection; the split-view merge and then the
    # pairing-swap test remove their tracks as ghosts. Removed confirmed tracks stay
    # re-acquirable and the new tracks on their detections take their IDs back: 0 ID
    # switches (3 before).
    _, ev = _run("swarm-50", 5, pixel_sigma_px=0.5)
    assert ev.num_switches <= 1 and ev.mota >= 0.99


def test_swarm50_one_view_drones_paired_into_a_ghost_are_separated() -> None:
    # Seed 6: at 8.6 s a drone at 41 m seen only by the left camera and one at 15 m seen only
    # by the right pair into an epipolar-consistent ghost, 1.3-2.3 m off the near drone for
    # 2 s (56 false positives, as many misses). Their boxes disagree with any one range; the
    # size evidence hands the near drone's detection to its own pair as soon as its second
    # view appears: 19 false positives in all (62 before), MOTA 0.991 (0.989).
    _, ev = _run("swarm-50", 6, pixel_sigma_px=0.5)
    assert ev.num_false_positives <= 35 and ev.num_switches == 0 and ev.mota >= 0.99


# ------------------------------------------------------------------ data the tracker was not tuned on
def test_unsynchronised_random_rig_at_default_settings() -> None:
    # random seed 7 (a development seed): 3 cameras at 50 / 59.94 / 25 fps with clock offsets,
    # point detections, heavy-tailed noise; one of the cameras never sees the drone.
    s, ev = _run("random", 7)
    assert ev.mota >= 0.95  # measured 0.996
    assert ev.num_switches == 0


def test_consumer_network_keeps_one_id_and_a_metre_where_two_cameras_see_the_drone() -> None:
    s, ev = _run("consumer-network", 0, duration_s=40.0)
    multi = set(s.truth.frame[s.truth.visible_views >= 2].tolist())  # one drone: a frame is a truth row
    matched = set(ev.pairs.frame.tolist())  # matches within 1 m
    assert ev.num_track_ids <= 2
    assert ev.num_switches <= 1
    assert len(matched & multi) >= 0.95 * len(multi)


@pytest.mark.parametrize("sigma", [0.5, 3.0])
def test_the_pixel_noise_estimate_finds_the_detectors_noise(sigma: float) -> None:
    s = build_scenario("swarm-50", seed=1, pixel_sigma_px=sigma)  # 30 s: the estimate starts at 2 px
    frames = frames_from_table(
        s.rig, s.detections, n_frames=s.meta["n_frames"], fps=s.meta["params"]["fps"], dropped=s.meta["dropped_frames"]
    )
    tracker = MultiDroneTracker(s.rig, TrackerConfig())  # starts from 2 px, knows nothing
    for f in frames:
        tracker.step(f)
    for estimate in tracker.pixel_sigma_px.values():
        assert 0.85 * sigma < estimate < 1.25 * sigma
