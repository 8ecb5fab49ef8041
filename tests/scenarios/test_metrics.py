"""Tests for scenarios.metrics: hand-built scenes, a brute-force reference, py-motmetrics."""

from __future__ import annotations

import itertools
import json
import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.errors import InputError
from scenarios.metrics import MatchedPairs, evaluate, range_error_in_band

# ------------------------------------------------------------------ builders


def truth_table(rows, *, views=None):
    """rows: (frame, drone_id, x, y, z); views: optional per-row visible_views."""
    a = np.asarray(rows, dtype=float).reshape(-1, 5)
    out = {
        "frame": a[:, 0].astype(np.int64),
        "time_s": a[:, 0] / 30.0,
        "drone_id": a[:, 1].astype(np.int64),
        "position": a[:, 2:5],
        "velocity": np.zeros((a.shape[0], 3)),
    }
    if views is not None:
        out["visible_views"] = np.asarray(views, dtype=np.int64)
    return out


def track_table(rows, *, status=None, covariance=None):
    """rows: (frame, track_id, x, y, z)."""
    a = np.asarray(rows, dtype=float).reshape(-1, 5)
    out = {
        "frame": a[:, 0].astype(np.int64),
        "time_s": a[:, 0] / 30.0,
        "track_id": a[:, 1].astype(np.int64),
        "position": a[:, 2:5],
        "velocity": np.zeros((a.shape[0], 3)),
        "status": np.array(status if status is not None else ["confirmed"] * a.shape[0]),
    }
    if covariance is not None:
        out["covariance"] = np.asarray(covariance, dtype=float)
    return out


def line_truth(n_frames, drones):
    """Drone k sits at (10 k, 0, 0) for every frame."""
    return [(f, d, 10.0 * d, 0.0, 0.0) for f in range(n_frames) for d in drones]


# ---------------------------------------------------------------- hand scenes


def test_perfect_tracks_score_one():
    truth = line_truth(10, [1, 2, 3])
    tracks = [(f, 100 + d, x, y, z) for f, d, x, y, z in truth]
    r = evaluate(truth_table(truth), track_table(tracks))
    assert (r.mota, r.idf1, r.idp, r.idr) == (1.0, 1.0, 1.0, 1.0)
    assert (r.num_switches, r.num_fragmentations, r.num_false_positives, r.num_misses) == (0, 0, 0, 0)
    assert r.num_gt == r.num_matches == 30
    assert r.motp_m == 0.0 and r.position_rmse_m == 0.0
    assert (r.mostly_tracked, r.partially_tracked, r.mostly_lost) == (3, 0, 0)
    assert r.num_truth_ids == 3 and r.num_track_ids == 3


def test_id_swap_counts_two_switches_and_idf1_by_hand():
    # Drones 1 and 2 are 10 m apart; tracks A=7, B=8 follow 1, 2 for frames 0-2,
    # then swap for frames 3-9: both truth ids change track id once.
    truth = line_truth(10, [1, 2])
    tracks = []
    for f in range(10):
        a_on, b_on = (1, 2) if f < 3 else (2, 1)
        tracks += [(f, 7, 10.0 * a_on, 0, 0), (f, 8, 10.0 * b_on, 0, 0)]
    r = evaluate(truth_table(truth), track_table(tracks))
    assert r.num_switches == 2
    assert r.mota == pytest.approx(1 - 2 / 20)
    # Best one-to-one id map: 1<->B and 2<->A, 7 frames each -> IDTP 14 of 20 + 20 rows.
    assert r.idtp == 14
    assert r.idf1 == pytest.approx(2 * 14 / 40)
    assert r.idp == pytest.approx(14 / 20) and r.idr == pytest.approx(14 / 20)
    assert r.num_fragmentations == 0


