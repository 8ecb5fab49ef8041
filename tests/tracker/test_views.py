"""Tests for tracker.views.LeftoverMatcher: cross-view matching of untracked detections."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from geometry.builders import look_at_camera, parallel_stereo_rig
from tracker.views import LeftoverMatcher

SIGMA_PX = 0.5
STEREO = parallel_stereo_rig(baseline_m=2.0, focal_px=1000.0, width=1920, height=1080)
# A third camera above the pair, looking down into the same volume.
TOP = look_at_camera("top", (1.0, 2.0, 9.0), (1.0, 25.0, 0.0), focal_px=1000.0, width=1920, height=1080)
CAMERAS_2 = tuple(STEREO.cameras)
CAMERAS_3 = CAMERAS_2 + (TOP,)


def matcher(cameras, *, min_range_m: float = 0.5, max_range_m: float = 500.0) -> LeftoverMatcher:
    return LeftoverMatcher(
        cameras, pixel_sigma_px=SIGMA_PX, gate_sigmas=4.0, min_range_m=min_range_m, max_range_m=max_range_m
    )


def separated_points(
    rng: np.random.Generator,
    n: int,
    cameras,
    *,
    hidden_from=(),
    y_range=(10.0, 30.0),
    apart_from: np.ndarray | None = None,
) -> np.ndarray:
    """n points seen by every camera in ``cameras`` (none in ``hidden_from``), well apart.

    The stereo pair is rectified (horizontal epipolar lines), so points are kept 25 px
    apart in image rows, which no noise brings within the epipolar gate of another; in
    the top camera they are kept 25 px apart too.
    """
    points: list[np.ndarray] = []
    earlier = np.zeros((0, 3)) if apart_from is None else apart_from
    while len(points) < n:
        X = np.array([rng.uniform(-6, 8), rng.uniform(*y_range), rng.uniform(-3, 3)])
        if not all(cam.is_visible(X[None], margin_px=10.0)[0] for cam in cameras):
            continue
        if any(cam.is_visible(X[None], margin_px=-30.0)[0] for cam in hidden_from):
            continue
        others = np.vstack([earlier] + points) if points or earlier.size else np.zeros((0, 3))
        if others.shape[0]:
            v = CAMERAS_2[0].project_ideal(np.vstack([others, X]))[:, 1]
            if np.min(np.abs(v[:-1] - v[-1])) < 25.0:
                continue
            if np.min(np.linalg.norm(TOP.project_ideal(others) - TOP.project_ideal(X[None]), axis=1)) < 25.0:
                continue
        points.append(X)
    return np.array(points)


def observe(rng: np.random.Generator, points: np.ndarray, cameras) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Noisy ideal pixels per view in a shuffled order, and each view's order (truth index per row)."""
    views, orders = [], []
    for cam in cameras:
        order = rng.permutation(points.shape[0])
        views.append(cam.project_ideal(points[order]) + rng.normal(0, SIGMA_PX, (points.shape[0], 2)))
        orders.append(order)
    return views, orders


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_views_match_every_point_to_its_pair(seed: int) -> None:
    rng = np.random.default_rng(seed)
    points = separated_points(rng, 12, CAMERAS_2)
    views, orders = observe(rng, points, CAMERAS_2)
    cand = matcher(CAMERAS_2).match(views)
    assert cand.det_index.shape == (12, 2)
    assert np.all(cand.det_index >= 0)
    truth = orders[0][cand.det_index[:, 0]]
    np.testing.assert_array_equal(orders[1][cand.det_index[:, 1]], truth)  # same drone in both views
    assert sorted(truth.tolist()) == list(range(12))  # every drone once
    _assert_within_noise(cand.positions_world, cand.covariances, points[truth])


def test_third_view_is_attached() -> None:
    rng = np.random.default_rng(5)
    points = separated_points(rng, 10, CAMERAS_3)
    views, orders = observe(rng, points, CAMERAS_3)
    cand = matcher(CAMERAS_3).match(views)
    assert cand.det_index.shape == (10, 3)
    assert np.all(cand.det_index >= 0), "every candidate got its third view"
    truth = orders[0][cand.det_index[:, 0]]
    for v in (1, 2):
        np.testing.assert_array_equal(orders[v][cand.det_index[:, v]], truth)
    assert sorted(truth.tolist()) == list(range(10))
    _assert_within_noise(cand.positions_world, cand.covariances, points[truth])
    # three views constrain the point better than the stereo pair alone
    two = matcher(CAMERAS_2).match(views[:2])
    assert np.trace(cand.covariances, axis1=1, axis2=2).sum() < np.trace(two.covariances, axis1=1, axis2=2).sum()


def test_third_view_missing_only_where_that_camera_cannot_see_the_point() -> None:
    rng = np.random.default_rng(8)
    seen = separated_points(rng, 4, CAMERAS_3)
    unseen = separated_points(rng, 2, CAMERAS_2, hidden_from=(TOP,), y_range=(10.0, 12.0), apart_from=seen)
    points = np.vstack([seen, unseen])
    views, orders = observe(rng, points, CAMERAS_3)
    keep = orders[2] < 4  # the top camera delivers only the points in its image
    views[2], top_truth = views[2][keep], orders[2][keep]
    cand = matcher(CAMERAS_3).match(views)
    truth = orders[0][cand.det_index[:, 0]]
    assert sorted(truth.tolist()) == list(range(6))
    np.testing.assert_array_equal(orders[1][cand.det_index[:, 1]], truth)
    has_top = cand.det_index[:, 2] >= 0
    np.testing.assert_array_equal(has_top, truth < 4)
    np.testing.assert_array_equal(top_truth[cand.det_index[has_top, 2]], truth[has_top])
    _assert_within_noise(cand.positions_world, cand.covariances, points[truth])


