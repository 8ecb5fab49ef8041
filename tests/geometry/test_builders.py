"""Tests for geometry.builders: look-at cameras and parallel stereo rigs."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_helpers import R_LOOK_Y
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.builders import look_at_camera, parallel_stereo_rig
from geometry.errors import InputError


def test_camera_looking_along_y_has_the_documented_rotation() -> None:
    cam = look_at_camera("c", (1.0, 2.0, 3.0), (1.0, 12.0, 3.0), focal_px=960.0, width=1920, height=1080)
    np.testing.assert_allclose(cam.R, R_LOOK_Y, atol=1e-15)
    np.testing.assert_allclose(cam.center_world, [1.0, 2.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(cam.K, [[960, 0, 960], [0, 960, 540], [0, 0, 1]])
    assert not cam.has_distortion and cam.dist.size == 0


@settings(max_examples=40, deadline=None)
@given(
    pos=st.tuples(*[st.floats(-50, 50)] * 3),
    direction=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-0.7, 0.7)),
    dist_m=st.floats(1, 100),
)
def test_target_projects_to_principal_point_and_up_is_up(pos: tuple, direction: tuple, dist_m: float) -> None:
    d = np.array(direction)
    if np.linalg.norm(d[:2]) < 0.2:  # keep away from looking straight up/down
        d[:2] = [0.3, 0.3]
    C = np.array(pos)
    target = C + dist_m * d / np.linalg.norm(d)
    cam = look_at_camera("c", C, target, focal_px=800.0, width=640, height=480)
    np.testing.assert_allclose(cam.project(target[None]), [[320.0, 240.0]], atol=1e-6)
    assert cam.is_visible(target[None])[0]
    # A point above the target (world +z) appears higher in the image (smaller v).
    above = cam.project((target + [0.0, 0.0, 0.1])[None])[0]
    assert above[1] < 240.0
    assert abs(np.linalg.det(cam.R) - 1) < 1e-12


def test_look_at_rejects_degenerate_directions() -> None:
    with pytest.raises(InputError, match="parallel"):
        look_at_camera("c", (0, 0, 0), (0, 0, 5), focal_px=500, width=640, height=480)
    with pytest.raises(InputError, match="non-zero"):
        look_at_camera("c", (1, 1, 1), (1, 1, 1), focal_px=500, width=640, height=480)
    with pytest.raises(InputError, match="focal_px"):
        look_at_camera("c", (0, 0, 0), (0, 5, 0), focal_px=-1, width=640, height=480)


def test_parallel_stereo_rig_geometry_and_disparity() -> None:
    f, B = 1000.0, 0.6
    rig = parallel_stereo_rig(baseline_m=B, focal_px=f, width=1920, height=1080, position_world=(2.0, 1.0, 1.5))
    left, right = rig.cameras
    assert rig.names == ("left", "right")
    np.testing.assert_allclose(left.center_world, [2.0, 1.0, 1.5], atol=1e-12)
    # forward is +y, so camera right is world +x
    np.testing.assert_allclose(right.center_world - left.center_world, [B, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(left.R, right.R)
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(-3, 3, 20), rng.uniform(5, 60, 20), rng.uniform(0, 3, 20)])
    Z = X[:, 1] - 1.0  # depth along the optical axis
    pl, pr = left.project(X), right.project(X)
    np.testing.assert_allclose(pl[:, 0] - pr[:, 0], f * B / Z, rtol=1e-10)
    np.testing.assert_allclose(pl[:, 1], pr[:, 1], atol=1e-9)  # rectified: same rows


def test_parallel_stereo_rig_right_is_camera_x_for_any_forward() -> None:
    rig = parallel_stereo_rig(
        baseline_m=1.0, focal_px=500, width=640, height=480, forward=(1.0, 1.0, 0.0), names=("a", "b")
    )
    a, b = rig.cameras
    np.testing.assert_allclose(b.center_world - a.center_world, a.R[0], atol=1e-12)
    np.testing.assert_allclose(a.R[0], [np.sqrt(0.5), -np.sqrt(0.5), 0.0], atol=1e-12)
    assert rig.names == ("a", "b")


def test_parallel_stereo_rig_rejects_bad_baseline() -> None:
    with pytest.raises(InputError, match="baseline_m"):
        parallel_stereo_rig(baseline_m=0.0, focal_px=500, width=640, height=480)