def test_gap_is_one_fragmentation_and_misses():
    truth = line_truth(10, [1])
    tracks = [(f, 5, 10.0, 0.2, 0) for f in range(10) if f not in (4, 5)]
    r = evaluate(truth_table(truth), track_table(tracks))
    assert (r.num_misses, r.num_fragmentations, r.num_switches) == (2, 1, 0)
    assert r.mota == pytest.approx(1 - 2 / 10)
    assert r.motp_m == pytest.approx(0.2)


def test_two_gaps_two_fragmentations_and_trailing_loss_is_none():
    truth = line_truth(12, [1])
    two_gaps = [(f, 5, 10.0, 0, 0) for f in range(12) if f not in (2, 6, 7)]
    assert evaluate(truth_table(truth), track_table(two_gaps)).num_fragmentations == 2
    lost_at_end = [(f, 5, 10.0, 0, 0) for f in range(6)]
    r = evaluate(truth_table(truth), track_table(lost_at_end))
    assert (r.num_fragmentations, r.num_misses) == (0, 6)
    assert (r.mostly_tracked, r.partially_tracked, r.mostly_lost) == (0, 1, 0)


def test_gap_then_new_id_is_a_switch_and_a_fragmentation():
    truth = line_truth(8, [1])
    tracks = [(f, 5 if f < 3 else 6, 10.0, 0, 0) for f in range(8) if f != 3]
    r = evaluate(truth_table(truth), track_table(tracks))
    assert (r.num_switches, r.num_fragmentations, r.num_misses) == (1, 1, 1)
    assert r.mota == pytest.approx(1 - 2 / 8)


def test_far_track_is_false_positive():
    truth = line_truth(5, [1])
    tracks = [(f, 5, 10.0, 0, 0) for f in range(5)] + [(f, 9, 50.0, 0, 0) for f in range(2)]
    r = evaluate(truth_table(truth), track_table(tracks))
    assert (r.num_false_positives, r.num_misses, r.num_matches) == (2, 0, 5)
    assert r.mota == pytest.approx(1 - 2 / 5)
    assert r.idtp == 5 and r.idp == pytest.approx(5 / 7)


def test_threshold_is_inclusive_and_scales():
    truth = truth_table([(0, 1, 0, 0, 0)])
    assert evaluate(truth, track_table([(0, 5, 1.0, 0, 0)])).num_matches == 1
    assert evaluate(truth, track_table([(0, 5, 1.01, 0, 0)])).num_matches == 0
    assert evaluate(truth, track_table([(0, 5, 1.9, 0, 0)]), match_dist_m=2.0).num_matches == 1


def test_hungarian_maximises_matches_not_greedy_nearest():
    # Greedy nearest would give X to A and leave B unmatched; the optimum matches both.
    truth = truth_table([(0, 1, 0.0, 0, 0), (0, 2, 1.5, 0, 0)])
    tracks = track_table([(0, 10, 0.7, 0, 0), (0, 11, -0.9, 0, 0)])
    r = evaluate(truth, tracks)
    assert r.num_matches == 2 and r.num_false_positives == 0
    assert dict(zip(r.pairs.truth_id.tolist(), r.pairs.track_id.tolist())) == {1: 11, 2: 10}
    assert r.motp_m == pytest.approx((0.9 + 0.8) / 2)


def test_continuity_keeps_previous_match_over_a_closer_track():
    truth = truth_table([(0, 1, 0, 0, 0), (1, 1, 0, 0, 0)])
    tracks = track_table([(0, 10, 0.6, 0, 0), (1, 10, 0.6, 0, 0), (1, 11, 0.1, 0, 0)])
    r = evaluate(truth, tracks)
    assert r.pairs.track_id.tolist() == [10, 10]
    assert (r.num_switches, r.num_false_positives) == (0, 1)
    # Without the history in frame 0 the closer track wins.
    late = evaluate(truth_table([(1, 1, 0, 0, 0)]), tracks)
    assert late.pairs.track_id.tolist() == [11]


