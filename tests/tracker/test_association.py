"""Tests for tracker.association: assignment against brute force and scipy, and gating."""

from __future__ import annotations

from itertools import combinations, permutations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from tracker import association
from tracker.association import assign, gate_pairs_mahalanobis

MISS = 10.0


# ---------------------------------------------------------------- assign: brute force
def best_pair_costs(rows, cols, costs, miss_cost) -> dict[tuple[int, int], float]:
    """Admissible pairs (finite, below the miss cost) with the cheapest of any duplicates."""
    best: dict[tuple[int, int], float] = {}
    for r, c, k in zip(rows, cols, costs):
        if np.isfinite(k) and k < miss_cost:
            best[(int(r), int(c))] = min(best.get((int(r), int(c)), np.inf), float(k))
    return best


def brute_force_gain(pairs: dict[tuple[int, int], float], miss_cost: float) -> float:
    """Minimum of Σ (cost - miss) over all partial one-to-one matchings (itertools)."""
    row_ids = sorted({r for r, _ in pairs})
    col_ids = sorted({c for _, c in pairs})
    best = 0.0  # the empty matching
    for k in range(1, min(len(row_ids), len(col_ids)) + 1):
        for rs in combinations(row_ids, k):
            for cs in permutations(col_ids, k):
                if all((r, c) in pairs for r, c in zip(rs, cs)):
                    best = min(best, sum(pairs[(r, c)] - miss_cost for r, c in zip(rs, cs)))
    return best


def check_matching(mr, mc, pairs) -> float:
    """Validate a returned matching; return its Σ (cost - miss)."""
    assert mr.dtype == np.int64 and mc.dtype == np.int64
    assert mr.shape == mc.shape and mr.ndim == 1
    assert np.all(np.diff(mr) > 0), "sorted by row, each row once"
    assert len(set(mc.tolist())) == mc.size, "each column once"
    assert all((int(r), int(c)) in pairs for r, c in zip(mr, mc)), "only admissible pairs"
    return float(sum(pairs[(int(r), int(c))] - MISS for r, c in zip(mr, mc)))


cost_values = st.one_of(
    st.floats(-20.0, 25.0, allow_nan=False),
    st.sampled_from([np.nan, np.inf, -np.inf, MISS, MISS + 1e-9, MISS - 1e-9, 0.0]),
)


@st.composite
def small_problems(draw):
    n_rows, n_cols = draw(st.integers(0, 4)), draw(st.integers(0, 4))
    n_pairs = draw(st.integers(0, 14)) if n_rows and n_cols else 0
    rows = draw(st.lists(st.integers(0, n_rows - 1), min_size=n_pairs, max_size=n_pairs)) if n_pairs else []
    cols = draw(st.lists(st.integers(0, n_cols - 1), min_size=n_pairs, max_size=n_pairs)) if n_pairs else []
    costs = draw(st.lists(cost_values, min_size=n_pairs, max_size=n_pairs))
    if n_pairs and draw(st.booleans()):  # repeat some pairs with other costs
        k = draw(st.integers(1, n_pairs))
        rows, cols = rows + rows[:k], cols + cols[:k]
        costs = costs + draw(st.lists(cost_values, min_size=k, max_size=k))
    return (np.array(rows, np.int64), np.array(cols, np.int64), np.array(costs, float), (n_rows, n_cols))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(problem=small_problems(), use_shape=st.booleans())
def test_assign_equals_brute_force(problem, use_shape) -> None:
    rows, cols, costs, shape = problem
    pairs = best_pair_costs(rows, cols, costs, MISS)
    mr, mc = assign(rows, cols, costs, miss_cost=MISS, shape=shape if use_shape else None)
    gain = check_matching(mr, mc, pairs)
    assert gain == pytest.approx(brute_force_gain(pairs, MISS), abs=1e-9)


def test_assign_docstring_example_and_edge_cases() -> None:
    mr, mc = assign(np.array([0, 0, 1]), np.array([0, 1, 0]), np.array([1.0, 2.0, 1.5]), miss_cost=10.0)
    np.testing.assert_array_equal(mr, [0, 1])
    np.testing.assert_array_equal(mc, [1, 0])  # 2 + 1.5 beats 1 + a miss
    for shape in (None, (0, 0), (3, 3)):
        e_r, e_c = assign(np.array([], int), np.array([], int), np.array([]), miss_cost=1.0, shape=shape)
        assert e_r.shape == e_c.shape == (0,) and e_r.dtype == e_c.dtype == np.int64
    # every candidate forbidden (NaN, inf, at or above the miss cost): nothing matched
    r, c = assign(
        np.array([0, 1, 2, 3]), np.array([0, 0, 1, 2]), np.array([np.nan, np.inf, 1.0, -np.inf]), miss_cost=1.0
    )
    assert r.size == c.size == 0


