"""Tests for geometry.epipolar: the fundamental matrix and point-to-line distances."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.builders import look_at_camera, parallel_stereo_rig
from geometry.epipolar import epipolar_distances, fundamental_matrix


def _two_cameras(seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    a = look_at_camera(
        "a", rng.uniform(-10, 10, 3) + [0, -20, 0], rng.uniform(-1, 1, 3), focal_px=900, width=1280, height=720
    )
    b = look_at_camera(
        "b", rng.uniform(-10, 10, 3) + [15, 0, 0], rng.uniform(-1, 1, 3), focal_px=1100, width=1920, height=1080
    )
    X = rng.uniform(-3, 3, (12, 3))
    return a, b, X


def _line_distance(line: np.ndarray, pt: np.ndarray) -> float:
    return abs(line @ np.append(pt, 1.0)) / np.hypot(line[0], line[1])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_true_correspondences_satisfy_the_epipolar_constraint(seed: int) -> None:
    a, b, X = _two_cameras(seed)
    F = fundamental_matrix(a, b)
    xa, xb = a.project_ideal(X), b.project_ideal(X)
    ha, hb = np.column_stack([xa, np.ones(len(X))]), np.column_stack([xb, np.ones(len(X))])
    algebraic = np.einsum("ni,ij,nj->n", hb, F, ha)
    assert np.max(np.abs(algebraic)) < 1e-9
    D = epipolar_distances(F, xa, xb)
    assert D.shape == (len(X), len(X))
    assert np.max(np.abs(np.diag(D))) < 1e-6
    assert np.linalg.matrix_rank(F, tol=1e-8) == 2


def test_distances_match_a_per_pair_computation() -> None:
    a, b, X = _two_cameras(7)
    F = fundamental_matrix(a, b)
    rng = np.random.default_rng(1)
    xa = a.project_ideal(X[:5]) + rng.normal(0, 3, (5, 2))
    xb = b.project_ideal(X) + rng.normal(0, 3, (12, 2))
    D = epipolar_distances(F, xa, xb)
    for n in range(5):
        for m in range(12):
            expected = 0.5 * (
                _line_distance(F @ np.append(xa[n], 1.0), xb[m]) + _line_distance(F.T @ np.append(xb[m], 1.0), xa[n])
            )
            assert abs(D[n, m] - expected) < 1e-9


def test_rectified_pair_distance_is_the_row_difference() -> None:
    rig = parallel_stereo_rig(baseline_m=0.5, focal_px=1000, width=1920, height=1080)
    F = fundamental_matrix(*rig.cameras)
    xa = np.array([[100.0, 200.0], [1500.0, 700.0]])
    xb = np.array([[50.0, 203.0], [900.0, 650.0], [10.0, 200.0]])
    D = epipolar_distances(F, xa, xb)
    # For a rectified pair the epipolar lines are the image rows, in both images.
    np.testing.assert_allclose(D, np.abs(xa[:, None, 1] - xb[None, :, 1]), atol=1e-9)


def test_empty_sides() -> None:
    a, b, X = _two_cameras(3)
    F = fundamental_matrix(a, b)
    assert epipolar_distances(F, np.zeros((0, 2)), b.project_ideal(X)).shape == (0, 12)
    assert epipolar_distances(F, a.project_ideal(X), np.zeros((0, 2))).shape == (12, 0)
    assert epipolar_distances(F, np.zeros((0, 2)), np.zeros((0, 2))).shape == (0, 0)


def test_paired_distances_are_the_diagonal_of_the_full_matrix():
    import pytest

    from geometry.epipolar import paired_epipolar_distances

    rng = np.random.default_rng(5)
    F = rng.normal(size=(3, 3))
    a, b = rng.uniform(0, 1500, (9, 2)), rng.uniform(0, 1500, (9, 2))
    np.testing.assert_allclose(paired_epipolar_distances(F, a, b), np.diag(epipolar_distances(F, a, b)), rtol=1e-12)
    with pytest.raises(ValueError):
        paired_epipolar_distances(F, a, b[:4])