def test_continuity_is_previous_frame_only_but_switch_uses_last_match():
    # Matched to 10 in frame 0, missed in frame 1, then 11 is closer in frame 2:
    # the Hungarian step picks 11 and that is a switch against the last match.
    truth = truth_table([(f, 1, 0, 0, 0) for f in range(3)])
    tracks = track_table([(0, 10, 0.6, 0, 0), (2, 10, 0.6, 0, 0), (2, 11, 0.1, 0, 0)])
    r = evaluate(truth, tracks)
    assert r.pairs.track_id.tolist() == [10, 11]
    assert (r.num_switches, r.num_misses, r.num_false_positives, r.num_fragmentations) == (1, 1, 1, 1)


def test_dont_care_rows_are_neither_gt_nor_false_positive():
    truth = truth_table([(0, 1, 0, 0, 0), (0, 2, 10, 0, 0), (1, 2, 10, 0, 0)], views=[2, 0, 1])
    tracks = track_table([(0, 5, 0.1, 0, 0), (0, 6, 10.2, 0, 0), (1, 6, 10.2, 0, 0)])
    r = evaluate(truth, tracks, min_views=1)
    assert (r.num_gt, r.num_matches, r.num_false_positives, r.num_ignored) == (2, 2, 0, 1)
    assert r.mota == 1.0 and r.idf1 == 1.0
    # min_views=2 makes the frame-1 row don't-care too; min_views=0 counts every row.
    r2 = evaluate(truth, tracks, min_views=2)
    assert (r2.num_gt, r2.num_matches, r2.num_ignored, r2.num_false_positives) == (1, 1, 2, 0)
    r0 = evaluate(truth, tracks, min_views=0)
    assert (r0.num_gt, r0.num_matches, r0.num_ignored) == (3, 3, 0)


def test_dont_care_is_matched_after_real_truth():
    # The dc row is nearer to both tracks, but the real row takes the nearest first.
    truth = truth_table([(0, 1, 0, 0, 0), (0, 2, 0.5, 0, 0)], views=[2, 0])
    tracks = track_table([(0, 5, 0.4, 0, 0), (0, 6, 0.45, 0, 0), (0, 7, 0.55, 0, 0)])
    r = evaluate(truth, tracks)
    assert r.pairs.track_id.tolist() == [5]
    # 6 goes to the dc row (ignored); 7 is left over and is a false positive.
    assert (r.num_ignored, r.num_false_positives) == (1, 1)


def test_range_bins_and_band_by_hand():
    origin = np.array([10.0, -3.0, 1.0])
    truth_r = [5.5, 6.2, 6.8, 7.9]
    rel = [0.02, -0.01, 0.03, 0.10]  # signed relative range error per drone
    direction = np.array([0.6, 0.0, 0.8])
    truth = [(0, k, *(origin + r * direction)) for k, r in enumerate(truth_r)]
    tracks = [(0, 50 + k, *(origin + r * (1 + e) * direction)) for k, (r, e) in enumerate(zip(truth_r, rel))]
    res = evaluate(truth_table(truth), track_table(tracks), origin_world=origin, range_bin_m=1.0)
    assert [(b.lo_m, b.hi_m, b.count) for b in res.range_bins] == [(5, 6, 1), (6, 7, 2), (7, 8, 1)]
    mid = res.range_bins[1]
    assert mid.mean_error_pct == pytest.approx(2.0) and mid.median_error_pct == pytest.approx(2.0)
    assert mid.mean_signed_error_pct == pytest.approx(1.0)
    assert res.mean_range_error_pct == pytest.approx(100 * np.mean(np.abs(rel)))
    assert res.mean_signed_range_error_pct == pytest.approx(100 * np.mean(rel))
    assert range_error_in_band(res, 5.7, 7.7) == pytest.approx(2.0)
    assert range_error_in_band(res.pairs, 5.0, 8.0) == pytest.approx(res.mean_range_error_pct)
    assert math.isnan(range_error_in_band(res, 20.0, 30.0))
    np.testing.assert_allclose(res.pairs.truth_range_m, truth_r)
    wide = evaluate(truth_table(truth), track_table(tracks), origin_world=origin, range_bin_m=2.5)
    assert [(b.lo_m, b.count) for b in wide.range_bins] == [(5.0, 3), (7.5, 1)]
    with pytest.raises(InputError, match="band"):
        range_error_in_band(res, 3.0, 1.0)


