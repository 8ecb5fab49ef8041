"""Pairing-swap test for two-view tracks: is a track's stereo pair two drones crossed?

With two cameras, two drones near one epipolar plane give four epipolar-consistent
pairings of their four detections. When the new-track matcher picks the crossed pairing
``(a₁, b₂)`` the track it starts is a ghost (at a wrong range, typically half or twice the
true one) that holds one detection of each drone, every frame: the drones' other
detections ``a₂``, ``b₁`` are left over, and since each pairs with a detection the ghost
holds, no new track can take the true pairs ``(a₁, b₁)``, ``(a₂, b₂)``. Hovering drones keep
this up indefinitely, and two views of one frame cannot tell the pairings apart.

Their motion over several frames can: each drone moves off the shared epipolar plane on
its own, so the crossed pair's epipolar residual grows while the true pairs' stays at the
noise. Per frame and per two-view track, with squared epipolar distances normalised by
their std ``σ_d = √2 σ`` (the leftover matcher's convention) and the epipolar gate ``G``
(squared gate sigmas):

    c_held = d²(a₁, b₂) + min(d²(a₂, b₁), G)     (the leftovers unpaired pay the gate)
    c_swap = d²(a₁, b₁) + d²(a₂, b₂)              (a₂, b₁: the best admissible leftovers)

and ``ℓ = (c_held - c_swap) / 2`` is the log-likelihood ratio of the swapped over the held
pairing (Gaussian residuals). Evidence is accumulated by Page's CUSUM,
``S ← max(0, S + ℓ - k)``, with a reference drift ``k`` that keeps chance coincidences
(zero-mean ``ℓ``: clutter near an epipolar line, a drone near another's plane) from
adding up; a frame without an admissible swap lets ``S`` fall by ``k``. When ``S`` reaches
``h`` the track's detections are offered back to the new-track matcher, which re-pairs
them with the leftovers if that explains more (Hungarian over the pooled detections).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np

from geometry.epipolar import epipolar_distances

#: CUSUM reference drift per frame (log-likelihood units): above the ~0 mean of ``ℓ`` when
#: the held pairing is right, well below its mean (3-10) for a ghost.
SWAP_DRIFT = 1.0
#: CUSUM decision threshold (log-likelihood units): a ghost crosses it in a few frames; a
#: held pairing with ``ℓ`` at its noise (std ~2) practically never does.
SWAP_THRESHOLD = 15.0

Admissible = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (held rows (K,), free rows (K,)) -> (K,) bool


def swap_log_likelihood(
    F: np.ndarray,
    held_a: np.ndarray,
    held_b: np.ndarray,
    free_a: np.ndarray,
    free_b: np.ndarray,
    *,
    sigma_d_px: float,
    gate2: float,
    admissible_ab: Admissible,
    admissible_ba: Admissible,
) -> tuple[np.ndarray, np.ndarray]:
    """Per held pair, the log-likelihood ratio ``ℓ`` of swapping partners with leftovers.

    Parameters
    ----------
    F : (3, 3) fundamental matrix of views a, b (``x_b^T F x_a = 0``, ideal pixels).
    held_a, held_b : (N, 2) ideal pixels of the detections each track holds in a and b.
    free_a, free_b : (La, 2), (Lb, 2) ideal pixels of the leftover detections of a and b.
    sigma_d_px : std of the symmetric epipolar distance of a true pair (px).
    gate2 : epipolar gate on the normalised squared distance (the unpaired leftovers' cost).
    admissible_ab, admissible_ba : ``f(n (K,), k (K,)) -> (K,) bool``, whether the pair of
        held a ``n`` with free b ``k`` (resp. free a ``k`` with held b ``n``) may be one drone
        (positive depth, range, size); asked only about gated pairs.

    Returns
    -------
    (llr (N,), found (N,) bool) : ``ℓ`` where ``found`` (both swapped pairs inside the gate
    and admissible), 0 elsewhere.
    """
    N = held_a.shape[0]
    llr, found = np.zeros(N), np.zeros(N, bool)
    if N == 0 or free_a.shape[0] == 0 or free_b.shape[0] == 0:
        return llr, found
    s2 = sigma_d_px**2
    d_ab = epipolar_distances(F, held_a, free_b) ** 2 / s2  # (N, Lb): held a with a free b
    d_ba = epipolar_distances(F, free_a, held_b).T ** 2 / s2  # (N, La): a free a with held b
    # Only rows with gated partners on both sides can swap: the admissibility checks
    # (a triangulation each) are asked about those alone.
    both = cast(np.ndarray, (d_ab < gate2).any(axis=1) & (d_ba < gate2).any(axis=1))  # (N,): the stubs allow a scalar
    if not both.any():
        return llr, found
    j = _best_admissible(np.where(both[:, None], d_ab, np.inf), gate2, admissible_ab)
    i = _best_admissible(np.where(both[:, None], d_ba, np.inf), gate2, admissible_ba)
    found = (j >= 0) & (i >= 0)
    rows = np.flatnonzero(found)
    if rows.size == 0:
        return llr, found
    ii, jj = i[rows], j[rows]
    d_held = _epipolar_rowwise(F, held_a[rows], held_b[rows]) ** 2 / s2
    d_left = np.minimum(_epipolar_rowwise(F, free_a[ii], free_b[jj]) ** 2 / s2, gate2)
    c_held = d_held + d_left
    c_swap = d_ab[rows, jj] + d_ba[rows, ii]
    llr[rows] = 0.5 * (c_held - c_swap)
    return llr, found


def crossed_tracks_log_likelihood(
    F: np.ndarray,
    held_a: np.ndarray,
    held_b: np.ndarray,
    probe: np.ndarray,
    *,
    sigma_d_px: float,
    gate2: float,
    admissible: Admissible,
    size_cost: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    own_size_cost: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per held pair, ``ℓ`` of exchanging partners with another held pair (two ghosts).

    When the matcher crosses both pairings of two drones, each ghost track holds one
    detection of each: tracks ``(a₁, b₂)`` and ``(a₂, b₁)``. Then
    ``c_held = d²(a₁, b₂) + d²(a₂, b₁)``, ``c_swap = d²(a₁, b₁) + d²(a₂, b₂)`` and
    ``ℓ = (c_held - c_swap) / 2``; both tracks get it.

    Parameters
    ----------
    F, held_a, held_b, sigma_d_px, gate2 : as in :func:`swap_log_likelihood` (here ``held_*``
        are all the two-view tracks of the pair of views).
    probe : (P,) rows tested against every other row (the young tracks: a crossed pairing is
        made by the new-track matcher, so one of the two ghosts is young); cost P × N.
    admissible : ``f(n (K,), m (K,)) -> (K,) bool`` for the pair (held a of ``n``, held b of ``m``).
    size_cost : optional ``f(n (K,), m (K,)) -> (K,)``, the box-size cue's χ² cost of that
        pair (``LeftoverMatcher.pair_size_cost``). Two drones flying along their shared
        epipolar plane (fly-throughs at different ranges, with a horizontal baseline) give the
        epipolar residuals no evidence at all, but a crossed pairing of a near and a far drone
        pairs a big box with a small one, frame after frame: ``ℓ`` then also gets
        ``(size(n, n) + size(m, m) - size(n, m) - size(m, n)) / 2``.
    own_size_cost : ``f(n (K,)) -> (K,)``, ``size(n, n)`` of held pairs (at their tracks' own
        positions), needed with ``size_cost``; the exchanged pairs are costed only where the
        held pairs' costs could lift ``ℓ`` above the drift (the exchanged costs only lower it).

    Returns
    -------
    (llr (N,), partner (N,)) : the best ``ℓ`` over admissible exchanges with both exchanged
    pairs inside the gate and ``ℓ`` above the CUSUM drift (the others cannot add evidence),
    and the row it exchanges with (-1: none, ``ℓ`` = 0).
    """
    N = held_a.shape[0]
    llr, partner = np.zeros(N), np.full(N, -1, dtype=np.int64)
    if N < 2 or probe.size == 0:
        return llr, partner
    lines = _EpipolarLines(F, held_a, held_b, 1.0 / sigma_d_px)
    d_pm = np.square(lines.dense(probe))  # (P, N): probe's a with m's b
    p, m = np.nonzero(d_pm < gate2)
    n = probe[p]
    other = n != m
    p, m, n = p[other], m[other], n[other]
    if n.size == 0:
        return llr, partner
    # the other exchanged pair, m's a with the probe's b, only where the first one gates
    d_mp = np.square(lines.rowwise(m, n))
    both = d_mp < gate2
    p, m, n, d_mp = p[both], m[both], n[both], d_mp[both]
    if n.size == 0:
        return llr, partner
    d_own = np.square(lines.own())  # every held pair's own cost at once
    gain = 0.5 * (d_own[n] + d_own[m] - d_pm[p, m] - d_mp)
    if size_cost is not None:
        assert own_size_cost is not None, "own_size_cost is needed with size_cost"
        own = own_size_cost(np.concatenate([n, m]))  # only the gated pairs' rows
        gain = gain + 0.5 * (own[: n.size] + own[n.size :])  # the most the size cue can add
        maybe = gain > SWAP_DRIFT
        p, m, n, gain = p[maybe], m[maybe], n[maybe], gain[maybe]
        if n.size:  # one batched call for both exchanged pairs, (n, m) and (m, n)
            x_nm, x_mn = np.split(size_cost(np.concatenate([n, m]), np.concatenate([m, n])), 2)
            gain = gain - 0.5 * (x_nm + x_mn)
    # An exchange that cannot raise the CUSUM (gain <= its drift) is no evidence of a
    # crossing: skip its admissibility checks (a triangulation each; in a dense swarm most
    # gated pairs are such), and check the second pairing only where the first passed.
    up = gain > SWAP_DRIFT
    p, m, n, gain = p[up], m[up], n[up], gain[up]
    if n.size == 0:
        return llr, partner
    ok = admissible(n, m)
    p, m, n, gain = p[ok], m[ok], n[ok], gain[ok]
    if n.size == 0:
        return llr, partner
    ok = admissible(m, n)
    p, m, n, gain = p[ok], m[ok], n[ok], gain[ok]
    if n.size == 0:
        return llr, partner
    # Each track keeps its best exchange, whichever side of the probe it was on.
    rows, cols, g = np.concatenate([n, m]), np.concatenate([m, n]), np.concatenate([gain, gain])
    order = np.lexsort((-g, rows))
    rows, cols, g = rows[order], cols[order], g[order]
    first = np.ones(rows.size, bool)
    first[1:] = rows[1:] != rows[:-1]
    llr[rows[first]], partner[rows[first]] = g[first], cols[first]
    return llr, partner


def cusum(score: np.ndarray, llr: np.ndarray, found: np.ndarray) -> np.ndarray:
    """Page's CUSUM step: ``max(0, S + ℓ - k)`` where a swap was found, ``max(0, S - k)`` elsewhere."""
    return np.maximum(0.0, score + np.where(found, llr, 0.0) - SWAP_DRIFT)


class _EpipolarLines:
    """Epipolar lines (and their inverse norms) of two point sets ``pa (N, 2)`` in view a
    and ``pb (M, 2)`` in view b, computed once for many distance queries. Distances are the
    symmetric ones of ``geometry.epipolar.epipolar_distances`` times ``scale``."""

    def __init__(self, F: np.ndarray, pa: np.ndarray, pb: np.ndarray, scale: float = 1.0) -> None:
        self.pb = pb
        self.l_b = pa @ F[:, :2].T + F[:, 2]  # (N, 3) lines in b of the points of a
        l_a = pb @ F[:2, :] + F[2, :]  # (M, 3) lines in a of the points of b
        self.inv_b = (0.5 * scale) / np.maximum(np.hypot(self.l_b[:, 0], self.l_b[:, 1]), 1e-12)
        self.inv_a = (0.5 * scale) / np.maximum(np.hypot(l_a[:, 0], l_a[:, 1]), 1e-12)

    def dense(self, n: np.ndarray) -> np.ndarray:
        """(K, M) distances of ``pa[n]`` to every point of b."""
        l_b = self.l_b[n]
        return np.abs(l_b[:, :2] @ self.pb.T + l_b[:, 2:3]) * (self.inv_b[n][:, None] + self.inv_a)

    def rowwise(self, n: np.ndarray, m: np.ndarray) -> np.ndarray:
        """(K,) distances of the pairs ``(pa[n[k]], pb[m[k]])``."""
        l_b, pb = self.l_b[n], self.pb[m]
        return np.abs(l_b[:, 0] * pb[:, 0] + l_b[:, 1] * pb[:, 1] + l_b[:, 2]) * (self.inv_b[n] + self.inv_a[m])

    def own(self) -> np.ndarray:
        """(N,) distances of the pairs ``(pa[k], pb[k])`` (N == M)."""
        l_b, pb = self.l_b, self.pb
        return np.abs(l_b[:, 0] * pb[:, 0] + l_b[:, 1] * pb[:, 1] + l_b[:, 2]) * (self.inv_b + self.inv_a)


def _epipolar_rowwise(F: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """(K,) symmetric epipolar distance (px) of the pairs ``(pa[k], pb[k])``: the diagonal of
    ``geometry.epipolar.epipolar_distances`` without its (K, K) matrix."""
    l_b = pa @ F[:, :2].T + F[:, 2]  # lines in b of the points of a
    l_a = pb @ F[:2, :] + F[2, :]  # lines in a of the points of b
    algebraic = np.abs(np.einsum("ki,ki->k", l_b[:, :2], pb) + l_b[:, 2])
    return (
        0.5
        * algebraic
        * (
            1.0 / np.maximum(np.hypot(l_b[:, 0], l_b[:, 1]), 1e-12)
            + 1.0 / np.maximum(np.hypot(l_a[:, 0], l_a[:, 1]), 1e-12)
        )
    )


def _best_admissible(
    d2: np.ndarray, gate2: float, admissible: Callable[[np.ndarray, np.ndarray], np.ndarray]
) -> np.ndarray:
    """(N,) column of the smallest gated, admissible entry of each row of ``d2`` (-1: none)."""
    n, k = np.nonzero(d2 < gate2)
    out = np.full(d2.shape[0], -1, dtype=np.int64)
    if n.size == 0:
        return out
    ok = admissible(n, k)
    n, k = n[ok], k[ok]
    order = np.lexsort((d2[n, k], n))  # by row, then distance: the first of each row is its best
    n, k = n[order], k[order]
    first = np.ones(n.size, bool)
    first[1:] = n[1:] != n[:-1]
    out[n[first]] = k[first]
    return out
