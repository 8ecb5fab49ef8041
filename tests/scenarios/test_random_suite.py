"""The randomised scenarios: ``random`` and ``consumer-network`` (scenarios/random_suite.py).

Both have unsynchronised cameras: each exposes at ``offset + k / fps`` and its images go
to the nearest tick of a common clock at the highest camera rate. The tests check the
timing model, that detections are projections of the truth at their exposure time (not
at the tick), the heavy-tailed noise, the drawn ranges and the consumer network's
multi-view coverage.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from geometry.builders import look_at_camera
from geometry.camera import Camera
from geometry.errors import InputError
from scenarios import random_suite as rs
from scenarios.catalog import SCENARIOS, SuiteSpec, build_scenario

NTSC = {25.0, rs.NTSC_30, 50.0, rs.NTSC_60}


@pytest.fixture(scope="module")
def consumer():
    """The default 4-minute consumer-network flight (one drone)."""
    return build_scenario("consumer-network", seed=1)


@pytest.fixture(scope="module")
def boxes6():
    """random seed 2: six cameras at 25, 29.97, 50 and 59.94 fps, box detections, 2 drones."""
    return build_scenario("random", seed=2)


def _interp_truth(s, drone: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Truth position of each ``drone[i]`` at time ``t[i]``, linearly interpolated between ticks."""
    n = s.meta["params"]["n_drones"]
    times = s.truth.time_s.reshape(-1, n)[:, 0]
    pos = s.truth.position.reshape(-1, n, 3)
    out = np.empty((drone.size, 3))
    for i in np.unique(drone):
        m = drone == i
        out[m] = np.column_stack([np.interp(t[m], times, pos[:, i, k]) for k in range(3)])
    return out


def _single(s, cam: str):
    """Rows of camera ``cam`` that are one drone's detection (not clutter, not merged)."""
    d = s.detections
    return (d.camera == cam) & (d.truth_id >= 0) & (d.merged_count == 1)


def _residuals(s, cam: Camera, at: str = "t_obs_s") -> tuple[np.ndarray, np.ndarray]:
    m = _single(s, cam.name)
    t = getattr(s.detections, at)[m]
    truth_px = cam.project(_interp_truth(s, s.detections.truth_id[m], t))
    return np.linalg.norm(s.detections.centers_px[m] - truth_px, axis=1), m


# ----------------------------------------------------------------------------- catalog
def test_both_scenarios_are_in_the_catalog_with_their_overrides():
    assert isinstance(SCENARIOS["random"], SuiteSpec) and isinstance(SCENARIOS["consumer-network"], SuiteSpec)
    assert SCENARIOS["random"].overrides["n_drones"] is None  # drawn from the seed
    assert SCENARIOS["consumer-network"].overrides["n_drones"] == 1
    assert SCENARIOS["consumer-network"].overrides["duration_s"] == 240.0


def test_same_seed_same_tables_and_meta_other_seed_differs():
    for name, kw in (("random", {}), ("consumer-network", {"duration_s": 20.0})):
        a, b, c = (build_scenario(name, seed=sd, **kw) for sd in (7, 7, 8))
        for col in ("frame", "time_s", "drone_id", "position", "velocity", "visible_views"):
            np.testing.assert_array_equal(getattr(a.truth, col), getattr(b.truth, col))
        for col in (
            "frame",
            "time_s",
            "camera",
            "centers_px",
            "sizes_px",
            "scores",
            "truth_id",
            "merged_count",
            "t_obs_s",
        ):
            np.testing.assert_array_equal(getattr(a.detections, col), getattr(b.detections, col))
        assert json.dumps(a.meta, sort_keys=True) == json.dumps(b.meta, sort_keys=True)  # also: meta is plain JSON
        assert a.rig.cameras[0] == b.rig.cameras[0] and not a.rig.cameras[0] == c.rig.cameras[0]
        assert len(a.detections) != len(c.detections) or not np.array_equal(
            a.detections.centers_px, c.detections.centers_px
        )


