"""Tests for geometry.triangulation: DLT + refinement, covariance, stereo depth."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.builders import look_at_camera, parallel_stereo_rig
from geometry.errors import InputError
from geometry.triangulation import stereo_depth, triangulate, triangulation_covariance

F_PX, B_M = 1000.0, 0.8


def _stereo():  # type: ignore[no-untyped-def]
    rig = parallel_stereo_rig(baseline_m=B_M, focal_px=F_PX, width=1920, height=1080)
    return rig, np.stack([c.projection for c in rig])


def _observe(cams, X: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.stack([c.project_ideal(X) for c in cams], axis=1)


def _reprojection_sq(P: np.ndarray, X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Sum over views of squared reprojection error, computed independently of the module."""
    Xh = np.column_stack([X, np.ones(len(X))])
    p = np.einsum("vij,nj->nvi", P, Xh)
    return np.sum((p[..., :2] / p[..., 2:] - x) ** 2, axis=(1, 2))


# ----------------------------------------------------------------------- round trip
@settings(max_examples=40, deadline=None)
@given(
    n_views=st.integers(2, 4),
    azimuth0=st.floats(0, 2 * np.pi),
    gaps=st.lists(st.floats(np.radians(20), np.radians(80)), min_size=3, max_size=3),
    radii=st.lists(st.floats(8, 40), min_size=4, max_size=4),
    heights=st.lists(st.floats(-3, 6), min_size=4, max_size=4),
    seed=st.integers(0, 2**31 - 1),
)
def test_triangulate_inverts_projection(n_views, azimuth0, gaps, radii, heights, seed) -> None:  # type: ignore[no-untyped-def]
    az = azimuth0 + np.concatenate([[0.0], np.cumsum(gaps)])[:n_views]
    cams = [
        look_at_camera(f"c{v}", (r * np.cos(a), r * np.sin(a), h), (0, 0, 1), focal_px=900, width=1280, height=720)
        for v, (a, r, h) in enumerate(zip(az, radii, heights))
    ]
    X = np.random.default_rng(seed).uniform(-2, 2, (6, 3)) + [0, 0, 1]
    P = np.stack([c.projection for c in cams])
    est = triangulate(P, _observe(cams, X))
    np.testing.assert_allclose(est, X, atol=1e-7 * 40)
    np.testing.assert_allclose(triangulate(P, _observe(cams, X), refine_iters=0), X, atol=1e-6 * 40)


def test_empty_input_gives_empty_output() -> None:
    _, P = _stereo()
    assert triangulate(P, np.zeros((0, 2, 2))).shape == (0, 3)
    assert triangulation_covariance(P, np.zeros((0, 3)), pixel_sigma_px=1.0).shape == (0, 3, 3)


def test_missing_views_are_excluded_and_rows_with_one_view_are_nan() -> None:
    rng = np.random.default_rng(0)
    cams = [
        look_at_camera(f"c{i}", pos, (0, 0, 1), focal_px=800, width=1280, height=720)
        for i, pos in enumerate([(20, 0, 2), (0, 20, 3), (-20, 5, 1)])
    ]
    P = np.stack([c.projection for c in cams])
    X = rng.uniform(-2, 2, (4, 3))
    x = _observe(cams, X)
    valid = np.array([[True, True, True], [True, False, True], [False, True, True], [True, False, False]])
    x[~valid] = np.array([np.nan, 1e9])  # garbage where the view is missing
    est = triangulate(P, x, valid=valid)
    np.testing.assert_allclose(est[:3], X[:3], atol=1e-8)
    assert np.all(np.isnan(est[3]))
    # the default mask ignores non-finite pixels
    x2 = _observe(cams, X)
    x2[1, 1] = np.nan
    np.testing.assert_allclose(triangulate(P, x2)[1], X[1], atol=1e-8)


# ----------------------------------------------------------------------- stereo
def test_rectified_stereo_depth_equals_f_b_over_disparity() -> None:
    rig, P = _stereo()
    rng = np.random.default_rng(3)
    # arbitrary pixel pairs on the same row, i.e. measurements rather than projected truth
    u_left = rng.uniform(600, 1800, 30)
    disparity = rng.uniform(5, 150, 30)
    v = rng.uniform(100, 1000, 30)
    x = np.stack([np.column_stack([u_left, v]), np.column_stack([u_left - disparity, v])], axis=1)
    X = triangulate(P, x)
    depth = X[:, 1]  # optical axis is world +y from the origin
    np.testing.assert_allclose(depth, stereo_depth(F_PX, B_M, disparity), rtol=1e-6)


