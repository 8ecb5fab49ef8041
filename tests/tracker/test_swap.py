"""Pairing-swap test (tracker.swap): evidence that a two-view track's stereo pair is crossed."""

from __future__ import annotations

import numpy as np

from geometry.builders import parallel_stereo_rig
from geometry.epipolar import epipolar_distances, fundamental_matrix
from tracker import ghost_suspects
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.swap import (
    SWAP_DRIFT,
    crossed_tracks_log_likelihood,
    cusum,
    swap_log_likelihood,
)
from tracker.types import CameraDetections, FrameDetections, TrackStatus

RIG = parallel_stereo_rig(baseline_m=1.0, focal_px=960.0, width=1920, height=1080)
LEFT, RIGHT = RIG.cameras
F = fundamental_matrix(LEFT, RIGHT)
SIGMA_D = 0.5 * np.sqrt(2.0)
GATE2 = 16.0


def _always(n, k):
    return np.ones(np.size(n), bool)


def _px(cam, points):
    return cam.project_ideal(np.asarray(points, float))


# Two drones on one epipolar line (same height) but 1.5 px apart vertically: A at 12 m, B at 20 m.
A, B = np.array([-1.0, 12.0, 0.0]), np.array([1.5, 20.0, 0.03])


def test_crossed_pair_with_leftovers_favours_the_swap():
    held_a, held_b = _px(LEFT, [B]), _px(RIGHT, [A])  # the ghost: B's left view with A's right view
    free_a, free_b = _px(LEFT, [A]), _px(RIGHT, [B])
    llr, found = swap_log_likelihood(
        F, held_a, held_b, free_a, free_b, sigma_d_px=SIGMA_D, gate2=GATE2, admissible_ab=_always, admissible_ba=_always
    )
    assert found[0]
    d = epipolar_distances(F, held_a, held_b)[0, 0] / SIGMA_D
    left = epipolar_distances(F, free_a, free_b)[0, 0] / SIGMA_D
    assert np.isclose(llr[0], 0.5 * (d**2 + left**2))  # the swapped pairs are exact here
    assert llr[0] > SWAP_DRIFT


def test_true_pair_next_to_a_free_drone_does_not_favour_the_swap():
    held_a, held_b = _px(LEFT, [A]), _px(RIGHT, [A])
    free_a, free_b = _px(LEFT, [B]), _px(RIGHT, [B])  # a drone not yet tracked, its pair exact
    llr, found = swap_log_likelihood(
        F, held_a, held_b, free_a, free_b, sigma_d_px=SIGMA_D, gate2=GATE2, admissible_ab=_always, admissible_ba=_always
    )
    assert found[0] and llr[0] < 0


def test_no_swap_without_admissible_partners():
    held_a, held_b = _px(LEFT, [B]), _px(RIGHT, [A])
    free_a, free_b = _px(LEFT, [A]), _px(RIGHT, [B])
    llr, found = swap_log_likelihood(
        F,
        held_a,
        held_b,
        free_a,
        free_b,
        sigma_d_px=SIGMA_D,
        gate2=GATE2,
        admissible_ab=lambda n, k: np.zeros(np.size(n), bool),
        admissible_ba=_always,
    )
    assert not found[0] and llr[0] == 0.0
    far = _px(LEFT, [A + [0, 0, 1.0]])  # 80 px off the epipolar line: outside the gate
    _, found = swap_log_likelihood(
        F, held_a, held_b, far, free_b, sigma_d_px=SIGMA_D, gate2=GATE2, admissible_ab=_always, admissible_ba=_always
    )
    assert not found[0]


def test_two_crossed_tracks_exchange_partners_and_true_ones_do_not():
    held_a = _px(LEFT, [A, B, [3.0, 15.0, 2.0]])
    crossed_b = _px(RIGHT, [B, A, [3.0, 15.0, 2.0]])  # tracks 0 and 1 crossed, track 2 alone
    llr, partner = crossed_tracks_log_likelihood(
        F, held_a, crossed_b, np.array([0]), sigma_d_px=SIGMA_D, gate2=GATE2, admissible=_always
    )
    assert partner.tolist() == [1, 0, -1]
    assert llr[0] == llr[1] > SWAP_DRIFT
    true_b = _px(RIGHT, [A, B, [3.0, 15.0, 2.0]])
    llr, partner = crossed_tracks_log_likelihood(
        F, held_a, true_b, np.array([0, 1, 2]), sigma_d_px=SIGMA_D, gate2=GATE2, admissible=_always
    )
    assert partner.tolist() == [-1, -1, -1] and np.all(llr == 0)  # no exchange lowers true pairs' residuals