def test_pair_that_a_delivered_third_camera_should_have_seen_is_dropped() -> None:
    # The matcher's rule (views.py, _seen_where_expected): with >= 3 delivered views, a
    # two-view candidate inside a delivered image with no detection there is dropped.
    rng = np.random.default_rng(9)
    points = separated_points(rng, 5, CAMERAS_3)
    views, orders = observe(rng, points, CAMERAS_3)
    missed = orders[2][0]
    views[2] = views[2][1:]
    cand = matcher(CAMERAS_3).match(views)
    truth = orders[0][cand.det_index[:, 0]]
    assert sorted(truth.tolist()) == sorted(set(range(5)) - {missed})
    assert np.all(cand.det_index >= 0)


def test_points_behind_the_cameras_give_no_candidate() -> None:
    front = np.array([[1.5, 18.0, 2.0]])
    behind = front * np.array([1.0, -1.0, 1.0])  # mirrored behind the rig: pixels still exist
    views = [cam.project_ideal(np.vstack([front, behind])) for cam in CAMERAS_2]
    assert all(np.all(np.isfinite(v)) for v in views)
    cand = matcher(CAMERAS_2).match(views)
    np.testing.assert_array_equal(cand.det_index, [[0, 0]])
    np.testing.assert_allclose(cand.positions_world, front, atol=1e-6)


def test_points_outside_the_range_limits_give_no_candidate() -> None:
    centre = np.mean([c.center_world for c in CAMERAS_2], axis=0)
    ahead = np.array([0.0, 1.0, 0.0])
    points = centre + np.outer([3.0, 60.0, 250.0], ahead) + np.array([[0.0, 0, 0.3], [0, 0, -0.6], [0, 0, 0.1]])
    views = [cam.project_ideal(points) for cam in CAMERAS_2]
    cand = matcher(CAMERAS_2, min_range_m=5.0, max_range_m=150.0).match(views)
    np.testing.assert_array_equal(cand.det_index, [[1, 1]])  # only the 60 m point is admissible
    np.testing.assert_allclose(cand.positions_world, points[1:2], rtol=1e-6)
    wide = matcher(CAMERAS_2, min_range_m=1.0, max_range_m=400.0).match(views)
    assert wide.det_index.shape[0] == 3  # all three when the limits allow


@pytest.mark.parametrize(
    "views",
    [
        [None, None],
        [np.zeros((0, 2)), np.zeros((0, 2))],
        [np.zeros((0, 2)), np.array([[100.0, 200.0]])],
        [np.array([[100.0, 200.0]]), None],
        [None, np.array([[100.0, 200.0], [300.0, 400.0]])],
    ],
    ids=["none", "both-empty", "one-empty", "right-absent", "left-absent"],
)
def test_empty_or_absent_views_give_no_candidates(views) -> None:
    cand = matcher(CAMERAS_2).match(views)
    assert cand.positions_world.shape == (0, 3)
    assert cand.covariances.shape == (0, 3, 3)
    assert cand.det_index.shape == (0, 2) and cand.det_index.dtype == np.int64


def test_absent_third_view_still_matches_the_pair() -> None:
    rng = np.random.default_rng(12)
    points = separated_points(rng, 4, CAMERAS_3)
    views, orders = observe(rng, points, CAMERAS_3)
    cand = matcher(CAMERAS_3).match([views[0], views[1], None])
    assert cand.det_index.shape == (4, 3)
    assert np.all(cand.det_index[:, 2] == -1)
    np.testing.assert_array_equal(orders[0][cand.det_index[:, 0]], orders[1][cand.det_index[:, 1]])


def _assert_within_noise(positions: np.ndarray, covariances: np.ndarray, truth: np.ndarray) -> None:
    """Each point inside the 99.99 % ellipsoid of its own first-order covariance."""
    diff = positions - truth
    d2 = np.einsum("ki,ki->k", diff, np.linalg.solve(covariances, diff[..., None])[..., 0])
    assert np.all(d2 < chi2.ppf(0.9999, 3)), d2


def test_size_cue_separates_drones_on_one_epipolar_line() -> None:
    # Two drones on the same image row of the rectified pair: every pairing is epipolar
    # consistent. Box sizes (∝ 1 / depth, equal in both cameras of a parallel rig) decide.
    left = CAMERAS_2[0]
    ray = np.array([0.15, 1.0, 0.05])
    near, far = 8.0 * ray, 24.0 * ray
    far[0] -= 3.0  # same row in the left image, different column
    points = np.vstack([near, far])
    assert abs(np.diff(left.project_ideal(points)[:, 1])[0]) < 1e-9
    sizes = 0.6 * 1000.0 / points[:, 1]  # 0.6 m drone: box size in px at each depth
    views = [cam.project_ideal(points) for cam in CAMERAS_2]
    m = LeftoverMatcher(
        CAMERAS_2, pixel_sigma_px=SIGMA_PX, gate_sigmas=4.0, min_range_m=0.5, max_range_m=500.0, size_ratio_sigma=0.2
    )
    for order in ([0, 1], [1, 0]):  # whatever the detection order in the right view
        cand = m.match([views[0], views[1][order]], sizes_px=[sizes, sizes[order]])
        np.testing.assert_array_equal(np.asarray(order)[cand.det_index[:, 1]], cand.det_index[:, 0])
        assert cand.det_index.shape[0] == 2