def test_sensor_overrides_keep_the_flight_and_n_drones_keeps_the_first_drones():
    a = build_scenario("random", seed=5)
    b = build_scenario("random", seed=5, pixel_sigma_px=2.0, p_detect=0.5, clutter_per_image=0.0, drop_prob=0.1)
    np.testing.assert_array_equal(a.truth.position, b.truth.position)
    assert all(c["pixel_sigma_px"] == 2.0 and c["p_detect"] == 0.5 for c in b.meta["cameras"].values())
    assert np.all(b.detections.truth_id >= 0)  # no clutter
    one = build_scenario("consumer-network", seed=3, duration_s=20.0)
    four = build_scenario("consumer-network", seed=3, duration_s=20.0, n_drones=4)
    assert four.meta["params"]["n_drones"] == 4 and len(four.truth) == 4 * len(one.truth)
    np.testing.assert_array_equal(four.truth.position.reshape(-1, 4, 3)[:, 0], one.truth.position)
    sep = np.linalg.norm(four.truth.position.reshape(-1, 4, 1, 3) - four.truth.position.reshape(-1, 1, 4, 3), axis=-1)
    assert sep[:, ~np.eye(4, dtype=bool)].min() >= 2.9  # overlaid flights never collide


@pytest.mark.parametrize(
    "name, override, needle",
    [
        ("random", {"n_cameras": 7}, "n_cameras"),
        ("random", {"points": "yes"}, "points"),
        ("random", {"range_m": (50, 10)}, "range_m"),
        ("random", {"n_drones": 0}, "n_drones"),
        ("consumer-network", {"fps": 30.0}, "multiview_target"),
        ("consumer-network", {"p_detect": 1.5}, "p_detect"),
    ],
)
def test_bad_overrides_are_rejected_by_name(name, override, needle):
    with pytest.raises(InputError, match=needle):
        build_scenario(name, seed=0, **override)


# ----------------------------------------------------------------------------- drawn ranges
def test_random_draws_stay_in_their_ranges_over_many_seeds():
    setups = [rs.random_setup(seed) for seed in range(100)]
    n_cams = np.array([len(s.rig) for s in setups])
    assert n_cams.min() == 2 and n_cams.max() == 6 and np.mean(n_cams <= 3) >= 0.6
    assert {True, False} == {s.points for s in setups}
    drones = np.array([s.n_drones for s in setups])
    assert drones.min() == 1 and drones.max() == 30 and np.median(drones) <= 8
    baselines = np.array([s.baseline_m for s in setups])
    assert 0.09 <= baselines.min() < 0.5 and 20.0 < baselines.max() <= 55.0
    aspect = []
    for s in setups:
        assert s.min_disparity_px >= rs.MIN_DISPARITY_PX - 1e-9  # the far end of the band still triangulates
        centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
        assert 0.0 < s.range_m[0] < s.volume_distance_m < s.range_m[1]
        for cam, off, sen in zip(s.rig.cameras, s.offsets_s, s.sensors):
            fx, fy = cam.K[0, 0], cam.K[1, 1]
            assert 600 * 0.97 <= min(fx, fy) and max(fx, fy) <= 2500 * 1.03
            aspect.append(fx / fy)
            assert (cam.width, cam.height) in rs.IMAGE_SIZES
            assert cam.dist.size == 5 and abs(cam.dist[0]) <= 0.15 and abs(cam.dist[1]) <= 0.05
            assert np.all(np.abs(cam.dist[2:4]) <= 1e-3) and abs(cam.dist[4]) <= 0.01
            assert cam.fps in rs.FPS_CHOICES and abs(off) <= 0.02
            # z-up world: looking roughly horizontally or up at the volume, image upright, volume in view
            assert -0.2 <= cam.R[2][2] <= math.sin(math.radians(45)) and cam.R[1][2] < 0
            px = cam.project(s.volume_centre[None])[0]
            assert 0 < px[0] < cam.width and 0 < px[1] < cam.height
            assert 0.3 <= sen.pixel_sigma_px <= 4.0 and 0.03 <= sen.outlier_fraction <= 0.10
            assert 3.0 <= sen.outlier_scale <= 6.0 and 0.7 <= sen.p_detect <= 0.99 and 0 <= sen.clutter_per_image <= 3
        assert np.linalg.norm(s.volume_centre - centre) == pytest.approx(s.volume_distance_m, rel=1e-6)
    aspect = np.abs(np.log(aspect))
    assert aspect.max() <= math.log(1 / 0.96) + 1e-9 and np.mean(aspect > 0.005) > 0.2  # some non-square pixels, <= 4 %
    fps = {c.fps for s in setups for c in s.rig.cameras}
    assert fps == set(rs.FPS_CHOICES)
    assert any(np.any(np.abs(c.dist[:2]) > 0.05) for s in setups for c in s.rig.cameras)  # lenses distort