@pytest.mark.parametrize("use_shape", [False, True])
def test_assign_takes_every_pair_when_no_row_or_column_repeats(use_shape: bool) -> None:
    """Distinct rows and columns need no solver; the result is still sorted by row, and a
    shared column (or an unsorted input) goes the full way with the same answer."""
    shape = (6, 8) if use_shape else None
    r, c = assign(np.array([0, 2, 5]), np.array([7, 1, 3]), np.array([0.5, 2.0, 1.0]), miss_cost=4.0, shape=shape)
    np.testing.assert_array_equal(r, [0, 2, 5])
    np.testing.assert_array_equal(c, [7, 1, 3])
    r, c = assign(np.array([5, 0, 2]), np.array([3, 7, 1]), np.array([1.0, 0.5, 2.0]), miss_cost=4.0, shape=shape)
    np.testing.assert_array_equal(r, [0, 2, 5])
    np.testing.assert_array_equal(c, [7, 1, 3])
    # column 1 wanted by rows 0 and 2: only one of them gets it (the cheaper total)
    r, c = assign(np.array([0, 2, 5]), np.array([1, 1, 3]), np.array([0.5, 2.0, 1.0]), miss_cost=4.0, shape=shape)
    np.testing.assert_array_equal(r, [0, 5])
    np.testing.assert_array_equal(c, [1, 3])
    # a pair at or above the miss cost is dropped before the shortcut
    r, c = assign(np.array([0, 2]), np.array([1, 4]), np.array([0.5, 4.0]), miss_cost=4.0, shape=shape)
    np.testing.assert_array_equal(r, [0])
    np.testing.assert_array_equal(c, [1])


def test_assign_rejects_mismatched_inputs() -> None:
    with pytest.raises(ValueError, match="equal length"):
        assign(np.array([0, 1]), np.array([0]), np.array([1.0, 2.0]), miss_cost=5.0)


@pytest.mark.parametrize("miss_cost", [np.inf, np.nan])
def test_assign_rejects_a_non_finite_miss_cost(miss_cost) -> None:
    with pytest.raises(ValueError, match="miss_cost"):
        assign(np.array([0]), np.array([0]), np.array([1.0]), miss_cost=miss_cost)


# ---------------------------------------------------------------- assign: large sparse problems
def dense_reference_total(rows, cols, costs, n_rows, n_cols, miss_cost) -> float:
    """Σ matched cost + miss × unmatched rows from one dense scipy LSA with miss columns.

    Columns ``n_cols + i`` are row i's private "miss" column; forbidden entries cost BIG.
    """
    big = 1e9
    matrix = np.full((n_rows, n_cols + n_rows), big)
    ok = np.isfinite(costs) & (costs < miss_cost)
    np.minimum.at(matrix, (rows[ok], cols[ok]), costs[ok])
    matrix[np.arange(n_rows), n_cols + np.arange(n_rows)] = miss_cost
    ri, ci = linear_sum_assignment(matrix)
    total = float(matrix[ri, ci].sum())
    assert total < big  # the miss columns make it always feasible
    return total


def total_cost(mr, mc, rows, cols, costs, n_rows, miss_cost) -> float:
    pairs = best_pair_costs(rows, cols, costs, miss_cost)
    assert len(set(mc.tolist())) == mc.size and np.all(np.diff(mr) > 0)
    return sum(pairs[(int(r), int(c))] for r, c in zip(mr, mc)) + miss_cost * (n_rows - mr.size)