def random_spd(rng, n, lo_m, hi_m):
    """n random covariances with standard deviations in [lo_m, hi_m] along random axes."""
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    sig = rng.uniform(lo_m, hi_m, size=(n, 3))
    return np.einsum("nij,nj,nkj->nik", q, sig**2, q)


def test_nees_of_consistent_gaussian_tracks_is_three():
    rng = np.random.default_rng(20240611)
    n_drones, n_frames = 200, 100
    f = np.repeat(np.arange(n_frames), n_drones)
    d = np.tile(np.arange(n_drones), n_frames)
    p = np.stack([20.0 * (d % 20), 20.0 * (d // 20), np.full(d.size, 5.0)], axis=1)
    cov = random_spd(rng, d.size, 0.03, 0.15)
    err = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(d.size, 3)))
    status = np.where(rng.random(d.size) < 0.5, "confirmed", "coasting")
    stated = np.where((status == "coasting")[:, None, None], cov / 4.0, cov)  # coasting rows overconfident
    stated[:7] = np.nan  # unknown covariance: left out
    truth = {"frame": f, "drone_id": d, "position": p}
    tracks = {"frame": f, "track_id": d + 1000, "position": p + err, "status": status, "covariance": stated}
    r = evaluate(truth, tracks, match_dist_m=1.0)
    assert r.num_matches == d.size
    conf = (status == "confirmed") & ~np.isin(np.arange(d.size), np.arange(7))
    # Mean of chi2(3) over n rows: sd sqrt(6 / n) ~ 0.025 here; 0.12 is about 5 sd.
    assert r.num_nees_confirmed == conf.sum()
    assert abs(r.mean_nees_confirmed - 3.0) < 0.12
    nees_ref = np.array([e @ np.linalg.inv(c) @ e for e, c in zip(err[7:], stated[7:])])
    assert r.num_nees_all == d.size - 7
    assert r.mean_nees_all == pytest.approx(nees_ref.mean(), rel=1e-9)
    assert r.position_rmse_m == pytest.approx(math.sqrt(np.mean(np.sum(err**2, axis=1))), rel=1e-12)


def test_velocity_rmse_over_matches():
    truth = truth_table([(0, 1, 0, 0, 0), (1, 1, 0, 0, 0)])
    truth["velocity"] = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    tracks = track_table([(0, 4, 0, 0, 0), (1, 4, 0, 0, 0), (1, 9, 30, 0, 0)])
    tracks["velocity"] = np.array([[1.0, 3.0, 0], [1.0, 0, 4.0], [100.0, 0, 0]])
    r = evaluate(truth, tracks)
    assert r.velocity_rmse_mps == pytest.approx(math.sqrt((9 + 16) / 2))
    del tracks["velocity"]
    assert math.isnan(evaluate(truth, tracks).velocity_rmse_mps)


# ---------------------------------------------------------------- empty inputs


def test_no_tracks():
    truth = truth_table(line_truth(4, [1, 2]))
    for tracks in ({}, track_table([])):
        r = evaluate(truth, tracks)
        assert (r.num_gt, r.num_misses, r.num_false_positives, r.num_matches) == (8, 8, 0, 0)
        assert r.mota == 0.0 and r.idf1 == 0.0 and r.idr == 0.0
        assert math.isnan(r.motp_m) and math.isnan(r.idp) and math.isnan(r.mean_nees_all)
        assert r.mostly_lost == 2 and r.range_bins == ()
        assert r.summary()["motp_m"] is None
        assert "n/a" in r.format_table()


def test_no_truth():
    r = evaluate(truth_table([]), track_table([(0, 3, 1, 2, 3), (1, 3, 1, 2, 3)]))
    assert (r.num_gt, r.num_false_positives, r.num_truth_ids) == (0, 2, 0)
    assert math.isnan(r.mota) and math.isnan(r.idr)
    assert r.idf1 == 0.0 and r.idp == 0.0
    assert r.summary()["mota"] is None


def test_both_empty_is_all_undefined_not_a_crash():
    r = evaluate({}, {})
    assert r.num_frames == 0 and len(r.pairs) == 0
    assert all(math.isnan(v) for v in (r.mota, r.motp_m, r.idf1, r.idp, r.idr, r.position_rmse_m))
    json.dumps(r.summary(), allow_nan=False)
    assert r.format_table()


def test_summary_is_json_and_table_lists_bins():
    truth = line_truth(3, [1, 2])
    tracks = [(f, d + 10, x + 0.1, y, z) for f, d, x, y, z in truth]
    r = evaluate(truth_table(truth), track_table(tracks))
    s = json.loads(json.dumps(r.summary(), allow_nan=False))
    assert s["num_gt"] == 6 and s["mota"] == 1.0
    assert [b["lo_m"] for b in s["range_bins"]] == [10.0, 20.0]
    table = r.format_table()
    assert "[10, 11)" in table and "[20, 21)" in table and "MOTA" in table
    assert isinstance(r.pairs, MatchedPairs) and not r.pairs.distance_m.flags.writeable


# ---------------------------------------------------------------- input errors


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda t, h: t.pop("position"), "truth.position: required column missing"),
        (lambda t, h: h.__setitem__("position", np.zeros((2, 2))), r"tracks: field position: must have shape \(2, 3\)"),
        (lambda t, h: t["position"].__setitem__((1, 2), np.nan), "truth:1: field position: must be finite"),
        (lambda t, h: h.__setitem__("frame", np.array([0, 0])), "tracks:1: field track_id: 4 appears twice in frame 0"),
        (
            lambda t, h: h.__setitem__("status", np.array(["confirmed", "lost"])),
            "tracks:1: field status: must be one of",
        ),
        (lambda t, h: t.__setitem__("frame", np.array([0.0, 1.0])), "truth: field frame: must be integers"),
    ],
)
def test_bad_columns_are_named(mutate, message):
    truth = truth_table([(0, 1, 0, 0, 0), (1, 1, 0, 0, 0)])
    tracks = track_table([(0, 4, 0, 0, 0), (1, 4, 0, 0, 0)])
    mutate(truth, tracks)
    with pytest.raises(InputError, match=message):
        evaluate(truth, tracks)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"match_dist_m": 0.0}, "match_dist_m"),
        ({"match_dist_m": float("nan")}, "match_dist_m"),
        ({"range_bin_m": -1.0}, "range_bin_m"),
        ({"min_views": -1}, "min_views"),
        ({"origin_world": np.zeros(2)}, "origin_world"),
    ],
)
def test_bad_arguments_are_named(kwargs, message):
    with pytest.raises(InputError, match=message):
        evaluate(truth_table([(0, 1, 0, 0, 0)]), track_table([]), **kwargs)