def test_lens_visibility_rejects_points_the_distortion_folds_into_the_image():
    base = look_at_camera("c", (0, 0, 0), (0, 1, 0), focal_px=875.0, width=1920, height=1080)
    cam = Camera("c", 1920, 1080, base.K, np.array([-0.26, 0.075, 0.0, 0.0, -0.009]), base.R, base.t)
    r_max = rs._monotonic_radius(cam.dist)
    assert 1.5 < r_max < 2.2
    angles = np.radians(np.linspace(55.0, 80.0, 251))
    off_axis = np.column_stack([np.tan(angles), np.ones_like(angles), np.zeros_like(angles)])  # right of the axis
    folded = cam.is_visible(off_axis) & (angles > math.atan(r_max))
    assert folded.any()  # the polynomial folds points far outside the field of view back into the image ...
    assert not rs._in_view(cam, r_max, off_axis[folded])[0].any()  # ... which the scenarios do not accept
    inside = angles < math.atan(960 / 875) * 0.9
    np.testing.assert_array_equal(rs._in_view(cam, r_max, off_axis[inside])[0], cam.is_visible(off_axis[inside]))


# ----------------------------------------------------------------------------- timing
def test_exposure_schedule_is_nearest_tick_and_one_image_per_tick():
    for fps, offset in ((25.0, 0.013), (rs.NTSC_30, -0.019), (rs.NTSC_60, 0.004), (60.0, -0.008)):
        tick, t = rs.exposure_schedule(fps, offset, 60.0, 600)
        k = (t - offset) * fps
        np.testing.assert_allclose(k, np.round(k), atol=1e-6)
        assert np.all(np.diff(np.round(k)) == 1)  # consecutive exposures, none skipped
        assert np.all(np.diff(tick) >= 1) and tick[0] >= 0 and tick[-1] <= 599
        assert np.max(np.abs(t - tick / 60.0)) <= 0.5 / 60.0 + 1e-12
    with pytest.raises(InputError):
        rs.exposure_schedule(60.0, 0.0, 50.0, 10)


def test_t_obs_is_the_exposure_schedule_within_half_a_tick(boxes6):
    s = boxes6
    d = s.detections
    tick_hz = s.meta["params"]["fps"]
    assert tick_hz == max(c.fps for c in s.rig.cameras)
    np.testing.assert_allclose(s.truth.time_s, s.truth.frame / tick_hz)
    np.testing.assert_allclose(d.time_s, d.frame / tick_hz)
    assert np.max(np.abs(d.t_obs_s - d.time_s)) <= 0.5 / tick_hz + 1e-9
    assert len({round(c.fps, 3) for c in s.rig.cameras}) >= 3
    for cam in s.rig.cameras:
        info = s.meta["cameras"][cam.name]
        m = d.camera == cam.name
        k = (d.t_obs_s[m] - info["offset_s"]) * info["fps"]
        np.testing.assert_allclose(k, np.round(k), atol=1e-6)  # exactly offset + k / fps
        tick, t_exp = rs.exposure_schedule(info["fps"], info["offset_s"], tick_hz, s.meta["n_frames"])
        frames, first = np.unique(d.frame[m], return_index=True)
        np.testing.assert_array_equal(d.t_obs_s[m][first], t_exp[np.searchsorted(tick, frames)])
        present = np.setdiff1d(np.arange(s.meta["n_frames"]), s.meta["dropped_frames"][cam.name])
        assert set(frames.tolist()) <= set(present.tolist()) <= set(tick.tolist())
        assert present.size == info["n_images"]
        assert info["fps"] == cam.fps and abs(info["offset_s"]) <= 0.02
        if info["fps"] < tick_hz - 1:  # a slower camera misses ticks
            assert len(s.meta["dropped_frames"][cam.name]) >= 0.1 * s.meta["n_frames"]


