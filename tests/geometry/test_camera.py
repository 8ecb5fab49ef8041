"""Tests for geometry.camera: validation, projection, Jacobian, undistortion, rays."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from geometry_helpers import MODERATE_DIST, make_camera, points_in_front, rotation_from_euler
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.camera import Camera
from geometry.errors import InputError


def _fields(**over: object) -> dict:
    base = dict(
        name="c",
        width=640,
        height=480,
        K=np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
        dist=np.zeros(0),
        R=np.eye(3),
        t=np.zeros(3),
        fps=None,
    )
    base.update(over)
    return base


# ----------------------------------------------------------------------- validation
def test_valid_camera_stores_readonly_float_copies() -> None:
    K = np.array([[500, 0, 320], [0, 500, 240], [0, 0, 1]])  # ints on purpose
    cam = Camera(**_fields(K=K))
    assert cam.K.dtype == np.float64 and not cam.K.flags.writeable
    K[0, 0] = 1  # the camera holds a copy
    assert cam.K[0, 0] == 500.0
    with pytest.raises(ValueError):
        cam.R[0, 0] = 2.0


@pytest.mark.parametrize(
    "over, field",
    [
        (dict(K=np.zeros((3, 3)) + np.array([0, 0, 0, 0, 0, 0, 0, 0, 1.0]).reshape(3, 3)), "K: singular"),
        (dict(K=np.eye(2)), "K: must have shape"),
        (dict(K=np.array([[500.0, 0, 320], [0, 500, 240], [0, 0.1, 1]])), "K: last row"),
        (dict(K=np.array([[np.nan, 0, 320], [0, 500, 240], [0, 0, 1]])), "K: must be finite"),
        (dict(dist=np.zeros(3)), "dist: length"),
        (dict(R=np.diag([1.0, 1.0, -1.0])), "R: not a rotation"),
        (dict(R=np.eye(3) * 1.01), "R: not orthonormal"),
        (dict(t=np.zeros(2)), "t: must have shape"),
        (dict(t=np.array([0.0, np.inf, 0.0])), "t: must be finite"),
        (dict(width=0), "width"),
        (dict(height=-5), "height"),
        (dict(width=640.5), "width"),
        (dict(width=True), "width"),
        (dict(fps=0.0), "fps"),
        (dict(fps=float("nan")), "fps"),
        (dict(name=""), "name"),
        (dict(time_offset_s=float("nan")), "^time_offset_s: must be a finite number of seconds, got nan"),
        (dict(time_offset_s=-np.inf), "^time_offset_s: must be a finite number"),
        (dict(time_offset_s=True), "^time_offset_s: .*got True"),
        (dict(time_offset_s="0.5"), "^time_offset_s: .*got '0.5'"),
        (dict(time_offset_s=None), "^time_offset_s: .*got None"),
        (dict(time_offset_s=10**400), "^time_offset_s: must be a finite number"),
    ],
)
def test_invalid_fields_raise_input_error_naming_the_field(over: dict, field: str) -> None:
    with pytest.raises(InputError, match=field):
        Camera(**_fields(**over))


@pytest.mark.parametrize("k", [0, 4, 5, 8, 12, 14])
def test_all_opencv_distortion_lengths_accepted(k: int) -> None:
    cam = Camera(**_fields(dist=np.full(k, 1e-4)))
    assert cam.dist.shape == (k,)
    assert cam.has_distortion == (k > 0)


def test_dist_of_shape_1_by_k_is_flattened_and_zeros_mean_no_distortion() -> None:
    cam = Camera(**_fields(dist=np.zeros((1, 5))))
    assert cam.dist.shape == (5,) and not cam.has_distortion


def test_small_rotation_error_is_tolerated() -> None:
    R = rotation_from_euler(0.3, 0.2, 0.1) + 1e-8
    Camera(**_fields(R=R))


def test_derived_values_match_definitions() -> None:
    cam = make_camera()
    np.testing.assert_allclose(cam.center_world, [0.3, -2.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(cam.projection, cam.K @ np.column_stack([cam.R, cam.t]))
    np.testing.assert_allclose(cam.K_inv @ cam.K, np.eye(3), atol=1e-12)
    assert cam.focal_px == pytest.approx(910.0)


def test_equality_compares_fields() -> None:
    assert make_camera() == make_camera()
    assert make_camera() != make_camera(MODERATE_DIST)
    assert make_camera() != make_camera(name="other")


def test_time_offset_defaults_to_zero_and_counts_in_equality() -> None:
    cam = Camera(**_fields())
    assert cam.time_offset_s == 0.0 and isinstance(cam.time_offset_s, float)
    late = Camera(**_fields(time_offset_s=np.float32(0.25)))
    assert late.time_offset_s == 0.25 and type(late.time_offset_s) is float
    assert Camera(**_fields(time_offset_s=-2)).time_offset_s == -2.0
    assert late != cam and late == Camera(**_fields(time_offset_s=0.25))
    assert dataclasses.replace(late, time_offset_s=0) == cam
    np.testing.assert_array_equal(late.project(np.array([[0.0, 0.0, 5.0]])), cam.project(np.array([[0.0, 0.0, 5.0]])))


# ----------------------------------------------------------------------- projection
def test_project_ideal_matches_homogeneous_definition() -> None:
    cam = make_camera(skew=1.5)
    X = points_in_front(np.random.default_rng(1), 50)
    ph = (cam.K @ (cam.R @ X.T + cam.t[:, None])).T
    np.testing.assert_allclose(cam.project_ideal(X), ph[:, :2] / ph[:, 2:], rtol=1e-12)
    np.testing.assert_allclose(cam.to_camera(X), (cam.R @ X.T).T + cam.t, atol=1e-12)


def test_project_without_distortion_equals_ideal() -> None:
    cam = make_camera()
    X = points_in_front(np.random.default_rng(2), 20)
    np.testing.assert_array_equal(cam.project(X), cam.project_ideal(X))


def test_project_with_distortion_matches_opencv_and_differs_from_ideal() -> None:
    cam = make_camera(MODERATE_DIST)
    X = points_in_front(np.random.default_rng(3), 20)
    rvec, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.projectPoints(X, rvec, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(X), ref.reshape(-1, 2), atol=1e-9)
    assert np.max(np.abs(cam.project(X) - cam.project_ideal(X))) > 0.5


@pytest.mark.parametrize("dist", [(), MODERATE_DIST])
def test_empty_inputs_give_empty_outputs(dist: tuple) -> None:
    cam = make_camera(dist)
    e3, e2 = np.zeros((0, 3)), np.zeros((0, 2))
    assert cam.project(e3).shape == (0, 2)
    assert cam.project_ideal(e3).shape == (0, 2)
    px, J, z = cam.project_ideal_jacobian(e3)
    assert px.shape == (0, 2) and J.shape == (0, 2, 3) and z.shape == (0,)
    assert cam.undistort(e2).shape == (0, 2)
    origin, d = cam.rays(e2)
    assert origin.shape == (3,) and d.shape == (0, 3)
    assert cam.is_visible(e3).shape == (0,)


def test_wrong_point_shape_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        make_camera().project(np.zeros(3))


# ----------------------------------------------------------------------- Jacobian
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), skew=st.floats(-5, 5))
def test_jacobian_matches_central_differences(seed: int, skew: float) -> None:
    cam = make_camera(skew=skew)
    X = points_in_front(np.random.default_rng(seed), 5)
    px, J, z = cam.project_ideal_jacobian(X)
    np.testing.assert_allclose(px, cam.project_ideal(X), rtol=1e-12)
    np.testing.assert_allclose(z, cam.to_camera(X)[:, 2], rtol=1e-12)
    h = 1e-5
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (cam.project_ideal(X + e) - cam.project_ideal(X - e)) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], fd, rtol=1e-6, atol=1e-5)


# ----------------------------------------------------------------------- undistortion, rays
def test_undistort_without_distortion_is_a_copy() -> None:
    cam = make_camera()
    px = np.array([[10.0, 20.0], [600.0, 300.0]])
    out = cam.undistort(px)
    np.testing.assert_array_equal(out, px)
    out[0, 0] = -1
    assert px[0, 0] == 10.0


def test_undistort_inverts_project_to_ideal_pixels() -> None:
    cam = make_camera(MODERATE_DIST)
    rng = np.random.default_rng(4)
    # points spread over the whole image, corners included
    ideal = np.column_stack([rng.uniform(0, cam.width, 200), rng.uniform(0, cam.height, 200)])
    depth = rng.uniform(5, 30, 200)
    Xc = np.column_stack([(ideal - cam.K[:2, 2]) / np.diag(cam.K)[:2] * depth[:, None], depth])
    X = (Xc - cam.t) @ cam.R  # R^T (x_cam - t)
    raw = cam.project(X)
    np.testing.assert_allclose(cam.undistort(raw), cam.project_ideal(X), atol=1e-3)


@pytest.mark.parametrize("dist", [(), MODERATE_DIST])
def test_rays_pass_through_the_observed_points(dist: tuple) -> None:
    cam = make_camera(dist)
    X = points_in_front(np.random.default_rng(5), 30)
    origin, d = cam.rays(cam.project(X))
    np.testing.assert_allclose(origin, cam.center_world)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-12)
    to_point = X - origin
    expected = to_point / np.linalg.norm(to_point, axis=1, keepdims=True)
    np.testing.assert_allclose(d, expected, atol=1e-6)


# ----------------------------------------------------------------------- visibility
def test_is_visible_front_and_image_bounds() -> None:
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    cam = Camera(name="c", width=640, height=480, K=K, dist=np.zeros(0), R=np.eye(3), t=np.zeros(3))
    X = np.array(
        [
            [0.0, 0.0, 10.0],  # centre
            [0.0, 0.0, -10.0],  # behind (projects to the centre too)
            [6.5, 0.0, 10.0],  # u = 645 > 640
            [6.3, 0.0, 10.0],  # u = 635: inside, but within a 10 px margin
            [0.0, -4.9, 10.0],  # v = -5
        ]
    )
    np.testing.assert_array_equal(cam.is_visible(X), [True, False, False, True, False])
    np.testing.assert_array_equal(cam.is_visible(X, margin_px=10.0), [True, False, False, False, False])