def test_box_sizes_expose_two_crossed_drones_on_their_shared_epipolar_plane():
    # A near and a far drone exactly on one epipolar plane: a crossed pairing has the same
    # epipolar residuals as the true one, so the epipolar test alone gives no evidence. The
    # crossing pairs a big box with a small one, which the size cue sees.
    near, far = np.array([-1.0, 10.0, 0.0]), np.array([2.0, 40.0, 0.0])
    held_a = _px(LEFT, [near, far])
    crossed_b = _px(RIGHT, [far, near])
    size = {0: 0.35 * 960.0 / near[1], 1: 0.35 * 960.0 / far[1]}  # box px of a 0.35 m drone
    size_a, size_b = np.array([size[0], size[1]]), np.array([size[1], size[0]])
    from tracker.views import LeftoverMatcher

    matcher = LeftoverMatcher(
        RIG.cameras, pixel_sigma_px=0.5, gate_sigmas=4.0, min_range_m=0.3, max_range_m=1000.0, size_ratio_sigma=0.3
    )

    def size_cost(n, m):
        return matcher.pair_size_cost(0, 1, held_a[n], crossed_b[m], size_a[n], size_b[m])

    kw = {"sigma_d_px": SIGMA_D, "gate2": GATE2, "admissible": _always}
    llr, partner = crossed_tracks_log_likelihood(F, held_a, crossed_b, np.array([0]), **kw)
    assert partner.tolist() == [-1, -1]  # epipolar residuals alone: no evidence
    llr, partner = crossed_tracks_log_likelihood(
        F, held_a, crossed_b, np.array([0]), size_cost=size_cost, own_size_cost=lambda n: size_cost(n, n), **kw
    )
    assert partner.tolist() == [1, 0] and llr[0] > 5 * SWAP_DRIFT
    true_b, true_size_b = _px(RIGHT, [near, far]), size_a

    def true_size_cost(n, m):
        return matcher.pair_size_cost(0, 1, held_a[n], true_b[m], size_a[n], true_size_b[m])

    llr, partner = crossed_tracks_log_likelihood(
        F,
        held_a,
        true_b,
        np.array([0, 1]),
        size_cost=true_size_cost,
        own_size_cost=lambda n: true_size_cost(n, n),
        **kw,
    )
    assert partner.tolist() == [-1, -1] and np.all(llr == 0)


def test_cusum_accumulates_and_drifts_back_to_zero():
    s = np.zeros(2)
    for _ in range(5):
        s = cusum(s, np.array([4.0, 0.5]), np.array([True, True]))
    assert np.allclose(s, [5 * (4.0 - SWAP_DRIFT), 0.0])
    s = cusum(s, np.array([9.0, 9.0]), np.array([False, False]))  # nothing found: only the drift
    assert np.allclose(s, [5 * (4.0 - SWAP_DRIFT) - SWAP_DRIFT, 0.0])