def test_frames_from_table_leaves_out_cameras_without_an_image(consumer):
    from swarmtrack.pipeline import frames_from_table

    s = consumer
    frames = frames_from_table(
        s.rig, s.detections, n_frames=300, fps=s.meta["params"]["fps"], dropped=s.meta["dropped_frames"]
    )
    counts = {name: 0 for name in s.rig.names}
    for f in frames:
        assert f.time_s == pytest.approx(f.frame / s.meta["params"]["fps"])
        for name in f.views:
            counts[name] += 1
    rates = {name: s.meta["cameras"][name]["fps"] for name in s.rig.names}
    for name, n in counts.items():  # images delivered ~ the camera's own rate
        assert n == pytest.approx(300 * rates[name] / s.meta["params"]["fps"], rel=0.03)


# ----------------------------------------------------------------------------- detections
def test_detections_are_projections_at_the_exposure_time_within_the_noise(consumer, boxes6):
    for s in (consumer, boxes6):
        for cam in s.rig.cameras:
            info = s.meta["cameras"][cam.name]
            r, _ = _residuals(s, cam)
            assert r.size > 100
            assert np.median(r) == pytest.approx(info["pixel_median_px"], rel=0.15)
            assert np.quantile(r, 0.99) <= 4.0 * info["pixel_sigma_px"] * info["outlier_scale"]
    # the exposure time matters: the detections sit where the drone was at t_obs, not at the
    # tick; along the direction from the one projection to the other, the mean error is ~0
    # (boxes6's drones are slow and far: too little shift to tell, so the consumer network only)
    for s in (consumer,):
        d = s.detections
        along, shift = [], []
        for cam in s.rig.cameras:
            m = _single(s, cam.name)
            at_obs = cam.project(_interp_truth(s, d.truth_id[m], d.t_obs_s[m]))
            at_tick = cam.project(_interp_truth(s, d.truth_id[m], d.time_s[m]))
            step = np.linalg.norm(at_tick - at_obs, axis=1)
            ok = step > 1e-3
            u = (at_tick - at_obs)[ok] / step[ok, None]
            along.append(np.sum((d.centers_px[m][ok] - at_obs[ok]) * u, axis=1))
            shift.append(step[ok])
        along_all = np.concatenate(along)
        a, b = float(np.mean(along_all)), float(np.mean(np.concatenate(shift)))
        se = float(np.std(along_all)) / math.sqrt(along_all.size)
        assert b > 6 * se  # the clocks are far enough apart to tell (px)
        assert abs(a) < 0.15 * b + 3 * se  # projections at the tick time would give a ~ b


def test_noise_is_heavy_tailed(consumer, boxes6):
    rng = np.random.default_rng(0)
    sensor = rs.CameraSensor(1.5, 0.06, 4.0, math.inf, 1.0, 0.0, 0.0)
    e = np.hypot(*rs.heavy_tailed_noise(rng, 200_000, sensor).T)
    assert np.median(e) == pytest.approx(sensor.median_error_px, rel=0.01)
    assert np.mean(e > 3.5 * 1.5) == pytest.approx(
        0.94 * math.exp(-(3.5**2) / 2) + 0.06 * math.exp(-(3.5**2) / 32), rel=0.05
    )
    for s in (consumer, boxes6):
        z, far, gauss = [], [], 0.0
        for cam in s.rig.cameras:
            info = s.meta["cameras"][cam.name]
            r, _ = _residuals(s, cam)
            r = r[r < 0.9 * min(cam.width, cam.height)]  # image-edge clipping aside
            z.append(r / info["pixel_sigma_px"])
            k, eps = info["outlier_scale"], info["outlier_fraction"]
            far.append(r.size * ((1 - eps) * math.exp(-(3.5**2) / 2) + eps * math.exp(-(3.5**2) / (2 * k * k))))
            gauss += r.size * math.exp(-(3.5**2) / 2)
            if info["max_error_px"] is not None:
                assert r.max() <= info["max_error_px"] + 0.5  # + interpolation of the truth
        beyond = int(np.sum(np.concatenate(z) > 3.5))
        assert beyond == pytest.approx(sum(far), rel=0.35)
        assert beyond > 5 * gauss  # a Gaussian would almost never be this far out