# ------------------------------------------------- brute-force reference


def best_matching(pairs):
    """Exhaustive: the partial matching with the most pairs, then the least total distance.

    pairs: dict (truth_key, track_key) -> distance, only gated pairs.
    """
    keys = sorted(pairs)
    best = ((0, 0.0), {})

    def extend(i, used_t, used_h, chosen, total):
        nonlocal best
        score = (len(chosen), -total)
        if score > (best[0][0], -best[0][1]):
            best = ((len(chosen), total), dict(chosen))
        for k in range(i, len(keys)):
            t, h = keys[k]
            if t not in used_t and h not in used_h:
                chosen[t] = h
                extend(k + 1, used_t | {t}, used_h | {h}, chosen, total + pairs[keys[k]])
                del chosen[t]

    extend(0, frozenset(), frozenset(), {}, 0.0)
    return best[1]


def reference_metrics(truth, tracks, thr, min_views):
    """A slow, direct transcription of the definitions (previous-frame continuity)."""
    vis = truth.get("visible_views", np.full(truth["frame"].size, min_views))
    frames = sorted(set(truth["frame"].tolist()) | set(tracks["frame"].tolist()))
    prev, last = {}, {}
    tp = fp = fn = ign = sw = 0
    dist_sum, hist, co = 0.0, {}, {}
    for f in frames:
        tr = {
            int(g): (truth["position"][i], vis[i] >= min_views)
            for i, g in enumerate(truth["drone_id"])
            if truth["frame"][i] == f
        }
        hy = {int(h): tracks["position"][j] for j, h in enumerate(tracks["track_id"]) if tracks["frame"][j] == f}
        dist = {(g, h): float(np.linalg.norm(p - q)) for g, (p, _) in tr.items() for h, q in hy.items()}
        real = [g for g, (_, ok) in tr.items() if ok]
        match = {g: prev[g] for g in real if g in prev and prev[g] in hy and dist[g, prev[g]] <= thr}
        free = {
            (g, h): d
            for (g, h), d in dist.items()
            if g in real and g not in match and h not in match.values() and d <= thr
        }
        match.update(best_matching(free))
        dc = {(g, h): d for (g, h), d in dist.items() if g not in real and h not in match.values() and d <= thr}
        ignored = set(best_matching(dc).values())
        for g in real:
            hist.setdefault(g, []).append(g in match)
        for g, h in match.items():
            sw += g in last and last[g] != h
            last[g] = h
            dist_sum += dist[g, h]
        for (g, h), d in dist.items():
            if g in real and h not in ignored and d <= thr:
                co[g, h] = co.get((g, h), 0) + 1
        prev = dict(match)
        tp += len(match)
        fn += len(real) - len(match)
        ign += len(ignored)
        fp += len(hy) - len(match) - len(ignored)
    frag = 0
    for seq in hist.values():
        s = "".join("1" if x else "0" for x in seq).strip("0")
        frag += len([run for run in s.split("1") if run])
    gt, n_h = tp + fn, tp + fp
    t_ids, h_ids = sorted({g for g, _ in co}), sorted({h for _, h in co})
    idtp = 0
    padded = h_ids + [None] * len(t_ids)
    for perm in itertools.permutations(padded, len(t_ids)):
        idtp = max(idtp, sum(co.get((g, h), 0) for g, h in zip(t_ids, perm)))
    ratios = [sum(s) / len(s) for s in hist.values()]
    return {
        "num_matches": tp,
        "num_false_positives": fp,
        "num_misses": fn,
        "num_ignored": ign,
        "num_switches": sw,
        "num_fragmentations": frag,
        "idtp": idtp,
        "mostly_tracked": sum(r >= 0.8 for r in ratios),
        "mostly_lost": sum(r < 0.2 for r in ratios),
        "mota": 1 - (fn + fp + sw) / gt if gt else math.nan,
        "motp_m": dist_sum / tp if tp else math.nan,
        "idf1": 2 * idtp / (gt + n_h) if gt + n_h else math.nan,
    }


