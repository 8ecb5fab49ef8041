"""Deferred initiation: ambiguous stereo pairs are followed for a few frames before any
becomes a track.

In a dense swarm seen by two cameras, a detection often has several partners on its
epipolar line in the other image, and a same-frame pairing makes ghosts (at 1000 drones,
about a third of the pairs). A ghost pairs two drones' detections; as the drones move, its
two rays stop meeting (their images leave each other's epipolar line) or its implied 3-D
motion is not one a drone flies. So every admissible pair of an ambiguous detection becomes
a *hypothesis*: a small constant-velocity filter that, frame by frame, takes the nearest
gated free detection in each of its two views and is updated with both. A hypothesis
whose normalised innovations add up beyond their χ² bound, or that misses a view twice,
is dropped. After ``_RIPE_UPDATES`` stereo updates the best hypotheses of each detection
(lowest mean NIS per degree of freedom) become tentative tracks with their filtered state
and the hits they earned, and every hypothesis sharing a detection with them goes.

Only frames where exactly two synchronised cameras delivered defer: with a third view the
matcher's multi-view consistency already rejects ghosts, and unambiguous pairs (one
partner each way) start tracks at once, as before. Units: m, m/s, px, s.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from tracker import kalman
from tracker.association import gate_pairs_mahalanobis
from tracker.chi_square import chi2_quantiles
from tracker.context import Role, TrackerContext
from tracker.measurement import MIN_DEPTH_M, gating_inverse_2x2, stacked_projection
from tracker.motion import cv_process_noise, cv_transition
from tracker.state import TrackerState

_RIPE_UPDATES = 2  # stereo updates after its birth before a hypothesis may become a track
_LEADER_UPDATES = 4  # ... after which the best of each still-ambiguous detection is taken
_MAX_MISSES = 1  # frames a hypothesis may miss a view (a detector's miss) before it is dropped
_CONSISTENCY_PROB = 0.999  # χ² bound on a hypothesis's summed NIS
_PRUNE_LLR = 4.6  # log-likelihood ratio (100:1) at which a rival explanation of a detection wins
_MAX_HYPOTHESES = 20000  # a bound on the pool (an ambiguous detection's pairs beyond it wait)


class PairHypotheses(Role):
    """The pool of deferred stereo-pair hypotheses (rows), each on one camera pair."""

    def __init__(self, ctx: TrackerContext, state: TrackerState, camera_noise) -> None:
        super().__init__(ctx, state)
        self._camnoise = camera_noise
        self._pair_F = ctx.pair_F
        self._accel_mps2 = ctx.unseen_accel_mps2  # an unknown drone may manoeuvre at this level
        self._clear()
        self._t: float | None = None

    def _clear(self) -> None:
        self.x = np.zeros((0, 6))
        self.P = np.zeros((0, 6, 6))
        self.views = np.zeros((0, 2), np.int64)  # (a, b) camera indices
        self.current = np.zeros((0, 2), np.int64)  # this frame's pooled detection index in a, b (-1: none)
        self.updates = np.zeros(0, np.int64)
        self.misses = np.zeros(0, np.int64)
        self.nis = np.zeros(0)
        self.dof = np.zeros(0)
        self.born_s = np.zeros(0)

    def __len__(self) -> int:
        return self.x.shape[0]

    @staticmethod
    def active(n_delivered: int, synchronised: bool) -> bool:
        """Whether this frame defers ambiguous pairs."""
        return n_delivered == 2 and synchronised

    def advance(
        self, t: float, pooled_px: list[np.ndarray | None], pooled_sizes: list[np.ndarray | None] | None = None
    ) -> None:
        """Predict every hypothesis to ``t`` and update it with the nearest gated pooled
        detection (ideal px, per view) in each of its views; drop the inconsistent ones. With
        box sizes (px, ``sqrt(w h)``, 0 unknown) each update also adds the stereo size cue's
        cost: boxes of two drones at different ranges disagree with any one point's depths."""
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        H = len(self)
        if H == 0:
            return
        if dt > 0:
            self.x, self.P = kalman.predict(self.x, self.P, cv_transition(dt), cv_process_noise(dt, self._accel_mps2))
        self.current = np.full((H, 2), -1, np.int64)
        for k in range(2):
            self._gate_view(k, pooled_px)
        both = cast(np.ndarray, (self.current >= 0).all(axis=1))  # (H,): numpy's stubs allow a scalar
        self.misses = self.misses + (~both)
        for a, b in distinct_pairs(self.views[both]):  # rows of different pairs are disjoint
            rows = np.flatnonzero(both & (self.views[:, 0] == a) & (self.views[:, 1] == b))
            px_a, px_b = pooled_px[a], pooled_px[b]
            assert px_a is not None and px_b is not None  # both views gated a detection (_gate_view)
            z = np.concatenate([px_a[self.current[rows, 0]], px_b[self.current[rows, 1]]], axis=1)
            s2 = self._camnoise.sigma2
            R = np.diag([s2[a], s2[a], s2[b], s2[b]])
            measure = stacked_projection([self._cameras[a], self._cameras[b]])
            x, P, nis = kalman.iterated_update(
                self.x[rows], self.P[rows], z, measure, R, iterations=self.config.iekf_iterations
            )
            self.x[rows], self.P[rows] = x, P
            self.nis[rows] += nis
            self.dof[rows] += 4.0
            size_a, size_b = (None, None) if pooled_sizes is None else (pooled_sizes[a], pooled_sizes[b])
            if size_a is not None and size_b is not None:
                sa, sb = size_a[self.current[rows, 0]], size_b[self.current[rows, 1]]
                sized = (sa > 0) & (sb > 0)
                if sized.any():
                    cost = self._matcher.size_cost_at(x[sized, :3], a, b, sa[sized], sb[sized])
                    self.nis[rows[sized]] += cost
                    self.dof[rows[sized]] += 1.0
            self.updates[rows] += 1
        # dof takes a few values (whole updates, size cues): the quantile once per value
        bound = chi2_quantiles(_CONSISTENCY_PROB, np.maximum(self.dof, 1.0))
        speed2 = np.square(self.x[:, 3:]).sum(axis=1)
        keep = (self.misses <= _MAX_MISSES) & (self.nis <= bound) & (speed2 <= self.config.max_speed_mps**2)
        keep &= ~self._outscored(both)
        if not keep.all():
            self._select(keep)

    def _outscored(self, both: np.ndarray) -> np.ndarray:
        """(H,) hypotheses that share a detection with a far better one: a log-likelihood
        ratio, half the difference of their NIS excesses (summed NIS minus its degrees of
        freedom), beyond ``_PRUNE_LLR``. Two explanations of one detection cannot both be
        right, and the data have chosen."""
        excess = self.nis - self.dof
        keys = np.concatenate([self._keys(0)[both], self._keys(1)[both]])
        if keys.size == 0:
            return np.zeros(len(self), bool)
        uniq, inverse = np.unique(keys, return_inverse=True)
        best = np.full(uniq.size, np.inf)
        np.minimum.at(best, inverse, np.concatenate([excess[both], excess[both]]))
        n = int(both.sum())
        worst_gap = np.maximum(excess[both] - best[inverse[:n]], excess[both] - best[inverse[n:]])
        out = np.zeros(len(self), bool)
        out[np.flatnonzero(both)] = 0.5 * worst_gap > _PRUNE_LLR
        return out

    def _keys(self, k: int) -> np.ndarray:
        """(H,) one integer per (camera, pooled detection) of each hypothesis's ``k``-th view."""
        return self.views[:, k] * (1 << 32) + self.current[:, k]

    def _gate_view(self, k: int, pooled_px: list[np.ndarray | None]) -> None:
        """Each hypothesis's nearest gated detection in its ``k``-th view (into ``current``)."""
        for v in np.unique(self.views[:, k]).tolist():
            dets = pooled_px[v]
            if dets is None or len(dets) == 0:
                continue
            rows = np.flatnonzero(self.views[:, k] == v)
            uv, J, depth = self._projector.project([v], self.x[rows, :3])
            uv, J, depth = uv[0], J[0], depth[0]
            S = J @ self.P[rows, :3, :3] @ J.swapaxes(1, 2) + np.eye(2) * self._camnoise.sigma2[v]
            S_inv, _, extent = gating_inverse_2x2(S)
            radius = np.where(depth > MIN_DEPTH_M, np.sqrt(self._gate2 * extent), np.nan)
            ri, di, d2 = gate_pairs_mahalanobis(uv, S_inv, radius, dets, gate_chi2=self._gate2)
            if ri.size == 0:
                continue
            order = np.lexsort((d2, ri))
            ri, di = ri[order], di[order]
            first = np.ones(ri.size, bool)
            first[1:] = ri[1:] != ri[:-1]
            self.current[rows[ri[first]], k] = di[first]

    def add(
        self, t: float, a: int, b: int, X: np.ndarray, cov: np.ndarray, ia: np.ndarray, ib: np.ndarray, cost: np.ndarray
    ) -> None:
        """New hypotheses from pairs (pooled indices ``ia`` of view a, ``ib`` of view b) at
        triangulated points ``X`` (m) with covariances ``cov`` (m²); ``cost`` (the pair's
        epipolar and size cost, ~χ²) starts their NIS sum."""
        room = max(0, _MAX_HYPOTHESES - len(self))
        n = min(X.shape[0], room)
        if n == 0:
            return
        x = np.zeros((n, 6))
        x[:, :3] = X[:n]
        P = np.zeros((n, 6, 6))
        P[:, :3, :3] = cov[:n]
        P[:, 3:, 3:] = np.eye(3) * self.config.init_speed_std_mps**2
        self.x = np.concatenate([self.x, x])
        self.P = np.concatenate([self.P, P])
        self.views = np.concatenate([self.views, np.tile([a, b], (n, 1))])
        self.current = np.concatenate([self.current, np.stack([ia[:n], ib[:n]], axis=1)])
        self.updates = np.concatenate([self.updates, np.zeros(n, np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(n, np.int64)])
        self.nis = np.concatenate([self.nis, cost[:n]])
        self.dof = np.concatenate([self.dof, np.ones(n)])
        self.born_s = np.concatenate([self.born_s, np.full(n, t)])
        self._t = t

    def held(self, n_pooled: list[int]) -> list[np.ndarray]:
        """Per view: which pooled detections a live hypothesis took this frame."""
        out = [np.zeros(n, bool) for n in n_pooled]
        for k in range(2):
            got = self.current[:, k] >= 0
            for v in np.unique(self.views[got, k]).tolist():
                out[v][self.current[got & (self.views[:, k] == v), k]] = True
        return out

    def ripe(self) -> dict[str, np.ndarray]:
        """Rows to start tracks from now, one per detection, and remove them and every
        hypothesis sharing a detection with them from the pool; returns those rows' data
        (x, P, views, current, updates, born_s) as a dict."""
        H = len(self)
        empty = {
            "x": np.zeros((0, 6)),
            "P": np.zeros((0, 6, 6)),
            "views": np.zeros((0, 2), np.int64),
            "current": np.zeros((0, 2), np.int64),
            "updates": np.zeros(0, np.int64),
            "born_s": np.zeros(0),
        }
        if H == 0:
            return empty
        both = cast(np.ndarray, (self.current >= 0).all(axis=1))  # (H,): numpy's stubs allow a scalar
        ready = both & (self.updates >= _RIPE_UPDATES)
        if not ready.any():
            return empty
        score = self.nis / np.maximum(self.dof, 1.0)
        # a detection's best hypothesis among all live ones that hold it this frame
        key_a, key_b = self._keys(0), self._keys(1)
        # how many live hypotheses hold each detection this frame
        keys = np.concatenate([key_a[both], key_b[both]])
        uniq, counts = np.unique(keys, return_counts=True)
        holders_a, holders_b = _counts_of(key_a, uniq, counts), _counts_of(key_b, uniq, counts)
        best: dict[int, int] = {}
        for r in np.argsort(score, kind="stable").tolist():
            if both[r]:
                best.setdefault(int(key_a[r]), r)
                best.setdefault(int(key_b[r]), r)
        chosen: list[int] = []
        taken: set[int] = set()
        for r in np.argsort(score, kind="stable").tolist():
            if not ready[r]:
                continue
            ka, kb = int(key_a[r]), int(key_b[r])
            if ka in taken or kb in taken:
                continue
            alone = holders_a[r] == 1 and holders_b[r] == 1
            leader = best.get(ka) == r and best.get(kb) == r
            if not alone and not (leader and self.updates[r] >= _LEADER_UPDATES):
                continue  # another explanation of one of its detections is still being followed
            chosen.append(r)
            taken.add(ka)
            taken.add(kb)
        if not chosen:
            return empty
        rows = np.asarray(chosen)
        out = {
            "x": self.x[rows],
            "P": self.P[rows],
            "views": self.views[rows],
            "current": self.current[rows],
            "updates": self.updates[rows],
            "born_s": self.born_s[rows],
        }
        drop = np.zeros(H, bool)
        drop[rows] = True
        spent = np.fromiter(taken, np.int64, len(taken))
        for k, keys in ((0, key_a), (1, key_b)):
            drop |= (self.current[:, k] >= 0) & np.isin(keys, spent)
        self._select(~drop)
        return out

    def _select(self, keep: np.ndarray) -> None:
        for name in ("x", "P", "views", "current", "updates", "misses", "nis", "dof", "born_s"):
            setattr(self, name, getattr(self, name)[keep])


def _counts_of(keys: np.ndarray, uniq: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``counts`` of each of ``keys`` in the sorted ``uniq`` (0 where absent)."""
    if uniq.size == 0:
        return np.zeros(keys.size, np.int64)
    at = np.minimum(np.searchsorted(uniq, keys), uniq.size - 1)
    return np.where(uniq[at] == keys, counts[at], 0)


def distinct_pairs(views: np.ndarray) -> list[tuple[int, int]]:
    """The distinct rows ``(a, b)`` of a (K, 2) array of camera indices, in ascending order."""
    if views.shape[0] == 0:
        return []
    keys = np.unique(views[:, 0] * (1 << 32) + views[:, 1])
    return [(int(k >> 32), int(k & 0xFFFFFFFF)) for k in keys.tolist()]
