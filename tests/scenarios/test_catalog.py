"""Named scenarios: every one builds, is deterministic and keeps its promises."""

from __future__ import annotations

import numpy as np
import pytest

from geometry.errors import InputError
from scenarios.catalog import SCENARIOS, ScenarioSpec, build_scenario, list_scenarios, rig_centre

SHORT = {"duration_s": 3.0}
#: The synchronised scenarios (frame k at k / fps for every camera); the randomised
#: unsynchronised ones are tested in tests/scenarios/test_random_suite.py.
SYNCHRONISED = [name for name, spec in SCENARIOS.items() if isinstance(spec, ScenarioSpec)]


def _per_drone(scenario, column):
    n = scenario.meta["params"]["n_drones"]
    return getattr(scenario.truth, column).reshape(-1, n, *getattr(scenario.truth, column).shape[1:])


def _views_brute_force(rig, pts):
    """Cameras whose image contains each point, from K, R, t directly."""
    count = np.zeros(len(pts), dtype=np.int64)
    for cam in rig.cameras:
        xc = pts @ cam.R.T + cam.t
        uv = xc[:, :2] / xc[:, 2:3] @ np.diag(np.diag(cam.K)[:2]) + cam.K[:2, 2]
        count += (xc[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height)
    return count


@pytest.mark.parametrize("name", SYNCHRONISED)
def test_every_scenario_builds_with_consistent_tables(name):
    overrides = dict(SHORT, n_drones=120) if name == "lightshow-1000" else SHORT
    s = build_scenario(name, seed=0, **overrides)
    n, frames = s.meta["params"]["n_drones"], s.meta["n_frames"]
    assert frames == 90 and len(s.truth) == n * frames
    np.testing.assert_array_equal(s.truth.frame, np.repeat(np.arange(frames), n))
    np.testing.assert_array_equal(s.truth.drone_id, np.tile(np.arange(n), frames))
    np.testing.assert_allclose(s.truth.time_s, s.truth.frame / 30.0)
    assert set(np.unique(s.detections.camera)) <= set(s.rig.names)
    assert np.all(s.detections.truth_id < n)
    if not s.meta["occlusions"]:
        np.testing.assert_array_equal(s.truth.visible_views, _views_brute_force(s.rig, s.truth.position))
    assert len(s.meta["motions"]) == n


def test_default_drone_counts_and_durations():
    expected = {
        "seed-airsim": (4, 20.0),
        "crossing": (4, 10.0),
        "occlusion": (3, 10.0),
        "maneuver": (5, 20.0),
        "swarm-50": (50, 30.0),
        "lightshow-1000": (1000, 10.0),
        "random": (None, 20.0),
        "consumer-network": (1, 240.0),
        "swarm-1000": (1000, 10.0),
    }
    assert {k: (s.n_drones, s.duration_s) for k, s in SCENARIOS.items()} == expected
    names = [name for name, _ in list_scenarios()]
    assert names == list(SCENARIOS)
    assert all(desc and "\n" not in desc for _, desc in list_scenarios())


def test_same_seed_same_tables_different_seed_differs():
    a = build_scenario("seed-airsim", seed=4, duration_s=2.0)
    b = build_scenario("seed-airsim", seed=4, duration_s=2.0)
    c = build_scenario("seed-airsim", seed=5, duration_s=2.0)
    for col in ("frame", "time_s", "drone_id", "position", "velocity", "visible_views"):
        np.testing.assert_array_equal(getattr(a.truth, col), getattr(b.truth, col))
    for col in ("frame", "camera", "centers_px", "sizes_px", "scores", "truth_id"):
        np.testing.assert_array_equal(getattr(a.detections, col), getattr(b.detections, col))
    assert not np.allclose(a.truth.position, c.truth.position)


def test_sensor_overrides_do_not_change_trajectories():
    a = build_scenario("maneuver", seed=2, duration_s=2.0)
    b = build_scenario(
        "maneuver",
        seed=2,
        duration_s=2.0,
        pixel_sigma_px=3.0,
        p_detect=0.5,
        clutter_per_image=4.0,
        drop_prob=0.3,
        merge_px=0.0,
    )
    np.testing.assert_array_equal(a.truth.position, b.truth.position)
    np.testing.assert_array_equal(a.truth.velocity, b.truth.velocity)
    assert len(a.detections) != len(b.detections)


def test_unknown_scenario_and_override_list_the_valid_ones():
    with pytest.raises(InputError, match="seed-airsim") as err:
        build_scenario("nope", seed=0)
    assert "lightshow-1000" in str(err.value)
    with pytest.raises(InputError, match="pixel_sigma_px") as err:
        build_scenario("crossing", seed=0, pixel_sigma=2.0)
    assert "pixel_sigma" in str(err.value) and "range_m" in str(err.value)


@pytest.mark.parametrize(
    "override",
    [
        {"n_drones": 0},
        {"n_drones": 2.5},
        {"range_m": (5, 3)},
        {"range_m": 4},
        {"duration_s": -1},
        {"fps": 0},
        {"p_detect": 2},
    ],
)
def test_bad_override_values_are_rejected_by_name(override):
    with pytest.raises(InputError, match=next(iter(override))):
        build_scenario("seed-airsim", seed=0, **override)


def test_seed_must_be_a_non_negative_integer():
    with pytest.raises(InputError, match="seed"):
        build_scenario("seed-airsim", seed=-1)


@pytest.mark.parametrize("seed", range(4))
def test_seed_airsim_stays_in_the_evaluation_band_for_the_whole_flight(seed):
    s = build_scenario("seed-airsim", seed=seed, range_m=(5.7, 7.7))  # default 20 s
    assert s.meta["n_frames"] == 600
    r = np.linalg.norm(s.truth.position - rig_centre(s.rig), axis=1)
    assert r.min() >= 5.7 and r.max() <= 7.7
    assert np.all(s.truth.visible_views == 2)
    assert s.truth.position[:, 2].min() >= -2.0 and s.truth.position[:, 2].max() <= 3.0


def test_seed_airsim_default_is_gentle_and_in_band():
    s = build_scenario("seed-airsim", seed=11)
    rig = s.rig
    assert [c.focal_px for c in rig.cameras] == [960.0, 960.0]
    assert (rig.cameras[0].width, rig.cameras[0].height) == (1920, 1080)
    np.testing.assert_allclose(np.linalg.norm(rig.cameras[1].center_world - rig.cameras[0].center_world), 0.12)
    np.testing.assert_allclose(rig.cameras[0].R[2], [0, 1, 0], atol=1e-12)
    r = np.linalg.norm(s.truth.position - rig_centre(rig), axis=1)
    assert r.min() >= 3.0 and r.max() <= 12.0
    speed = np.linalg.norm(s.truth.velocity, axis=1)
    assert speed.max() <= 1.5 + 1e-9
    assert np.all(s.truth.visible_views == 2)


def test_occlusion_hides_drone_zero_from_the_right_camera_for_two_seconds():
    s = build_scenario("occlusion", seed=3)
    assert s.meta["occlusions"] == [{"drone_id": 0, "camera": "right", "t0_s": 4.0, "t1_s": 6.0}]
    det, truth = s.detections, s.truth
    gap = (det.time_s >= 4.0) & (det.time_s <= 6.0)
    assert not np.any(gap & (det.truth_id == 0) & (det.camera == "right"))
    assert np.sum(gap & (det.truth_id == 0) & (det.camera == "left")) > 0.8 * 61
    outside = ~gap & (det.truth_id == 0) & (det.camera == "right")
    assert outside.sum() > 0.8 * (300 - 61)
    t_gap = (truth.time_s >= 4.0) & (truth.time_s <= 6.0)
    assert np.all(truth.visible_views[t_gap & (truth.drone_id == 0)] == 1)
    assert np.all(truth.visible_views[~t_gap | (truth.drone_id != 0)] == 2)
    np.testing.assert_allclose(np.linalg.norm(s.rig.cameras[1].center_world - s.rig.cameras[0].center_world), 1.0)


def test_crossing_drones_meet_and_merge_at_mid_flight():
    s = build_scenario("crossing", seed=1)
    pos = _per_drone(s, "position")  # (F, N, 3)
    mid = s.meta["n_frames"] // 2
    gaps = np.linalg.norm(pos[mid][:, None] - pos[mid][None], axis=2)
    assert gaps.max() <= 0.35
    assert np.linalg.norm(pos[0][:, None] - pos[0][None], axis=2)[np.triu_indices(4, 1)].min() > 3.0
    speed = np.linalg.norm(_per_drone(s, "velocity")[0], axis=1)
    assert np.all((speed >= 2.0) & (speed <= 4.1))
    r = np.linalg.norm(pos[mid].mean(axis=0) - rig_centre(s.rig))
    assert 14.0 <= r <= 16.0
    at_mid = s.detections.select((s.detections.frame == mid) & (s.detections.truth_id >= 0))
    assert at_mid.merged_count.max() >= 2


def test_maneuver_is_sharp_but_within_two_g():
    s = build_scenario("maneuver", seed=0)
    vel = _per_drone(s, "velocity")
    accel = np.linalg.norm(np.diff(vel, axis=0), axis=2) * 30.0  # mean acceleration over each frame
    assert accel.max() <= 2 * 9.80665 * (1 + 1e-9)
    assert accel.max() >= 9.0
    r = np.linalg.norm(s.truth.position - rig_centre(s.rig), axis=1)
    assert r.min() >= 15.0 and r.max() <= 40.0
    assert np.all(s.truth.visible_views == 2)


def test_swarm_mixes_motions_with_fly_throughs():
    s = build_scenario("swarm-50", seed=0, duration_s=10.0)
    motions = s.meta["motions"]
    assert {"hover", "constant-velocity", "coordinated-turn", "random-maneuver", "fly-through"} <= set(motions)
    views = _per_drone(s, "visible_views")
    for i in np.flatnonzero(np.array(motions) == "fly-through"):
        assert views[0, i] == 0 and views[-1, i] == 0 and views[:, i].max() == 2
    assert np.linalg.norm(s.truth.velocity, axis=1).max() <= 8.0 + 1e-9
    others = np.array(motions) != "fly-through"
    r = np.linalg.norm(_per_drone(s, "position")[:, others] - rig_centre(s.rig), axis=2)
    assert r.min() >= 5.0 and r.max() <= 60.0


def test_lightshow_formations_are_spaced_and_in_view():
    s = build_scenario("lightshow-1000", seed=0, n_drones=300, duration_s=10.0)
    pos = _per_drone(s, "position")
    for k in (0, 150, 299):  # in formation (grid, ring) and holding
        d = np.linalg.norm(pos[k][:, None] - pos[k][None], axis=2)
        assert d[np.triu_indices(300, 1)].min() >= 2.0
    assert len(s.rig) == 3 and np.all(s.truth.visible_views == 3)
    r = np.linalg.norm(pos.mean(axis=1) - rig_centre(s.rig), axis=1)
    assert np.all((r > 80) & (r < 150))
    assert np.linalg.norm(s.truth.velocity, axis=1).max() < 20.0


def test_drop_prob_override_drops_camera_frames():
    s = build_scenario("seed-airsim", seed=0, duration_s=5.0, drop_prob=0.3)
    for name, dropped in s.meta["dropped_frames"].items():
        assert dropped, name
        assert not np.any(np.isin(s.detections.frame[s.detections.camera == name], dropped))
    assert len(s.truth) == 4 * 150


def _axis_meeting_point(cam_a, cam_b):
    """Midpoint of the shortest segment between the two optical axes (least squares)."""
    ca, cb, da, db = cam_a.center_world, cam_b.center_world, cam_a.R[2], cam_b.R[2]
    s, t = np.linalg.lstsq(np.column_stack([da, -db]), cb - ca, rcond=None)[0]
    return 0.5 * (ca + s * da + cb + t * db), np.linalg.norm(ca + s * da - cb - t * db)


def test_swarm_rig_converges_so_the_shared_view_starts_near_five_metres():
    rig = build_scenario("swarm-50", seed=0, duration_s=0.1, n_drones=1).rig
    np.testing.assert_allclose([c.center_world for c in rig.cameras], [[-5, 0, 0], [5, 0, 0]], atol=1e-12)
    assert [c.focal_px for c in rig.cameras] == [1400.0, 1400.0]
    meet, miss = _axis_meeting_point(*rig.cameras)
    assert miss < 1e-9 and meet[0] == pytest.approx(0, abs=1e-9) and meet[2] == pytest.approx(0, abs=1e-9)
    assert 15.0 <= meet[1] <= 40.0
    ahead = np.array([[0.0, y, 0.0] for y in (4.0, 5.5, 10.0, 30.0, 60.0)])
    np.testing.assert_array_equal(_views_brute_force(rig, ahead), [0, 2, 2, 2, 2])
    # a parallel 10 m pair would not see 5.5 m or 7 m ahead with both cameras
    wide = np.array([[x, 60.0, 0.0] for x in (-20.0, 20.0)])
    np.testing.assert_array_equal(_views_brute_force(rig, wide), [2, 2])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_swarm_drones_other_than_fly_throughs_are_seen_by_both_cameras_all_flight(seed):
    s = build_scenario("swarm-50", seed=seed)  # default 30 s
    motions = np.array(s.meta["motions"])
    views = _per_drone(s, "visible_views")
    steady = motions != "fly-through"
    assert steady.sum() >= 45
    assert np.all(views[:, steady] == 2), np.flatnonzero(np.any(views[:, steady] != 2, axis=0))
    assert np.mean(s.truth.visible_views == 2) >= 0.85
    r = np.linalg.norm(_per_drone(s, "position")[:, steady] - rig_centre(s.rig), axis=2)
    assert r.min() >= 5.0 and r.max() <= 60.0


@pytest.fixture(scope="module")
def lightshow():
    return build_scenario("lightshow-1000", seed=1, fps=10.0)  # 1000 drones, 10 s, grid -> ring -> sphere


def test_lightshow_has_three_non_collinear_cameras_seeing_every_drone(lightshow):
    rig = lightshow.rig
    assert rig.names == ("left", "right", "top")
    assert all(c.focal_px == 1400.0 and (c.width, c.height) == (1920, 1080) for c in rig.cameras)
    a, b, c = (cam.center_world for cam in rig.cameras)
    assert 0.5 * np.linalg.norm(np.cross(b - a, c - a)) > 10.0
    assert np.all(lightshow.truth.visible_views == 3)
    np.testing.assert_array_equal(lightshow.truth.visible_views, _views_brute_force(rig, lightshow.truth.position))


def _fundamental(cam_a, cam_b):
    """F with x_b^T F x_a = 0 for pixels of one point, from K, R, t directly."""
    r = cam_b.R @ cam_a.R.T
    t = cam_b.t - r @ cam_a.t
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return np.linalg.inv(cam_b.K).T @ tx @ r @ np.linalg.inv(cam_a.K)


def _line_distance_px(cam_a, cam_b, pts):
    """(N, N) distance (px) of point j in camera b from the epipolar line of point i of camera a."""

    def pix(cam):
        xc = pts @ cam.R.T + cam.t
        return np.column_stack([(xc @ cam.K.T)[:, :2] / xc[:, 2:3], np.ones(len(pts))])

    lines = pix(cam_a) @ _fundamental(cam_a, cam_b).T
    return np.abs(lines @ pix(cam_b).T) / np.linalg.norm(lines[:, :2], axis=1)[:, None]


def test_lightshow_top_camera_separates_drones_sharing_a_left_right_epipolar_line(lightshow):
    left, right, top = lightshow.rig.cameras
    grid = _per_drone(lightshow, "position")[0]  # grid formation facing the rig
    row = np.flatnonzero(np.abs(grid[:, 2] - grid[0, 2]) < 0.5)  # drones of one grid row
    assert row.size >= 20
    pts = grid[row]
    off = ~np.eye(row.size, dtype=bool)
    # left/right: every drone of the row lies (within jitter) on every other one's epipolar line
    assert _line_distance_px(left, right, pts)[off].max() < 3.0
    # left/top: only the true partner lies on the line
    d = _line_distance_px(left, top, pts)
    assert np.diag(d).max() < 1e-6 and d[off].min() > 10.0


def test_lightshow_two_camera_variant_is_the_old_rig_with_the_same_flight():
    two = build_scenario("lightshow-1000", seed=4, n_drones=100, duration_s=2.0, n_cameras=2)
    three = build_scenario("lightshow-1000", seed=4, n_drones=100, duration_s=2.0)
    assert two.rig.names == ("left", "right") and len(three.rig) == 3
    tilt = np.deg2rad(17.0)
    for cam, x in zip(two.rig.cameras, (-10.0, 10.0)):
        np.testing.assert_allclose(cam.center_world, [x, 0, 0], atol=1e-12)
        np.testing.assert_allclose(cam.R[2], [0, np.cos(tilt), np.sin(tilt)], atol=1e-12)
    for cam_two, cam_three in zip(two.rig.cameras, three.rig.cameras[:2]):
        np.testing.assert_array_equal(cam_two.R, cam_three.R)
    np.testing.assert_array_equal(two.truth.position, three.truth.position)
    assert np.all(two.truth.visible_views == 2)
    assert two.meta["params"]["n_cameras"] == 2 and three.meta["params"]["n_cameras"] == 3


@pytest.mark.parametrize("value", [1, 4, 2.0, True, "3"])
def test_n_cameras_must_be_two_or_three(value):
    with pytest.raises(InputError, match="n_cameras"):
        build_scenario("lightshow-1000", seed=0, n_drones=10, duration_s=0.1, n_cameras=value)


def test_n_cameras_is_a_lightshow_only_override():
    with pytest.raises(InputError, match="n_cameras"):
        build_scenario("swarm-50", seed=0, n_cameras=3)
