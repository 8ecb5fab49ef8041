"""Trajectory models: exact velocities, bounds, formations, slot assignment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from geometry.errors import InputError
from scenarios import trajectories as tr

H = 1e-5  # central-difference step (s)


def _central_difference(model, times):
    """(pos, vel, numerical vel) of ``model(times) -> (pos, vel)`` by central differences."""
    pos, vel = model(times)
    plus, _ = model(times + H)
    minus, _ = model(times - H)
    return pos, vel, (plus - minus) / (2 * H)


def _models():
    rng_seed = 7

    def fresh():
        return np.random.default_rng(rng_seed)  # same draws for t, t+h and t-h

    segs = tr.random_maneuver_segments(
        rng=fresh(),
        position_world=(0, 20, 0),
        velocity_mps=(3, 0, 0),
        t0_s=0,
        t1_s=10,
        accel_max_mps2=19.6,
        speed_max_mps=12,
    )
    keys = np.stack(
        [
            tr.grid_formation(9, spacing_m=2, centre_world=(0, 50, 10)),
            tr.sphere_formation(9, spacing_m=2, centre_world=(0, 50, 10)),
            tr.ring_formation(9, spacing_m=2, centre_world=(0, 50, 10)),
        ]
    )
    return {
        "constant_velocity": lambda t: tr.constant_velocity(
            t, position_world=(1, 2, 3), velocity_mps=(0.5, -1, 0.2), t_ref_s=2
        ),
        "coordinated_turn": lambda t: tr.coordinated_turn(
            t, position_world=(0, 10, 1), velocity_mps=(2, 1, 0.3), yaw_rate_radps=-0.7
        ),
        "racetrack": lambda t: tr.racetrack(
            t, position_world=(0, 10, 1), velocity_mps=(1, 0, 0), straight_s=2.5, yaw_rate_radps=0.8
        ),
        "hover": lambda t: tr.hover_jitter(t, anchor_world=(0, 5, 0), rng=fresh(), amplitude_m=0.3),
        "maneuver": lambda t: tr.evaluate_segments(t, segs),
        "fly_through": lambda t: tr.fly_through(
            t, entry_world=(-20, 15, 0), exit_world=(20, 15, 2), t_entry_s=1, t_exit_s=7
        ),
        "crossing": lambda t: [
            a.reshape(-1, 3)
            for a in tr.crossing_paths(
                t, point_world=(0, 15, 0), time_s=5, velocities_mps=np.array([[2, 0, 0], [-1, 0, 1.0]])
            )
        ],
        "formation_morph": lambda t: [
            a.reshape(-1, 3) for a in tr.formation_morph(t, keyframes=keys, key_times_s=[0, 4, 8], transition_s=3)
        ],
    }


@pytest.mark.parametrize("name", list(_models()))
def test_velocity_is_the_derivative_of_position(name):
    times = np.sort(np.random.default_rng(0).uniform(0.0, 10.0, 400))
    _, vel, numeric = _central_difference(_models()[name], times)
    np.testing.assert_allclose(vel, numeric, atol=2e-4 * (1 + np.abs(vel).max()))


def test_coordinated_turn_flies_a_circle_of_radius_v_over_w():
    v0, w, p0 = np.array([3.0, -1.0, 0.0]), 0.6, np.array([1.0, 2.0, 5.0])
    pos, vel = tr.coordinated_turn(np.linspace(0, 20, 200), position_world=p0, velocity_mps=v0, yaw_rate_radps=w)
    speed = np.hypot(*v0[:2])
    radius = speed / w
    centre = p0[:2] + radius * np.array([-v0[1], v0[0]]) / speed  # left of the heading for w > 0
    np.testing.assert_allclose(np.linalg.norm(pos[:, :2] - centre, axis=1), radius, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), speed, rtol=1e-12)
    np.testing.assert_allclose(pos[:, 2], p0[2])


def test_turn_with_zero_yaw_rate_is_a_straight_line():
    t = np.linspace(-3, 3, 50)
    a = tr.coordinated_turn(t, position_world=(1, 2, 3), velocity_mps=(1, 2, 0.5), yaw_rate_radps=0.0)
    b = tr.constant_velocity(t, position_world=(1, 2, 3), velocity_mps=(1, 2, 0.5))
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], atol=1e-12)


def test_racetrack_stays_bounded_at_constant_speed():
    pos, vel = tr.racetrack(
        np.linspace(0, 300, 3000),
        position_world=(0, 0, 0),
        velocity_mps=(1.0, 0, 0),
        straight_s=3.0,
        yaw_rate_radps=0.5,
    )
    # legs of 3 m along x joined by half circles of radius 2 m (diameter 4 m) to the left
    assert pos[:, 0].min() > -2.0 - 1e-9 and pos[:, 0].max() < 3.0 + 2.0 + 1e-9
    assert pos[:, 1].min() > -1e-9 and pos[:, 1].max() < 4.0 + 1e-9
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), 1.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), a_max=st.floats(0.5, 19.6), v_max=st.floats(1.0, 15.0), turn_prob=st.floats(0, 1))
def test_random_maneuver_respects_acceleration_and_speed_bounds(seed, a_max, v_max, turn_prob):
    rng = np.random.default_rng(seed)
    v0 = rng.normal(size=3)
    v0 *= rng.uniform(0, v_max) / np.linalg.norm(v0)
    segs = tr.random_maneuver_segments(
        rng=rng,
        position_world=(0, 30, 0),
        velocity_mps=v0,
        t0_s=0.0,
        t1_s=20.0,
        accel_max_mps2=a_max,
        speed_max_mps=v_max,
        turn_prob=turn_prob,
        home_world=(0, 30, 0),
        home_radius_m=5.0,
    )
    t = np.linspace(0, 20, 4001)
    _, vel = tr.evaluate_segments(t, segs)
    # A velocity difference over dt is the mean acceleration over dt, so it obeys the bound too.
    numeric_accel = np.linalg.norm(np.diff(vel, axis=0), axis=1) / np.diff(t)
    assert numeric_accel.max() <= a_max * (1 + 1e-9)
    assert np.linalg.norm(tr.segment_accelerations(t, segs), axis=1).max() <= a_max * (1 + 1e-9)
    assert np.linalg.norm(vel, axis=1).max() <= v_max * (1 + 1e-9)


def test_random_maneuver_uses_the_acceleration_budget():
    segs = tr.random_maneuver_segments(
        rng=np.random.default_rng(3),
        position_world=(0, 0, 0),
        velocity_mps=(5, 0, 0),
        t0_s=0,
        t1_s=30,
        accel_max_mps2=19.6,
        speed_max_mps=12,
    )
    acc = np.linalg.norm(tr.segment_accelerations(np.linspace(0, 30, 3001), segs), axis=1)
    assert acc.max() > 0.5 * 19.6  # sharp, not a gentle drift


def test_hover_jitter_is_small_and_centred():
    pos, _ = tr.hover_jitter(
        np.linspace(0, 60, 2000), anchor_world=(1, 2, 3), rng=np.random.default_rng(1), amplitude_m=0.2
    )
    assert np.abs(pos - (1, 2, 3)).max() <= 0.2 + 1e-12
    assert np.abs(pos - (1, 2, 3)).max() > 0.05


def test_crossing_paths_meet_at_the_crossing_time():
    vel = np.array([[3.0, 0, 0], [0, 0, 2.0], [-2, 0.1, 1]])
    off = np.array([[0, 0.1, 0], [0, -0.1, 0], [0, 0, 0]])
    pos, v = tr.crossing_paths(
        np.array([0.0, 5.0, 10.0]), point_world=(0, 15, 0), time_s=5.0, velocities_mps=vel, offsets_world=off
    )
    np.testing.assert_allclose(pos[:, 1], np.array([0, 15, 0]) + off)
    np.testing.assert_allclose(pos[:, 2] - pos[:, 0], 10 * vel)
    np.testing.assert_allclose(v[:, 0], vel)


def test_fly_through_hits_entry_and_exit():
    pos, _ = tr.fly_through(
        np.array([2.0, 6.0]), entry_world=(-5, 10, 1), exit_world=(7, 10, 3), t_entry_s=2, t_exit_s=6
    )
    np.testing.assert_allclose(pos, [[-5, 10, 1], [7, 10, 3]])
    with pytest.raises(InputError, match="t_exit_s"):
        tr.fly_through(np.array([0.0]), entry_world=(0, 0, 0), exit_world=(1, 0, 0), t_entry_s=2, t_exit_s=2)


def test_minimum_jerk_profile_endpoints():
    s, ds = tr.minimum_jerk(np.array([0.0, 0.5, 1.0, -1.0, 2.0]))
    np.testing.assert_allclose(s, [0, 0.5, 1, 0, 1])
    np.testing.assert_allclose(ds, [0, 1.875, 0, 0, 0])


def test_formation_morph_hits_keyframes_and_holds_still():
    keys = np.stack(
        [
            tr.grid_formation(16, spacing_m=2, centre_world=(0, 80, 20)),
            tr.ring_formation(16, spacing_m=2, centre_world=(0, 80, 20)),
        ]
    )
    pos, vel = tr.formation_morph(np.array([0.0, 1.0, 4.0, 6.0]), keyframes=keys, key_times_s=[0, 4], transition_s=3)
    np.testing.assert_allclose(pos[:, 0], keys[0], atol=1e-9)
    np.testing.assert_allclose(pos[:, 1], keys[0], atol=1e-9)  # hold before the move starts at t = 1
    np.testing.assert_allclose(pos[:, 2], keys[1], atol=1e-9)
    np.testing.assert_allclose(pos[:, 3], keys[1], atol=1e-9)
    np.testing.assert_allclose(vel[:, [0, 1, 2, 3]], 0.0, atol=1e-12)
    with pytest.raises(InputError, match="transition_s"):
        tr.formation_morph(np.zeros(1), keyframes=keys, key_times_s=[0, 2], transition_s=3)


@pytest.mark.parametrize("shape", ["grid", "ring", "sphere", "text"])
@pytest.mark.parametrize("n", [1, 2, 37, 400])
def test_formations_have_n_slots_at_least_spacing_apart(shape, n):
    build = {
        "grid": tr.grid_formation,
        "ring": tr.ring_formation,
        "sphere": tr.sphere_formation,
        "text": tr.text_formation,
    }[shape]
    pts = build(n, spacing_m=2.0, centre_world=(0, 100, 30))
    assert pts.shape == (n, 3)
    if n > 1:
        assert pdist(pts).min() >= 2.0 - 1e-9
        assert tr.min_spacing(pts) == pytest.approx(pdist(pts).min())


def test_grid_lies_in_a_vertical_plane():
    pts = tr.grid_formation(50, spacing_m=2.0, centre_world=(0, 100, 30), right_world=(1, 1, 0))
    normal = np.array([1.0, -1.0, 0]) / np.sqrt(2)
    np.testing.assert_allclose((pts - (0, 100, 30)) @ normal, 0.0, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 30))
def test_assign_slots_is_a_permutation(seed, n):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    perm = tr.assign_slots(a, b)
    assert sorted(perm.tolist()) == list(range(n))
    greedy = tr.assign_slots(a, b, swap_rounds=0)
    assert sorted(greedy.tolist()) == list(range(n))
    assert np.linalg.norm(a - b[perm], axis=1).max() <= np.linalg.norm(a - b[greedy], axis=1).max() + 1e-12


def test_assign_slots_recovers_a_shuffled_copy():
    a = tr.sphere_formation(200, spacing_m=2, centre_world=(0, 0, 0))
    shuffle = np.random.default_rng(0).permutation(200)
    perm = tr.assign_slots(a, a[shuffle])
    np.testing.assert_array_equal(a[shuffle][perm], a)


def test_assign_slots_greedy_matches_brute_force_greedy():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    expected, used_a, used_b = {}, set(), set()
    for i, j in sorted(itertools.product(range(6), range(6)), key=lambda ij: d[ij]):
        if i not in used_a and j not in used_b:
            expected[i] = j
            used_a.add(i)
            used_b.add(j)
    assert tr.assign_slots(a, b, swap_rounds=0).tolist() == [expected[i] for i in range(6)]


def test_unknown_glyph_is_named():
    with pytest.raises(InputError, match="glyph"):
        tr.text_formation(10, spacing_m=2, centre_world=(0, 0, 0), text="Q?")