def test_points_have_zero_size_and_boxes_scale_with_range(consumer, boxes6):
    assert np.all(consumer.detections.sizes_px == 0) and consumer.meta["detection_kind"] == "point"
    pts = build_scenario("random", seed=11, points=True, duration_s=3.0)
    assert np.all(pts.detections.sizes_px == 0) and pts.meta["params"]["points"] is True
    d = boxes6.detections
    assert boxes6.meta["detection_kind"] == "box" and np.all(d.sizes_px >= 1.0)
    single = (d.truth_id >= 0) & (d.merged_count == 1)
    depth = np.array(
        [
            boxes6.rig.camera(c).to_camera(p[None])[0, 2]
            for c, p in zip(d.camera[single], _interp_truth(boxes6, d.truth_id[single], d.t_obs_s[single]))
        ]
    )
    fx = np.array([boxes6.rig.camera(c).K[0, 0] for c in d.camera[single]])
    expect = np.maximum(fx * boxes6.meta["params"]["drone_size_m"] / depth, 1.0)
    np.testing.assert_allclose(d.sizes_px[single, 0], expect, rtol=2e-3)  # truth interpolated between ticks


def test_clutter_and_merged_blobs_are_labelled():
    s = build_scenario("random", seed=4, duration_s=4.0)  # 29 drones, six cameras
    d = s.detections
    assert np.any(d.truth_id == -1) and np.all(d.merged_count[d.truth_id == -1] == 0)
    assert np.any(d.merged_count >= 2)  # drones close in an image give one blob
    assert np.all(d.truth_id < s.meta["params"]["n_drones"])


# ----------------------------------------------------------------------------- flights and views
@pytest.mark.parametrize("seed", [0, 3, 13, 20])
def test_random_drones_stay_in_range_in_front_of_every_camera(seed):
    s = build_scenario("random", seed=seed)
    n = s.meta["params"]["n_drones"]
    lo, hi = s.meta["params"]["range_m"]
    centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
    r = np.linalg.norm(s.truth.position - centre, axis=1)
    assert r.min() >= lo - 0.5 and r.max() <= hi + 0.5
    for cam in s.rig.cameras:
        assert cam.to_camera(s.truth.position)[:, 2].min() > 0.0  # never behind a camera
    speed = np.linalg.norm(s.truth.velocity, axis=1)
    assert speed.max() <= 20.0 * 1.05
    # the one-camera stretch of drone 0: all cameras but one hide it for 1-15 s
    occ = [o for o in s.meta["occlusions"] if o["drone_id"] == 0]
    assert len(occ) == len(s.rig) - 1 and len({(o["t0_s"], o["t1_s"]) for o in occ}) == 1
    t0, t1 = occ[0]["t0_s"], occ[0]["t1_s"]
    assert 1.0 <= t1 - t0 <= 15.0
    views = s.truth.visible_views.reshape(-1, n)[:, 0]
    inside = (s.truth.time_s.reshape(-1, n)[:, 0] >= t0 + 0.03) & (s.truth.time_s.reshape(-1, n)[:, 0] <= t1 - 0.03)
    assert views[inside].max() <= 1
    assert s.meta["multiview_fraction"] == pytest.approx(np.mean(s.truth.visible_views >= 2))


def test_random_drones_leave_and_enter_the_view_and_mix_motions():
    motions, left = set(), 0
    for seed in (1, 3, 13, 20):
        s = build_scenario("random", seed=seed)
        n = s.meta["params"]["n_drones"]
        views = s.truth.visible_views.reshape(-1, n)
        left += int(np.sum((views.min(axis=0) == 0) & (views.max(axis=0) >= 2)))
        motions |= set(s.meta["motions"])
    assert left >= 3
    assert {"hover", "cruise", "turns", "maneuver"} <= motions