def random_scene(rng, *, n_truth=3, n_track_ids=4, n_frames=8, box_m=2.0, dont_care=True):
    """A crowded little scene: tracks near truth (noisy, relabelled) and clutter, random dropouts."""
    t_rows, views, h_rows = [], [], []
    for f in range(n_frames):
        present = [g for g in range(n_truth) if rng.random() < 0.85]
        pos = {g: rng.uniform(0, box_m, 3) for g in present}
        for g in present:
            t_rows.append((f, g, *pos[g]))
            views.append(int(rng.integers(0, 3)) if dont_care else 2)
        n_h = int(rng.integers(0, n_track_ids + 1))
        for h in rng.permutation(n_track_ids)[:n_h]:
            anchor = (
                pos[present[int(rng.integers(len(present)))]]
                if present and rng.random() < 0.8
                else rng.uniform(0, box_m, 3)
            )
            h_rows.append((f, 100 + int(h), *(anchor + rng.normal(0, 0.5, 3))))
    return truth_table(t_rows, views=views), track_table(h_rows)


def compare_to_reference(truth, tracks, thr, min_views):
    ours = evaluate(truth, tracks, match_dist_m=thr, min_views=min_views)
    ref = reference_metrics(truth, tracks, thr, min_views)
    for key, expected in ref.items():
        got = getattr(ours, key)
        if isinstance(expected, float) and math.isnan(expected):
            assert math.isnan(got), key
        else:
            assert got == pytest.approx(expected, rel=1e-9, abs=1e-12), key
    return ours