def _frames(seconds: float = 2.0, fps: float = 30.0, seed: int = 0):
    """A and B hover on (nearly) one epipolar line; frame 0 has only B's left and A's right
    detections, which pair into a ghost at ~4 m (the true pairs are not there to compete)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(int(seconds * fps)):
        t = k / fps
        pos = np.stack([A, B]) + 0.02 * np.sin(2 * t + np.array([[0.0], [1.0]]))
        views = {}
        for cam, keep in ((LEFT, [k > 0, True]), (RIGHT, [True, k > 0])):
            px = cam.project(pos[keep]) + rng.normal(0.0, 0.5, (int(np.sum(keep)), 2))
            views[cam.name] = CameraDetections(px, np.zeros((px.shape[0], 2)), np.ones(px.shape[0]))
        out.append((FrameDetections(frame=k, time_s=t, views=views), pos))
    return out


def _run(frames):
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    return [tracker.step(f) for f, _ in frames]


def test_a_start_up_ghost_is_replaced_by_the_two_drones():
    frames = _frames()
    results = _run(frames)
    ghost = int(results[0].track_ids[0])
    # removed as a ghost: "lost" (re-acquirable) if it was confirmed by then, else "deleted"
    removed = [e for r in results for e in r.events if e.track_id == ghost and e.kind in ("deleted", "lost")]
    assert removed and "pairing swap" in removed[0].reason and removed[0].frame < 30
    last, pos = results[-1], frames[-1][1]
    confirmed = last.status == int(TrackStatus.CONFIRMED)
    d = np.linalg.norm(last.states[confirmed, None, :3] - pos[None], axis=2)
    assert confirmed.sum() == 2 and np.all(d.min(axis=0) < 0.2)  # one track on each drone, no ghost


def test_without_the_swap_test_the_ghost_persists(monkeypatch):
    """The scene above does need the swap test: the ghost holds its detections otherwise."""
    monkeypatch.setattr(ghost_suspects, "SWAP_THRESHOLD", np.inf)
    frames = _frames()
    results = _run(frames)
    ghost = int(results[0].track_ids[0])
    assert ghost in results[-1].track_ids[results[-1].reported()].tolist()


def test_shared_epipolar_lines_give_the_geometry_distances():
    from tracker.swap import _EpipolarLines

    rig = parallel_stereo_rig(baseline_m=0.5, focal_px=900.0, width=1280, height=720)
    a, b = rig.cameras
    F = fundamental_matrix(a, b)
    rng = np.random.default_rng(2)
    pa, pb = rng.uniform(0, 1000, (7, 2)), rng.uniform(0, 1000, (7, 2))
    D = epipolar_distances(F, pa, pb)
    lines = _EpipolarLines(F, pa, pb, scale=0.5)
    n, m = np.array([0, 3, 3, 6]), np.array([1, 1, 5, 0])
    np.testing.assert_allclose(lines.dense(n), 0.5 * D[n], rtol=1e-12)
    np.testing.assert_allclose(lines.rowwise(n, m), 0.5 * D[n, m], rtol=1e-12)
    np.testing.assert_allclose(lines.own(), 0.5 * np.diag(D), rtol=1e-12)


def test_ghost_heirs_take_ids_only_when_near_and_unambiguous():
    # Two confirmed tracks removed as crossed ghosts; two new pairs take their detections
    # (each new pair shares one detection with each ghost). A ghost hands its ID to the new
    # pair it sits clearly nearest to, within the re-acquisition distance; never when the
    # two are about as near (two drones at one range) or both too far.
    rng = np.random.default_rng(0)
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    for k in range(8):
        views = {
            cam.name: CameraDetections(
                cam.project(np.stack([A, B])) + rng.normal(0, 0.5, (2, 2)), np.zeros((2, 2)), np.ones(2)
            )
            for cam in (LEFT, RIGHT)
        }
        tracker.step(FrameDetections(frame=k, time_s=k / 30, views=views))
    tr = tracker.state.tracks
    assert len(tr) == 2 and np.all(tr.status == int(TrackStatus.CONFIRMED))
    removed = np.ones(2, bool)
    owners = np.array([[0, 1], [1, 0]])  # new pair k holds ghost 0's and ghost 1's detections

    def heirs(ghost0, ghost1, new0, new1):
        tracker.state.tracks = tr.with_(x=np.concatenate([np.stack([ghost0, ghost1]), np.zeros((2, 3))], axis=1))
        return tracker._initiator._ghost_heirs(np.stack([new0, new1]), owners, removed)

    ids = [int(i) for i in tr.ids]
    p, q = np.array([0.0, 30.0, 0.0]), np.array([0.0, 40.0, 0.0])
    assert heirs(p + [0, 0.5, 0], q - [0, 1.0, 0], p, q) == {0: ids[0], 1: ids[1]}  # clear: both IDs carry on
    assert heirs(p + [0, 0.3, 0], p + [0, 1.1, 0], p, p + [0, 2.0, 0]) == {0: ids[0]}  # ghost 1 is ambiguous
    assert heirs(p + [0, 5.0, 0], q + [0, 5.0, 0], p, q) == {}  # both too far


# Box-size evidence: two drones at 10 m and 30 m, each seen by one camera, pair into a ghost
# at ~9 m (epipolar-consistent, boxes plausible for a drone); a second later the near one
# appears in the other camera too.
NEAR, FAR = np.array([1.0, 10.0, 0.0]), np.array([3.3, 30.0, 0.0])


def _box_px(cam, points):
    depth = (points - cam.center_world) @ cam.R[2]
    s = cam.focal_px * 0.35 / depth
    return np.stack([s, s], axis=1)


def _one_view_pair_frames(seconds: float = 3.0, fps: float = 30.0, seed: int = 0, near_in_left_from: float = 1.0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(int(seconds * fps)):
        t = k / fps
        pos = np.stack([NEAR, FAR]) + np.array([0.3, 0.0, 0.0]) * t
        views = {}
        for cam, keep in ((LEFT, [t >= near_in_left_from, True]), (RIGHT, [True, False])):
            P = pos[keep]
            px = cam.project(P) + rng.normal(0.0, 0.5, (len(P), 2))
            views[cam.name] = CameraDetections(px, _box_px(cam, P), np.ones(len(P)))
        out.append((FrameDetections(frame=k, time_s=t, views=views), pos))
    return out


def test_a_pair_whose_boxes_disagree_with_its_range_gives_its_view_back():
    frames = _one_view_pair_frames()
    results = _run(frames)
    ghost = int(results[0].track_ids[0])
    removed = [e for r in results for e in r.events if e.track_id == ghost and e.kind == "lost"]
    assert removed and "boxes disagree" in removed[0].reason
    assert 30 <= removed[0].frame <= 40  # as soon as the near drone's second view is there to take
    last, pos = results[-1], frames[-1][1]
    confirmed = last.reported() & (last.status == int(TrackStatus.CONFIRMED))
    d = np.linalg.norm(last.states[confirmed, :3] - pos[0], axis=1)
    assert confirmed.sum() == 1 and d[0] < 0.2  # one track, on the near drone, with the ghost's ID
    assert int(last.track_ids[confirmed][0]) == ghost


def test_without_box_sizes_the_one_view_ghost_persists():
    """The case above needs the size evidence: with boxes of unknown size (0) nothing tells."""
    frames = []
    for f, pos in _one_view_pair_frames():
        views = {k: CameraDetections(v.centers_px, np.zeros_like(v.sizes_px), v.scores) for k, v in f.views.items()}
        frames.append((FrameDetections(frame=f.frame, time_s=f.time_s, views=views), pos))
    results = _run(frames)
    last, pos = results[-1], frames[-1][1]
    d = np.linalg.norm(last.states[:, :3] - pos[0], axis=1)
    assert not np.any(d < 0.2)


def test_noisy_boxes_of_true_pairs_raise_no_size_suspect():
    """Boxes with the configured 30 % size noise: over 20 s of 12 drones, no true pair is
    taken apart by the size evidence (its average, 1/2 per frame, is below the drift)."""
    rng = np.random.default_rng(7)
    drones = np.column_stack([rng.uniform(-6, 6, 12), rng.uniform(8, 40, 12), rng.uniform(-2, 2, 12)])
    tracker = MultiDroneTracker(RIG, TrackerConfig(pixel_sigma_px=0.5))
    events = []
    for k in range(600):
        t = k / 30.0
        pos = drones + 0.5 * np.sin(0.5 * t + np.arange(12))[:, None] * np.array([1.0, 0.3, 0.2])
        views = {}
        for cam in (LEFT, RIGHT):
            px = cam.project(pos) + rng.normal(0.0, 0.5, (12, 2))
            wh = _box_px(cam, pos) * np.exp(rng.normal(0.0, 0.3, (12, 1)))
            views[cam.name] = CameraDetections(px, wh, np.ones(12))
        events += tracker.step(FrameDetections(frame=k, time_s=t, views=views)).events
    assert not [e for e in events if "boxes disagree" in e.reason]
    assert len({e.track_id for e in events if e.kind == "born"}) == 12