def sparse_problem(rng: np.random.Generator, n: int, clustered: bool):
    """~3 candidates per row over n × n; ``clustered`` confines them to blocks of 8 columns."""
    rows, cols = [], []
    for r in range(n):
        k = rng.integers(0, 5)
        if clustered:
            base = (r // 8) * 8
            cand = base + rng.choice(8, size=min(k, 8), replace=False)
        else:
            cand = rng.choice(n, size=k, replace=False)
        rows += [r] * len(cand)
        cols += list(cand)
    rows, cols = np.array(rows, np.int64), np.array(cols, np.int64)
    costs = rng.uniform(0.0, 12.0, rows.size)
    costs[rng.random(rows.size) < 0.05] = np.nan
    dup = rng.choice(rows.size, size=rows.size // 10, replace=False)  # duplicate pairs
    return (
        np.concatenate([rows, rows[dup]]),
        np.concatenate([cols, cols[dup]]),
        np.concatenate([costs, rng.uniform(0.0, 12.0, dup.size)]),
    )


@pytest.mark.parametrize("clustered", [False, True], ids=["random-gating", "clustered-gating"])
@pytest.mark.parametrize("use_shape", [False, True])
def test_sparse_component_path_matches_dense_scipy(clustered: bool, use_shape: bool) -> None:
    n = 200
    assert n * n > association._DENSE_LIMIT  # the component path is the one under test
    rng = np.random.default_rng(99 + clustered)
    rows, cols, costs = sparse_problem(rng, n, clustered)
    mr, mc = assign(rows, cols, costs, miss_cost=MISS, shape=(n, n) if use_shape else None)
    got = total_cost(mr, mc, rows, cols, costs, n, MISS)
    assert got == pytest.approx(dense_reference_total(rows, cols, costs, n, n, MISS), abs=1e-8)


def test_sparse_path_equals_the_dense_path(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(4)
    rows, cols, costs = sparse_problem(rng, 120, clustered=False)
    sparse = assign(rows, cols, costs, miss_cost=MISS)
    monkeypatch.setattr(association, "_DENSE_LIMIT", 10**9)
    dense = assign(rows, cols, costs, miss_cost=MISS)
    assert total_cost(*sparse, rows, cols, costs, 120, MISS) == pytest.approx(
        total_cost(*dense, rows, cols, costs, 120, MISS), abs=1e-9
    )


@pytest.mark.parametrize("integer_costs", [False, True], ids=["distinct-costs", "tied-costs"])
def test_small_components_match_dense_scipy(integer_costs: bool) -> None:
    """Many separate crossings of 2-3 rows and 2-3 columns (solved by enumeration), some with
    duplicate pairs, ties and missing pairs."""
    rng = np.random.default_rng(7 + integer_costs)
    rows, cols = [], []
    r_base = c_base = 0
    for _ in range(150):
        n_r, n_c = rng.integers(2, 4, size=2)
        pairs = [(r, c) for r in range(n_r) for c in range(n_c) if rng.random() < 0.7]
        pairs += [(r, r % n_c) for r in range(n_r)] + [(c % n_r, c) for c in range(n_c)]  # every row and column
        pairs += [pairs[0]] if rng.random() < 0.2 else []  # a duplicate pair now and then
        rows += [r_base + r for r, _ in pairs]
        cols += [c_base + c for _, c in pairs]
        r_base, c_base = r_base + n_r, c_base + n_c
    rows, cols = np.array(rows, np.int64), np.array(cols, np.int64)
    costs = rng.integers(0, 6, rows.size).astype(float) if integer_costs else rng.uniform(0.0, 12.0, rows.size)
    assert r_base * c_base > association._DENSE_LIMIT
    mr, mc = assign(rows, cols, costs, miss_cost=MISS)
    got = total_cost(mr, mc, rows, cols, costs, r_base, MISS)
    assert got == pytest.approx(dense_reference_total(rows, cols, costs, r_base, c_base, MISS), abs=1e-8)


# ---------------------------------------------------------------- gating
def random_gating_problem(rng: np.random.Generator, T: int, D: int, n_groups: int, gate_chi2: float):
    predicted = rng.uniform(0, 400, (T, 2))
    A = rng.normal(0, 1, (T, 2, 2)) * rng.uniform(1, 8, (T, 1, 1))
    S = A @ np.swapaxes(A, 1, 2) + np.eye(2)
    S_inv = np.linalg.inv(S)
    radius = np.sqrt(gate_chi2 * np.linalg.eigvalsh(S)[:, -1])
    radius[rng.random(T) < 0.1] = np.nan
    radius[rng.random(T) < 0.05] = np.inf
    # detections: some near predictions (so the gates catch something), the rest uniform
    near = predicted[rng.integers(0, T, D // 2)] + rng.normal(0, 5, (D // 2, 2))
    detections = np.vstack([near, rng.uniform(0, 400, (D - D // 2, 2))])
    return predicted, S_inv, radius, detections, rng.integers(0, n_groups, T), rng.integers(0, n_groups, D)


def brute_force_gate(predicted, S_inv, radius, detections, gate_chi2, row_group, col_group):
    out = {}
    for t in range(predicted.shape[0]):
        if not np.isfinite(radius[t]):
            continue
        for d in range(detections.shape[0]):
            if row_group[t] == col_group[d]:
                nu = detections[d] - predicted[t]
                d2 = float(nu @ S_inv[t] @ nu)
                if d2 < gate_chi2:
                    out[(t, d)] = d2
    return out


def as_dict(ti, di, d2) -> dict[tuple[int, int], float]:
    assert len(set(zip(ti.tolist(), di.tolist()))) == ti.size, "no duplicate pairs"
    return {(int(t), int(d)): float(v) for t, d, v in zip(ti, di, d2)}


@pytest.mark.parametrize("n_groups", [1, 3])
def test_sweep_gating_equals_dense_gating(n_groups: int, monkeypatch: pytest.MonkeyPatch) -> None:
    gate = 13.8
    rng = np.random.default_rng(17 + n_groups)
    T, D = 120, 90
    assert T * D > association._DENSE_LIMIT
    pred, S_inv, radius, dets, rg, cg = random_gating_problem(rng, T, D, n_groups, gate)
    groups = dict(row_group=rg, col_group=cg) if n_groups > 1 else {}
    if n_groups == 1:
        rg, cg = np.zeros(T, int), np.zeros(D, int)
    sweep = as_dict(*gate_pairs_mahalanobis(pred, S_inv, radius, dets, gate_chi2=gate, **groups))
    monkeypatch.setattr(association, "_DENSE_LIMIT", 10**9)
    dense = as_dict(*gate_pairs_mahalanobis(pred, S_inv, radius, dets, gate_chi2=gate, **groups))
    expected = brute_force_gate(pred, S_inv, radius, dets, gate, rg, cg)
    assert len(expected) > 20  # the gates caught something
    assert sweep.keys() == dense.keys() == expected.keys()
    for key, d2 in expected.items():
        assert sweep[key] == pytest.approx(d2, rel=1e-12)
        assert dense[key] == pytest.approx(d2, rel=1e-12)


@pytest.mark.parametrize("T, D", [(0, 0), (0, 5), (4, 0)])
def test_gating_with_an_empty_side_is_empty(T: int, D: int) -> None:
    ti, di, d2 = gate_pairs_mahalanobis(
        np.zeros((T, 2)),
        np.tile(np.eye(2), (T, 1, 1)),
        np.ones(T),
        np.zeros((D, 2)),
        gate_chi2=9.0,
        row_group=np.zeros(T, np.int64),
        col_group=np.zeros(D, np.int64),
    )
    assert ti.shape == di.shape == d2.shape == (0,)
    assert ti.dtype == di.dtype == np.int64


@pytest.mark.parametrize("T", [3, 100])  # dense and sweep paths
def test_gating_excludes_rows_with_a_non_finite_radius(T: int) -> None:
    predicted = np.zeros((T, 2))
    detections = np.zeros((60, 2))  # every detection sits exactly on every prediction
    radius = np.full(T, 5.0)
    radius[0], radius[1] = np.nan, np.inf
    ti, di, d2 = gate_pairs_mahalanobis(predicted, np.tile(np.eye(2), (T, 1, 1)), radius, detections, gate_chi2=4.0)
    assert set(ti.tolist()) == set(range(2, T))
    assert ti.size == (T - 2) * 60 and np.all(d2 == 0.0)


def test_gating_needs_both_groups_or_neither() -> None:
    with pytest.raises(ValueError, match="row_group"):
        gate_pairs_mahalanobis(
            np.zeros((2, 2)),
            np.tile(np.eye(2), (2, 1, 1)),
            np.ones(2),
            np.zeros((3, 2)),
            gate_chi2=1.0,
            row_group=np.zeros(2, np.int64),
        )


def test_the_trackers_gate_box_holds_the_whole_gate_ellipse() -> None:
    """The tracker's box prefilter half-size sqrt(g · max(S_uu, S_vv)) contains every point of
    the gate ellipse ν' S⁻¹ ν = g (and its inverse and log-determinant are S's)."""
    from tracker.measurement import gating_inverse_2x2 as _gating_inverse_2x2

    rng = np.random.default_rng(5)
    A = rng.normal(size=(300, 2, 2)) * rng.uniform(0.1, 30.0, (300, 1, 1))
    S = A @ A.transpose(0, 2, 1) + 0.01 * np.eye(2)
    S_inv, logdet, extent = _gating_inverse_2x2(S)
    np.testing.assert_allclose(S_inv, np.linalg.inv(S), rtol=1e-9, atol=0)
    np.testing.assert_allclose(logdet, np.linalg.slogdet(S)[1], rtol=1e-12, atol=1e-12)
    g = 16.0
    theta = np.linspace(0.0, 2.0 * np.pi, 721)
    circle = np.stack([np.cos(theta), np.sin(theta)])  # (2, K)
    edge = np.sqrt(g) * (np.linalg.cholesky(S) @ circle)  # (N, 2, K): points with ν' S⁻¹ ν = g
    half = np.sqrt(g * extent)
    assert np.all(np.abs(edge).max(axis=2).max(axis=1) <= half * (1 + 1e-9))
    assert np.all(np.abs(edge).max(axis=2).max(axis=1) >= half * (1 - 1e-3))  # and it is the tightest square