@settings(max_examples=120, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), thr=st.sampled_from([0.5, 1.0, 1.5]), min_views=st.sampled_from([0, 1, 2]))
def test_matches_brute_force_reference(seed, thr, min_views):
    truth, tracks = random_scene(np.random.default_rng(seed))
    compare_to_reference(truth, tracks, thr, min_views)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1))
def test_invariant_under_row_order_and_id_renaming(seed):
    rng = np.random.default_rng(seed)
    truth, tracks = random_scene(rng, n_truth=4, n_track_ids=5, n_frames=6, box_m=3.0)
    base = evaluate(truth, tracks).summary()
    pt, ph = rng.permutation(truth["frame"].size), rng.permutation(tracks["frame"].size)
    shuffled_t = {k: v[pt] for k, v in truth.items()}
    shuffled_h = {k: v[ph] for k, v in tracks.items()}
    shuffled_h["track_id"] = 7 * shuffled_h["track_id"] + 1000  # a bijective relabelling
    assert evaluate(shuffled_t, shuffled_h).summary() == base
    s = base
    assert s["num_matches"] + s["num_misses"] == s["num_gt"]
    assert s["num_matches"] + s["num_false_positives"] + s["num_ignored"] == s["num_track_rows"]
    assert s["idtp"] <= min(s["num_gt"], s["num_track_rows"] - s["num_ignored"])


# ------------------------------------------------------------- py-motmetrics


def motmetrics_summary(truth, tracks, thr):
    mm = pytest.importorskip("motmetrics")
    acc = mm.MOTAccumulator(auto_id=False)
    for f in sorted(set(truth["frame"].tolist()) | set(tracks["frame"].tolist())):
        ti, hj = truth["frame"] == f, tracks["frame"] == f
        d = np.linalg.norm(truth["position"][ti][:, None] - tracks["position"][hj][None], axis=2)
        d[d > thr] = np.nan
        acc.update(truth["drone_id"][ti].tolist(), tracks["track_id"][hj].tolist(), d, frameid=int(f))
    names = [
        "mota",
        "motp",
        "idf1",
        "idtp",
        "num_switches",
        "num_false_positives",
        "num_misses",
        "num_fragmentations",
        "mostly_tracked",
        "mostly_lost",
    ]
    return mm.metrics.create().compute(acc, metrics=names, name="x").iloc[0].to_dict()


OURS_FOR_MM = {
    "mota": "mota",
    "motp": "motp_m",
    "idf1": "idf1",
    "idtp": "idtp",
    "num_switches": "num_switches",
    "num_false_positives": "num_false_positives",
    "num_misses": "num_misses",
    "num_fragmentations": "num_fragmentations",
    "mostly_tracked": "mostly_tracked",
    "mostly_lost": "mostly_lost",
}


def assert_same_as_motmetrics(ours, theirs):
    for their_key, our_key in OURS_FOR_MM.items():
        got, want = getattr(ours, our_key), float(theirs[their_key])
        if math.isnan(want):
            assert math.isnan(got), their_key
        else:
            assert got == pytest.approx(want, rel=1e-9, abs=1e-12), their_key


