"""Gating and optimal assignment (Hungarian) on sparse candidate pairs.

Gating finds the candidate pairs with a sweep on the image u coordinate (sort + binary
search), so a 1000-drone frame never compares every track with every detection.

The assignment step is total: empty sides, NaN/inf costs and rows with no admissible
column are handled here, before ``scipy.optimize.linear_sum_assignment`` sees them. Large
problems are never solved densely: pairs whose row and column have no other candidate are
matched directly, the rest are split into connected components of the gating graph and
each component is solved on its own (a 1000-drone swarm gives ~1000 tiny problems, not
one 1000 × 1000 matrix).
"""

from __future__ import annotations

from itertools import permutations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

_DENSE_LIMIT = 4096  # entries; smaller leftover problems are solved as one matrix
_IDS = np.arange(_DENSE_LIMIT, dtype=np.int64)  # shared 0..n-1 index arrays for small problems
_IDS.setflags(write=False)
_SMALL_DENSE = 1024  # entries; whole problems this small skip the sparse bookkeeping


def assign(
    rows: np.ndarray,
    cols: np.ndarray,
    costs: np.ndarray,
    *,
    miss_cost: float,
    shape: tuple[int, int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost one-to-one matching over candidate pairs ``(rows[k], cols[k])``.

    A row may stay unmatched at ``miss_cost``; pairs costing ``miss_cost`` or more, and
    non-finite costs, are never chosen. ``shape`` (rows × columns of the whole problem),
    when given and small, lets the solver skip the sparse bookkeeping. Minimises ``Σ cost(matched) + miss_cost × unmatched rows``.

    Returns
    -------
    (matched_rows, matched_cols) : int64 arrays of equal length, sorted by row.

    Raises
    ------
    ValueError
        Inputs not 1-D of equal length, or a non-finite ``miss_cost``.

    >>> assign(np.array([0, 0, 1]), np.array([0, 1, 0]), np.array([1.0, 2.0, 1.5]), miss_cost=10.0)
    (array([0, 1]), array([1, 0]))
    >>> assign(np.array([], int), np.array([], int), np.array([]), miss_cost=1.0)
    (array([], dtype=int64), array([], dtype=int64))
    """
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    costs = np.asarray(costs, dtype=float)
    if not (rows.shape == cols.shape == costs.shape and rows.ndim == 1):
        raise ValueError(
            f"rows, cols, costs must be 1-D of equal length, got {rows.shape}, {cols.shape}, {costs.shape}"
        )
    if not np.isfinite(miss_cost):
        # An infinite miss cost would turn every gain into -inf, which scipy rejects.
        raise ValueError(f"miss_cost must be a finite number, got {miss_cost}")
    keep = np.isfinite(costs) & (costs < miss_cost)
    rows, cols, gains = rows[keep], cols[keep], costs[keep] - miss_cost  # gains < 0
    if rows.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy()
    if _all_distinct(rows, cols, shape):  # no two candidates share a row or a column: take them all
        return rows, cols
    if shape is not None and shape[0] * shape[1] <= _SMALL_DENSE:
        r, c = _solve_dense(
            rows,
            cols,
            gains,
            shape[0],
            shape[1],
            _IDS[: shape[0]] if shape[0] <= _IDS.size else np.arange(shape[0]),
            _IDS[: shape[1]] if shape[1] <= _IDS.size else np.arange(shape[1]),
        )
        return r, c  # linear_sum_assignment returns rows in increasing order
    # Rows and columns with a single candidate that is also the other side's single one.
    if shape is not None:  # indices are bounded: degree by counting, no sort
        lone = (np.bincount(rows, minlength=shape[0])[rows] == 1) & (np.bincount(cols, minlength=shape[1])[cols] == 1)
    else:
        _, row_inv, row_deg = np.unique(rows, return_inverse=True, return_counts=True)
        _, col_inv, col_deg = np.unique(cols, return_inverse=True, return_counts=True)
        lone = (row_deg[row_inv] == 1) & (col_deg[col_inv] == 1)
    out_r, out_c = [rows[lone]], [cols[lone]]
    rows, cols, gains = rows[~lone], cols[~lone], gains[~lone]
    if rows.size:
        for r, c in _solve_components(rows, cols, gains):
            out_r.append(r)
            out_c.append(c)
    matched_r = np.concatenate(out_r)
    matched_c = np.concatenate(out_c)
    order = np.argsort(matched_r, kind="stable")
    return matched_r[order], matched_c[order]


def _all_distinct(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int] | None) -> bool:
    """Whether the candidate pairs are sorted by row with no row and no column repeated (the
    usual frame of a well-separated swarm, where every gate holds one detection)."""
    if rows.size > 1 and np.count_nonzero(rows[1:] <= rows[:-1]):
        return False
    taken = np.zeros(shape[1] if shape is not None else int(cols.max()) + 1, bool)
    taken[cols] = True
    return np.count_nonzero(taken) == cols.size


def _solve_components(rows: np.ndarray, cols: np.ndarray, gains: np.ndarray):
    """Yield matched (rows, cols) per connected component of the candidate graph.

    Components with a single row (or a single column) — most of them in a swarm — are
    solved together without a Hungarian call: the row takes its best column (the column
    its best row). Only components with several rows and columns go to the solver.
    """
    row_ids, r_local = np.unique(rows, return_inverse=True)
    col_ids, c_local = np.unique(cols, return_inverse=True)
    n_r, n_c = row_ids.size, col_ids.size
    if n_r * n_c <= _DENSE_LIMIT:
        yield _solve_dense(r_local, c_local, gains, n_r, n_c, row_ids, col_ids)
        return
    graph = coo_matrix((np.ones(rows.size), (r_local, n_r + c_local)), shape=(n_r + n_c, n_r + n_c))
    n_comp, labels = connected_components(graph, directed=False)
    pair_label = labels[r_local]
    rows_per = np.bincount(labels[:n_r], minlength=n_comp)
    cols_per = np.bincount(labels[n_r:], minlength=n_comp)
    star = (rows_per[pair_label] == 1) | (cols_per[pair_label] == 1)
    if star.any():
        # the best pair of each star component (single row: its best column; single column: its best row)
        idx = np.flatnonzero(star)
        order = idx[np.lexsort((gains[idx], pair_label[idx]))]
        first = np.r_[True, pair_label[order][1:] != pair_label[order][:-1]]
        best = order[first]
        yield row_ids[r_local[best]], col_ids[c_local[best]]
    rest = np.flatnonzero(~star)
    if rest.size == 0:
        return
    order = rest[np.argsort(pair_label[rest], kind="stable")]
    lab = pair_label[order]
    # local row/column numbers inside each component, from one global renumbering
    _, r_comp = np.unique(lab * n_r + r_local[order], return_inverse=True)
    _, c_comp = np.unique(lab * n_c + c_local[order], return_inverse=True)
    bounds = np.flatnonzero(np.diff(lab)) + 1
    starts = np.r_[0, bounds]
    stops = np.r_[bounds, order.size]
    r_first, r_last = np.minimum.reduceat(r_comp, starts), np.maximum.reduceat(r_comp, starts)
    c_first, c_last = np.minimum.reduceat(c_comp, starts), np.maximum.reduceat(c_comp, starts)
    row_of = np.empty(int(r_comp.max()) + 1, dtype=row_ids.dtype)
    row_of[r_comp] = row_ids[r_local[order]]
    col_of = np.empty(int(c_comp.max()) + 1, dtype=col_ids.dtype)
    col_of[c_comp] = col_ids[c_local[order]]
    g_sorted = gains[order]
    n_rows, n_cols = r_last - r_first + 1, c_last - c_first + 1
    small = (n_rows <= _SMALL_SIDE) & (n_cols <= _SMALL_SIDE)
    if small.any():  # crossings of two or three tracks (most components): solved at once per shape
        code = n_rows * (_SMALL_SIDE + 1) + n_cols
        for shape_code in np.unique(code[small]).tolist():
            comps = np.flatnonzero(small & (code == shape_code))
            shape = divmod(shape_code, _SMALL_SIDE + 1)
            yield from _solve_small(
                comps, shape, starts, stops, r_comp, c_comp, r_first, c_first, g_sorted, row_of, col_of
            )
    for k in np.flatnonzero(~small).tolist():
        lo, hi = int(starts[k]), int(stops[k])
        r0, r1, c0, c1 = int(r_first[k]), int(r_last[k]) + 1, int(c_first[k]), int(c_last[k]) + 1
        yield _solve_dense(
            r_comp[lo:hi] - r0, c_comp[lo:hi] - c0, g_sorted[lo:hi], r1 - r0, c1 - c0, row_of[r0:r1], col_of[c0:c1]
        )


def _matchings(n_r: int, n_c: int) -> tuple[np.ndarray, np.ndarray]:
    """Every complete matching of the smaller side of an ``n_r × n_c`` matrix: (M, L) row and
    column indices, L = min(n_r, n_c)."""
    if n_r <= n_c:
        cols = np.array(list(permutations(range(n_c), n_r)), dtype=np.int64)
        return np.broadcast_to(np.arange(n_r), cols.shape).copy(), cols
    rows = np.array(list(permutations(range(n_r), n_c)), dtype=np.int64)
    return rows, np.broadcast_to(np.arange(n_c), rows.shape).copy()


_MATCHINGS = {(r, c): _matchings(r, c) for r in range(1, 4) for c in range(1, 4)}
_SMALL_SIDE = 3  # components up to this many rows and columns are solved by enumeration


def _solve_small(comps, shape, starts, stops, r_comp, c_comp, r_first, c_first, gains, row_of, col_of):
    """Matched (rows, cols) of the components ``comps`` (their pairs ``starts[k]:stops[k]`` of
    the component-sorted arrays), all of ``shape`` (rows, columns), both at most 3.

    The solver's optimum of a gain matrix (0 where no pair) is its cheapest complete matching
    of the smaller side; all of them are enumerated at once (at most six). Where another
    matching costs the same to 1e-9 but keeps other pairs, the component goes to the solver,
    so the choice is always the one it would make.
    """
    n_r, n_c = shape
    local = np.full(starts.size, -1, dtype=np.int64)
    local[comps] = np.arange(comps.size)
    comp_of_pair = local[np.repeat(np.arange(starts.size), stops - starts)]
    pairs = np.flatnonzero(comp_of_pair >= 0)
    k_of = comp_of_pair[pairs]
    r0, c0 = r_first[comps], c_first[comps]
    m = np.zeros((comps.size, n_r, n_c))  # 0 = "not matched": every real pair has a negative gain
    np.minimum.at(m, (k_of, r_comp[pairs] - r0[k_of], c_comp[pairs] - c0[k_of]), gains[pairs])
    mr, mc = _MATCHINGS[(n_r, n_c)]
    entries = m[:, mr, mc]  # (K, M, L)
    totals = entries.sum(axis=2)
    best = totals.argmin(axis=1)
    # the pairs each matching keeps (its negative entries), as a bit code
    bits = (1 << (mr * n_c + mc)).astype(np.int64)  # (M, L)
    kept = ((entries < 0.0) * bits).sum(axis=2)  # (K, M)
    K = np.arange(comps.size)
    low = totals[K, best]
    near = totals - low[:, None] <= 1e-9 * np.maximum(np.abs(totals), np.abs(low)[:, None])
    tie = np.any(near & (kept != kept[K, best][:, None]), axis=1)
    won = entries[K, best] < 0.0  # (K, L)
    won[tie] = False
    k, j = np.nonzero(won)
    yield row_of[r0[k] + mr[best[k], j]], col_of[c0[k] + mc[best[k], j]]
    for t in np.flatnonzero(tie).tolist():
        lo, hi = int(starts[comps[t]]), int(stops[comps[t]])
        a, b = int(r0[t]), int(c0[t])
        yield _solve_dense(
            r_comp[lo:hi] - a, c_comp[lo:hi] - b, gains[lo:hi], n_r, n_c, row_of[a : a + n_r], col_of[b : b + n_c]
        )


def _solve_dense(r_local, c_local, gains, n_r, n_c, row_ids, col_ids):
    matrix = np.zeros((n_r, n_c))  # 0 = "not matched": every real pair has a negative gain
    np.minimum.at(matrix, (r_local, c_local), gains)
    ri, ci = linear_sum_assignment(matrix)
    chosen = matrix[ri, ci] < 0.0
    return row_ids[ri[chosen]], col_ids[ci[chosen]]


def gate_pairs_mahalanobis(
    predicted_px: np.ndarray,
    S_inv: np.ndarray,
    gate_radius_px: np.ndarray,
    detections_px: np.ndarray,
    *,
    gate_chi2: float,
    row_group: np.ndarray | None = None,
    col_group: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate (row, detection) pairs whose squared Mahalanobis distance is below the gate.

    Parameters
    ----------
    predicted_px : (T, 2) predicted measurement per row (pixels).
    S_inv : (T, 2, 2) inverse innovation covariance per row (1/px²).
    gate_radius_px : (T,) half-size of a square box around each row's prediction that holds
        its gate ellipse (``sqrt(gate_chi2 · max(S_uu, S_vv))`` is the tightest); rows with a
        non-finite radius are excluded.
    detections_px : (D, 2) detections (pixels), finite.
    row_group, col_group : optional (T,) and (D,) integer labels (e.g. the camera): only
        pairs of equal label are candidates, so several images are gated in one call.

    Returns
    -------
    (row_idx, det_idx, d2) for every pair with ``d2 < gate_chi2``.
    """
    if (row_group is None) != (col_group is None):
        raise ValueError("row_group and col_group must be given together (or neither)")
    T, D = predicted_px.shape[0], detections_px.shape[0]
    if T == 0 or D == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e.copy(), np.zeros(0)
    if T * D <= _DENSE_LIMIT:
        # the gate box |du|, |dv| <= radius over the whole small matrix (a NaN radius fails it)
        r = np.where(gate_radius_px < np.inf, gate_radius_px, np.nan)[:, None]
        near = (np.abs(detections_px[None, :, 0] - predicted_px[:, None, 0]) <= r) & (
            np.abs(detections_px[None, :, 1] - predicted_px[:, None, 1]) <= r
        )
        if row_group is not None and col_group is not None:
            near &= row_group[:, None] == col_group[None, :]
        ti, di = near.nonzero()
    else:
        ti, di = _box_candidates(predicted_px, gate_radius_px, detections_px, row_group, col_group)
    nu = detections_px[di] - predicted_px[ti]
    s = S_inv.reshape(-1, 4)[ti]  # (K, 4): S⁻¹ of each candidate's row, flattened
    du, dv = nu[:, 0], nu[:, 1]
    d2 = du * (s[:, 0] * du + (s[:, 1] + s[:, 2]) * dv) + s[:, 3] * (dv * dv)  # ν' S⁻¹ ν
    ok = d2 < gate_chi2
    return ti[ok], di[ok], d2[ok]


def _box_candidates(predicted_px, radius, detections_px, row_group, col_group):
    """Pairs whose detection lies in each row's gate box (|du|, |dv| <= radius), within groups.

    One sweep on u for all groups at once (each group shifted far along u so no box
    reaches into another): detections sorted by u, each row's u-interval found by binary
    search, then the v test on the few inside — O((R + C) log C + candidates), exact.
    """
    finite = np.isfinite(radius)
    e = np.zeros(0, dtype=np.int64)
    if np.count_nonzero(finite) == finite.size:  # the usual case: no gathers
        rows, pred, r = np.arange(radius.size), predicted_px, radius
    else:
        rows = finite.nonzero()[0]
        pred, r = predicted_px[rows], radius[rows]
    if rows.size == 0 or detections_px.shape[0] == 0:
        return e, e.copy()
    if row_group is None:  # one group (or the caller separated the groups along u already)
        det_u, centre = detections_px[:, 0], pred[:, 0]
    else:
        span = 4.0 * (np.abs(detections_px[:, 0]).max() + np.abs(pred[:, 0]).max() + r.max()) + 1.0
        det_u = detections_px[:, 0] + col_group * span
        centre = pred[:, 0] + row_group[rows] * span
    order = det_u.argsort(kind="stable")
    u_sorted = det_u[order]
    lo = u_sorted.searchsorted(centre - r, side="left")
    counts = u_sorted.searchsorted(centre + r, side="right") - lo
    total = int(counts.sum())
    if total == 0:
        return e, e.copy()
    row_of = np.arange(rows.size).repeat(counts)
    cand = order[(lo - (counts.cumsum() - counts)).repeat(counts) + np.arange(total)]
    ok = np.abs(detections_px[cand, 1] - pred[row_of, 1]) <= r[row_of]
    return rows[row_of[ok]], cand[ok]