@pytest.mark.parametrize("depth_m", [5.0, 20.0, 60.0])
@pytest.mark.parametrize("lateral_m", [0.0, 2.5])
def test_depth_sigma_matches_the_disparity_formula(depth_m: float, lateral_m: float) -> None:
    _, P = _stereo()
    sigma = 0.7
    X = np.array([[lateral_m, depth_m, 0.0]])  # on the principal row (camera y = 0)
    cov = triangulation_covariance(P, X, pixel_sigma_px=sigma)[0]
    expected = depth_m**2 * np.sqrt(2.0) * sigma / (F_PX * B_M)  # dZ = Z^2 / (f B) dd, sd = sqrt(2) sigma
    assert np.sqrt(cov[1, 1]) == pytest.approx(expected, rel=0.05)


def test_covariance_is_symmetric_positive_definite_and_scales_with_sigma_squared() -> None:
    rig, P = _stereo()
    X = np.random.default_rng(4).uniform([-3, 5, -2], [3, 50, 2], (20, 3))
    c1 = triangulation_covariance(P, X, pixel_sigma_px=1.0)
    c2 = triangulation_covariance(P, X, pixel_sigma_px=2.0)
    np.testing.assert_array_equal(c1, np.swapaxes(c1, 1, 2))
    assert np.all(np.linalg.eigvalsh(c1) > 0)
    np.testing.assert_allclose(c2, 4.0 * c1, rtol=1e-12)


def test_covariance_with_fewer_than_two_views_is_nan() -> None:
    _, P = _stereo()
    X = np.array([[0.0, 10.0, 0.0], [1.0, 10.0, 0.0]])
    cov = triangulation_covariance(P, X, pixel_sigma_px=1.0, valid=np.array([[True, True], [True, False]]))
    assert np.all(np.isfinite(cov[0])) and np.all(np.isnan(cov[1]))


def test_covariance_matches_monte_carlo() -> None:
    cams = [
        look_at_camera(f"c{i}", pos, (0, 0, 1), focal_px=1000, width=1920, height=1080)
        for i, pos in enumerate([(25, -5, 3), (3, 25, 2), (-20, -15, 4)])
    ]
    P = np.stack([c.projection for c in cams])
    X0 = np.array([[0.5, -0.3, 1.2]])
    sigma = 0.5
    n = 4000
    rng = np.random.default_rng(2024)
    x = _observe(cams, X0) + rng.normal(0.0, sigma, (n, 3, 2))
    est = triangulate(P, x)
    sample = np.cov(est.T)
    predicted = triangulation_covariance(P, X0, pixel_sigma_px=sigma)[0]
    # With n = 4000 the sample variance has relative standard error sqrt(2/n) ~ 2.2%;
    # 10% on each principal variance is over four standard errors.
    w, V = np.linalg.eigh(predicted)
    sample_in_axes = np.diag(V.T @ sample @ V)
    np.testing.assert_allclose(sample_in_axes, w, rtol=0.10)
    np.testing.assert_allclose(est.mean(axis=0), X0[0], atol=4 * np.sqrt(np.max(w) / n))


def test_refinement_lowers_reprojection_error_versus_dlt() -> None:
    cams = [
        look_at_camera(f"c{i}", pos, (0, 0, 1), focal_px=800, width=1280, height=720)
        for i, pos in enumerate([(30, 0, 2), (0, 12, 3), (-8, -8, 1)])
    ]
    P = np.stack([c.projection for c in cams])
    rng = np.random.default_rng(5)
    X = rng.uniform(-3, 3, (200, 3))
    x = _observe(cams, X) + rng.normal(0.0, 2.0, (200, 3, 2))
    e_dlt = _reprojection_sq(P, triangulate(P, x, refine_iters=0), x)
    e_ref = _reprojection_sq(P, triangulate(P, x), x)
    assert np.all(e_ref <= e_dlt * (1 + 1e-12))  # never worse
    assert e_ref.sum() < 0.99 * e_dlt.sum()  # and clearly better overall
    # at the optimum the gradient vanishes: tiny perturbations cannot do better
    Xr = triangulate(P, x, refine_iters=50)
    for d in np.eye(3) * 1e-4:
        assert np.all(_reprojection_sq(P, Xr + d, x) >= _reprojection_sq(P, Xr, x) - 1e-9)


# ----------------------------------------------------------------------- stereo_depth
def test_stereo_depth_scalar_and_array() -> None:
    assert stereo_depth(1000.0, 0.5, 25.0) == pytest.approx(20.0)
    np.testing.assert_allclose(stereo_depth(1000.0, 0.5, np.array([10.0, 50.0])), [50.0, 10.0])


@pytest.mark.parametrize("d", [0.0, -3.0, np.array([5.0, 0.0]), float("nan")])
def test_stereo_depth_rejects_non_positive_disparity(d) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InputError, match="disparity_px must be > 0"):
        stereo_depth(1000.0, 0.5, d)