def sparse_scene(rng, n_truth=4, n_frames=15):
    """Drones 10 m apart, noisy tracks that drop out, change and swap ids, far clutter.

    Each truth row has at most one track within the gate, so continuity rules agree
    (py-motmetrics keeps the last match across misses; we keep the previous frame's).
    """
    current = list(range(n_truth))
    fresh = n_truth
    t_rows, h_rows = [], []
    for f in range(n_frames):
        if rng.random() < 0.2:
            a, b = rng.choice(n_truth, 2, replace=False)
            current[a], current[b] = current[b], current[a]
        for g in range(n_truth):
            if rng.random() < 0.1:
                current[g], fresh = fresh, fresh + 1
            if rng.random() < 0.1:
                continue
            p = np.array([10.0 * g, 0.0, 0.0])
            t_rows.append((f, g, *p))
            if rng.random() < 0.8:
                h_rows.append((f, current[g], *(p + rng.normal(0, 0.6, 3))))
        for _ in range(int(rng.integers(0, 3))):
            h_rows.append((f, fresh, 5.0 + 10.0 * int(rng.integers(n_truth)), 0.0, 0.0))
            fresh += 1
    return truth_table(t_rows), track_table(h_rows)


@pytest.mark.parametrize("seed", range(15))
def test_matches_motmetrics_sparse(seed):
    pytest.importorskip("motmetrics")
    truth, tracks = sparse_scene(np.random.default_rng(seed))
    assert_same_as_motmetrics(evaluate(truth, tracks), motmetrics_summary(truth, tracks, 1.0))


def test_matches_motmetrics_crowded_without_misses():
    # Crowded frames exercise the Hungarian step; with no miss the previous frame's
    # match is also the last match, so py-motmetrics' continuity rule agrees with ours.
    pytest.importorskip("motmetrics")
    rng = np.random.default_rng(7)
    compared = 0
    for _ in range(60):
        t_rows, h_rows = [], []
        for f in range(8):
            for g in range(3):
                p = rng.uniform(0, 2.0, 3)
                t_rows.append((f, g, *p))
                h_rows.append((f, 10 * g + int(rng.integers(2)), *(p + np.clip(rng.normal(0, 0.2, 3), -0.3, 0.3))))
            for c in range(int(rng.integers(0, 3))):
                h_rows.append((f, 100 + c, *rng.uniform(0, 2.0, 3)))
        truth, tracks = truth_table(t_rows), track_table(h_rows)
        ours = evaluate(truth, tracks)
        if ours.num_misses:
            continue
        assert_same_as_motmetrics(ours, motmetrics_summary(truth, tracks, 1.0))
        compared += 1
    assert compared >= 20


# ---------------------------------------------------------------------- scale


def test_scale_1000_drones_300_frames():
    rng = np.random.default_rng(3)
    n, n_frames = 1000, 300
    grid = np.stack(np.meshgrid(*[np.arange(10) * 5.0] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    f = np.repeat(np.arange(n_frames), n)
    d = np.tile(np.arange(n), n_frames)
    pos = grid[d] + np.array([0.5, 0.2, 0.0]) * f[:, None] / 30.0
    truth = {"frame": f, "drone_id": d, "position": pos, "velocity": np.tile([[0.5, 0.2, 0.0]], (f.size, 1))}
    track_id = np.where(f < 150, d, d + n)  # every track is replaced once, half-way
    tracks = {
        "frame": f,
        "track_id": track_id,
        "position": pos + rng.normal(0, 0.05, pos.shape),
        "velocity": truth["velocity"],
        "status": np.full(f.size, "confirmed"),
        "covariance": np.broadcast_to(np.eye(3) * 0.0025, (f.size, 3, 3)),
    }
    t0 = time.perf_counter()
    r = evaluate(truth, tracks)
    elapsed = time.perf_counter() - t0
    print(f"\nevaluate 1000 drones x 300 frames: {elapsed:.2f} s")
    assert (r.num_matches, r.num_switches, r.num_false_positives) == (f.size, n, 0)
    assert r.mota == pytest.approx(1 - n / f.size)
    assert r.idtp == f.size // 2 and r.idf1 == pytest.approx(0.5)
    assert elapsed < 10.0