def test_consumer_network_rig_matches_the_recorded_set(consumer):
    s = consumer
    cams = s.rig.cameras
    assert len(cams) == 4 and {c.fps for c in cams} == NTSC and s.meta["params"]["fps"] == rs.NTSC_60
    sizes = sorted((c.width, c.height) for c in cams)
    assert sizes == [(1440, 1080), (1920, 1080), (1920, 1080), (1920, 1080)]
    for c in cams:
        assert 860 <= min(c.K[0, 0], c.K[1, 1]) and max(c.K[0, 0], c.K[1, 1]) <= 1600
        assert np.any(c.dist != 0)
        if c.width == 1440:
            assert c.K[0, 0] / c.K[1, 1] == pytest.approx(0.75, abs=0.02)  # anamorphic pixels
    offsets = [s.meta["cameras"][c.name]["offset_s"] for c in cams]
    assert len(set(offsets)) == 4 and max(map(abs, offsets)) <= 0.02
    centres = np.stack([c.center_world for c in cams])
    apart = np.linalg.norm(centres[:, None] - centres[None], axis=-1)[~np.eye(4, dtype=bool)]
    assert apart.min() >= 10.0 and apart.max() <= 150.0
    medians = [s.meta["cameras"][c.name]["pixel_median_px"] for c in cams]
    assert min(medians) >= 1.2 and max(medians) <= 3.7 and max(medians) - min(medians) > 1.5


def test_consumer_network_flight_envelope(consumer):
    s = consumer
    assert s.meta["n_frames"] == round(240 * rs.NTSC_60) and s.meta["params"]["n_drones"] == 1
    centres = np.stack([c.center_world for c in s.rig.cameras])
    r = np.linalg.norm(s.truth.position[:, None] - centres[None], axis=-1)
    assert r.min() >= 28.0 and r.max() <= 110.0
    z = s.truth.position[:, 2]
    assert z.min() >= 6.0 and z.max() <= 45.0 and z.max() - z.min() > 10.0  # climbs
    speed = np.linalg.norm(s.truth.velocity, axis=1)
    assert speed.min() >= 6.0 - 1e-6 and speed.max() <= 15.0 + 1e-6
    heading = np.unwrap(np.arctan2(s.truth.velocity[:, 1], s.truth.velocity[:, 0]))
    assert np.ptp(heading) > 4 * math.pi  # turns, several times round
    acc = np.diff(s.truth.velocity, axis=0) * s.meta["params"]["fps"]
    assert np.linalg.norm(acc, axis=1).max() <= 8.0 + 0.5  # smooth: under 1 g


def test_consumer_network_multiview_coverage_and_one_camera_stretches(consumer):
    s = consumer
    views = s.truth.visible_views
    frac = float(np.mean(views >= 2))
    assert 0.82 <= frac <= 0.86 and s.meta["multiview_fraction"] == pytest.approx(frac)
    st = s.meta["stretches"]
    durations = np.array([x["duration_s"] for x in st])
    assert np.all((durations >= 1.0 - 1e-9) & (durations <= 15.0 + 1e-9))
    assert sum(x["views"] == 1 for x in st) >= 2 and durations.sum() == pytest.approx((1 - frac) * 240, rel=0.01)
    # independently, from the detections: two cameras' detections of the drone within 50 ms
    d = s.detections
    tick_hz = s.meta["params"]["fps"]
    ticks = np.arange(s.meta["n_frames"]) / tick_hz
    hits = np.zeros(ticks.size, np.int64)
    for cam in s.rig.names:
        t = np.sort(d.t_obs_s[(d.camera == cam) & (d.truth_id == 0)])
        lo = np.searchsorted(t, ticks - 0.025 - 1e-9)
        hi = np.searchsorted(t, ticks + 0.025 + 1e-9, side="right")
        hits += hi > lo
    assert 0.76 <= np.mean(hits >= 2) <= frac + 0.005  # misses (p_detect) only lower it
