"""Detection synthesis: noise, misses, clutter, merging, visibility, occlusion, drops."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from geometry.builders import parallel_stereo_rig
from geometry.errors import InputError
from scenarios.sensors import (
    Occlusion,
    SensorModel,
    merge_groups,
    synthesize_detections,
    visibility,
)
from scenarios.tables import TruthTable

F_PX = 1000.0
W, H = 1920, 1080


def _rig():
    return parallel_stereo_rig(baseline_m=1.0, focal_px=F_PX, width=W, height=H)


def _truth(positions: np.ndarray, fps: float = 30.0) -> TruthTable:
    """Truth for positions (N, F, 3): drone i at frame k."""
    n, f = positions.shape[:2]
    frame = np.repeat(np.arange(f), n)
    drone = np.tile(np.arange(n), f)
    pos = positions.transpose(1, 0, 2).reshape(-1, 3)
    return TruthTable(
        frame=frame,
        time_s=frame / fps,
        drone_id=drone,
        position=pos,
        velocity=np.zeros_like(pos),
        visible_views=np.zeros(frame.size, dtype=np.int64),
    )


def _grid_truth(n_frames: int, depth_m: float = 20.0) -> TruthTable:
    """A 10 x 6 grid of still drones 1 m apart at ``depth_m`` (about 50 px apart: no merges)."""
    x, z = np.meshgrid(np.arange(10) - 4.5 + 0.5, np.arange(6) - 2.5, indexing="ij")
    pts = np.column_stack([x.ravel(), np.full(x.size, depth_m), z.ravel()])
    return _truth(np.repeat(pts[:, None], n_frames, axis=1))


def _pinhole(cam, pts):
    """Independent pinhole projection from K, R, t (the builders make distortion-free cameras)."""
    xc = pts @ cam.R.T + cam.t
    uv = xc[:, :2] / xc[:, 2:3] * np.diag(cam.K)[:2] + cam.K[:2, 2]
    return uv, xc[:, 2]


def test_pixel_noise_std_is_recovered():
    truth = _grid_truth(300)
    rig = _rig()
    model = SensorModel(pixel_sigma_px=2.0, p_detect=1.0, clutter_per_image=0.0)
    det, _ = synthesize_detections(rig, truth, model=model, rng=np.random.default_rng(0))
    resid = []
    for cam in rig.cameras:
        rows = det.camera == cam.name
        truth_rows = det.frame[rows] * 60 + det.truth_id[rows]
        uv, _ = _pinhole(cam, truth.position[truth_rows])
        resid.append(det.centers_px[rows] - uv)
    resid = np.concatenate(resid)
    n = resid.shape[0]
    assert n == 2 * 300 * 60
    # std of a sample std is sigma / sqrt(2 n) ~ 0.4 % here; allow 3 %.
    np.testing.assert_allclose(resid.std(axis=0), 2.0, rtol=0.03)
    np.testing.assert_allclose(resid.mean(axis=0), 0.0, atol=4 * 2.0 / np.sqrt(n))


def test_detection_rate_matches_p_detect():
    truth = _grid_truth(200)
    det, _ = synthesize_detections(
        _rig(), truth, model=SensorModel(p_detect=0.8, clutter_per_image=0.0), rng=np.random.default_rng(1)
    )
    trials = 2 * 200 * 60
    rate = len(det) / trials
    assert abs(rate - 0.8) < 4 * np.sqrt(0.8 * 0.2 / trials)


def test_clutter_rate_and_spread():
    truth = _grid_truth(400)
    lam = 2.5
    det, _ = synthesize_detections(
        _rig(), truth, model=SensorModel(p_detect=0.0, clutter_per_image=lam), rng=np.random.default_rng(2)
    )
    images = 2 * 400
    assert np.all(det.truth_id == -1)
    assert abs(len(det) / images - lam) < 4 * np.sqrt(lam / images)
    # uniform over the image: mean at the centre within 4 standard errors
    se = np.array([W, H]) / np.sqrt(12 * len(det))
    assert np.all(np.abs(det.centers_px.mean(axis=0) - (W / 2, H / 2)) < 4 * se)
    assert det.sizes_px.min() >= 3.0 and det.sizes_px.max() <= 20.0
    assert det.merged_count.max() == 0


def test_box_size_follows_depth():
    truth = _grid_truth(2, depth_m=20.0)
    model = SensorModel(p_detect=1.0, clutter_per_image=0.0, drone_size_m=0.5)
    det, _ = synthesize_detections(_rig(), truth, model=model, rng=np.random.default_rng(0))
    np.testing.assert_allclose(det.sizes_px, F_PX * 0.5 / 20.0)
    far = _truth(np.array([[[0.0, 5000.0, 0.0]]]))
    det, _ = synthesize_detections(_rig(), far, model=model, rng=np.random.default_rng(0))
    np.testing.assert_allclose(det.sizes_px, 1.0)  # clipped at one pixel


def _pair(separation_px: float, depth_m: float = 20.0) -> TruthTable:
    """Two drones whose left-camera projections are ``separation_px`` apart horizontally;
    drone 1 is 2 m farther (same bearing shifted), so drone 0 is the nearer."""
    d0 = np.array([0.3, depth_m, 0.2])
    bearing = (d0[0] + separation_px * depth_m / F_PX) / depth_m
    d1 = np.array([bearing * (depth_m + 2.0), depth_m + 2.0, 0.2 * (depth_m + 2.0) / depth_m])
    return _truth(np.stack([d0, d1])[:, None, :])


def test_two_drones_one_pixel_apart_merge_into_one_blob():
    rig = _rig()
    model = SensorModel(p_detect=1.0, clutter_per_image=0.0, pixel_sigma_px=0.0, merge_px=3.0)
    truth = _pair(1.0)
    det, _ = synthesize_detections(rig, truth, model=model, rng=np.random.default_rng(0))
    left = det.select(det.camera == "left")
    assert len(left) == 1
    assert left.truth_id[0] == 0 and left.merged_count[0] == 2
    uv, depth = _pinhole(rig.cameras[0], truth.position)
    side = F_PX * 0.35 / depth
    lo = np.min(uv - side[:, None] / 2, axis=0)
    hi = np.max(uv + side[:, None] / 2, axis=0)
    np.testing.assert_allclose(left.sizes_px[0], hi - lo)  # union box
    assert np.all(left.centers_px[0] >= uv.min(axis=0) - 1e-9) and np.all(left.centers_px[0] <= uv.max(axis=0) + 1e-9)
    # the nearer (bigger) drone pulls the area-weighted centre towards itself
    assert np.linalg.norm(left.centers_px[0] - uv[0]) < np.linalg.norm(left.centers_px[0] - uv[1])


def test_two_drones_ten_pixels_apart_stay_separate():
    model = SensorModel(p_detect=1.0, clutter_per_image=0.0, pixel_sigma_px=0.0, merge_px=3.0)
    det, _ = synthesize_detections(_rig(), _pair(10.0), model=model, rng=np.random.default_rng(0))
    left = det.select(det.camera == "left")
    assert sorted(left.truth_id.tolist()) == [0, 1]
    assert np.all(left.merged_count == 1)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(0, 60), merge=st.floats(0.5, 8.0))
def test_merge_groups_equal_brute_force_components(seed, n, merge):
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 3, n)
    px = rng.uniform(0, 40, (n, 2))
    labels = merge_groups(frame, px, merge)
    d = np.linalg.norm(px[:, None] - px[None], axis=2)
    adj = (d < merge) & (frame[:, None] == frame[None])
    i, j = np.nonzero(adj)
    _, ref = connected_components(coo_matrix((np.ones(i.size), (i, j)), shape=(n, n)), directed=False)
    # same partition: labels equal exactly when reference labels are equal
    assert np.array_equal(labels[:, None] == labels[None], ref[:, None] == ref[None])
    if n:
        assert np.all(labels <= np.arange(n))


def test_merge_groups_scale_to_a_big_frame():
    rng = np.random.default_rng(0)
    px = rng.uniform(0, 1920, (200_000, 2))
    labels = merge_groups(rng.integers(0, 200, 200_000), px, 3.0)
    assert labels.shape == (200_000,)


def test_visibility_counts_cameras_that_contain_the_drone():
    rig = _rig()
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(-30, 30, 3000), rng.uniform(-5, 30, 3000), rng.uniform(-10, 10, 3000)])
    seen = visibility(rig, pts, np.zeros(3000), np.arange(3000))
    for c, cam in enumerate(rig.cameras):
        uv, depth = _pinhole(cam, pts)
        expected = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= W) & (uv[:, 1] >= 0) & (uv[:, 1] <= H)
        np.testing.assert_array_equal(seen[c], expected)
    assert 0 < seen.sum(axis=0).mean() < 2  # a mix of 0, 1 and 2 views


def test_occluded_drone_has_no_detections_in_that_camera():
    truth = _grid_truth(90)
    occ = Occlusion(drone_id=7, camera="right", t0_s=1.0, t1_s=2.0)
    det, _ = synthesize_detections(
        _rig(),
        truth,
        model=SensorModel(p_detect=1.0, clutter_per_image=0.0),
        rng=np.random.default_rng(0),
        occlusions=[occ],
    )
    hidden = (det.truth_id == 7) & (det.time_s >= 1.0) & (det.time_s <= 2.0)
    assert not np.any(hidden & (det.camera == "right"))
    assert np.sum(hidden & (det.camera == "left")) == 31  # frames 30..60
    assert np.sum((det.truth_id == 7) & (det.camera == "right")) == 90 - 31
    with pytest.raises(InputError, match="camera"):
        synthesize_detections(
            _rig(), truth, model=SensorModel(), rng=np.random.default_rng(0), occlusions=[Occlusion(0, "middle", 0, 1)]
        )


def test_dropped_camera_frames_have_no_rows():
    truth = _grid_truth(500)
    det, delivered = synthesize_detections(
        _rig(), truth, model=SensorModel(drop_prob=0.2), rng=np.random.default_rng(3)
    )
    assert delivered.shape == (500, 2)
    assert abs((~delivered).mean() - 0.2) < 4 * np.sqrt(0.2 * 0.8 / 1000)
    for c, name in enumerate(("left", "right")):
        frames_with_rows = np.unique(det.frame[det.camera == name])
        assert set(frames_with_rows.tolist()) <= set(np.flatnonzero(delivered[:, c]).tolist())


def test_rows_are_sorted_by_frame_then_rig_camera():
    det, _ = synthesize_detections(_rig(), _grid_truth(20), model=SensorModel(), rng=np.random.default_rng(0))
    cam_idx = np.where(det.camera == "left", 0, 1)
    key = det.frame * 2 + cam_idx
    assert np.all(np.diff(key) >= 0)
    np.testing.assert_allclose(det.time_s, det.frame / 30.0)


def test_same_generator_seed_same_detections_and_different_seed_differs():
    truth = _grid_truth(30)
    a, _ = synthesize_detections(_rig(), truth, model=SensorModel(), rng=np.random.default_rng(9))
    b, _ = synthesize_detections(_rig(), truth, model=SensorModel(), rng=np.random.default_rng(9))
    c, _ = synthesize_detections(_rig(), truth, model=SensorModel(), rng=np.random.default_rng(10))
    for name in ("frame", "camera", "centers_px", "sizes_px", "scores", "truth_id"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert len(a) != len(c) or not np.array_equal(a.centers_px, c.centers_px)


def test_scores_are_higher_for_drones_than_for_clutter():
    det, _ = synthesize_detections(
        _rig(), _grid_truth(50), model=SensorModel(clutter_per_image=5.0), rng=np.random.default_rng(0)
    )
    assert np.all((det.scores >= 0) & (det.scores <= 1))
    assert det.scores[det.truth_id >= 0].mean() > det.scores[det.truth_id < 0].mean() + 0.3


@pytest.mark.parametrize(
    "field,value",
    [
        ("p_detect", 1.5),
        ("pixel_sigma_px", -1.0),
        ("merge_px", float("nan")),
        ("drop_prob", -0.1),
        ("drone_size_m", 0.0),
    ],
)
def test_sensor_model_rejects_bad_values_by_name(field, value):
    with pytest.raises(InputError, match=field):
        SensorModel(**{field: value})
