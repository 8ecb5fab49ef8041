"""Cross-view matching of the detections no track claimed: new-track candidates.

Tracks do most of the cross-view association (their predictions projected into every
view pick their detections). What is left over may be a drone not yet tracked: the
leftovers of each camera pair are matched by Hungarian assignment on the symmetric
epipolar distance, pairs are triangulated (DLT + Gauss–Newton, Hartley–Zisserman §12),
checked for positive depth and admissible range, and completed with any further
camera whose leftover detection reprojects close to the point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from geometry.camera import Camera
from geometry.epipolar import epipolar_distances, fundamental_matrix
from geometry.triangulation import triangulate, triangulation_covariance
from tracker.association import assign


@dataclass(frozen=True)
class StereoCandidates:
    """Triangulated new-track candidates.

    positions_world : (K, 3) m; covariances : (K, 3, 3) m²;
    det_index : (K, V) index of the detection used in each view, -1 where none.
    """

    positions_world: np.ndarray
    covariances: np.ndarray
    det_index: np.ndarray


class LeftoverMatcher:
    """Matches leftover detections across the views of a fixed rig (precomputed F per pair)."""

    def __init__(
        self,
        cameras: Sequence[Camera],
        *,
        pixel_sigma_px: float,
        gate_sigmas: float,
        min_range_m: float,
        max_range_m: float,
        size_ratio_sigma: float = 0.0,
        size_range_m: tuple[float, float] = (0.0, float("inf")),
    ) -> None:
        self._cameras = tuple(cameras)
        self._projections = np.stack([c.projection for c in cameras])
        self.pairs = [
            (a, b, fundamental_matrix(cameras[a], cameras[b])) for a, b in combinations(range(len(cameras)), 2)
        ]
        self._size_sigma = size_ratio_sigma
        # the plausibility test's box-noise allowance: fixed, not the online estimate (below)
        self._size_prior_sigma = float(size_ratio_sigma)
        self._size_quant_px2 = 1.0  # variance of a box side's absolute error (px²): a pixel
        # each camera's focal length for box sides sqrt(w h), px: sqrt(fx fy)
        self._box_focal_px = np.array([math.sqrt(float(c.K[0, 0] * c.K[1, 1])) for c in cameras])
        self._size_range_m = (float(size_range_m[0]), float(size_range_m[1]))
        self._epi_gate_sigmas = gate_sigmas
        self.epipolar_gate2 = gate_sigmas**2  # gate on (distance / epipolar_sigma_px)²
        self.set_pixel_sigma(pixel_sigma_px)
        # Third views are gated on the Mahalanobis distance of the reprojection (2 dof).
        self._reproj_gate2 = gate_sigmas**2
        self._range = (min_range_m, max_range_m)
        self._center = np.mean([c.center_world for c in cameras], axis=0)
        self.centre = self._center  # (3,) rig centre (mean camera centre), m
        # (a, b) -> (pixels a, pixels b, their epipolar distances): ``may_match`` and ``match``
        # of one frame's leftovers compute the same matrices; kept until ``match`` ends
        self._epi_cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def set_size_sigma(self, size_ratio_sigma: float, quantisation_px2: float = 1.0) -> None:
        """Use ``size_ratio_sigma`` (relative std of box sizes) and ``quantisation_px2`` (the
        variance of a box side's absolute error, px²) for the size cue from now on."""
        self._size_sigma = float(size_ratio_sigma)
        self._size_quant_px2 = float(quantisation_px2)

    @property
    def size_sigma(self) -> float:
        """The relative std of box sizes the size cue uses now."""
        return self._size_sigma

    def set_pixel_sigma(self, pixel_sigma_px: float) -> None:
        """Use ``pixel_sigma_px`` (px per axis, the largest of the cameras' when they differ) for the
        epipolar gates and the triangulation covariances from now on."""
        self._sigma = float(pixel_sigma_px)
        self.epipolar_sigma_px = self._sigma * np.sqrt(2.0)  # std of a true pair's symmetric epipolar distance
        self._epi_gate_px = self._epi_gate_sigmas * self.epipolar_sigma_px
        self.epipolar_gate_px = self._epi_gate_px  # a true pair's symmetric epipolar distance is below this (px)

    def match(
        self, ideal_px: Sequence[np.ndarray | None], sizes_px: Sequence[np.ndarray | None] | None = None
    ) -> StereoCandidates:
        """Candidates from per-view leftovers ``ideal_px[v]`` ((n_v, 2) ideal pixels or None).

        ``sizes_px[v]`` ((n_v,) box size, e.g. sqrt(w·h), 0 when unknown) adds the size
        cue: one drone seen from two cameras has boxes whose size ratio is the inverse of
        its depth ratio, which tells apart drones at different ranges on one epipolar line.
        """
        try:
            return self._match(ideal_px, sizes_px)
        finally:
            self._epi_cache.clear()  # (the frame's distance matrices: released)

    def _match(
        self, ideal_px: Sequence[np.ndarray | None], sizes_px: Sequence[np.ndarray | None] | None
    ) -> StereoCandidates:
        sizes_px = sizes_px if sizes_px is not None else [None] * len(ideal_px)
        V = len(self._cameras)
        used = [np.zeros(0 if p is None else len(p), dtype=bool) for p in ideal_px]
        rows: list[np.ndarray] = []
        for a, b, F in self._pairs_by_ambiguity(ideal_px):
            ia, ib = (~used[a]).nonzero()[0], (~used[b]).nonzero()[0]
            if ia.size == 0 or ib.size == 0:
                continue
            others = [(v, p[~used[v]]) for v in range(V) if v not in (a, b) and (p := ideal_px[v]) is not None]
            idx = self._match_pair(
                a,
                b,
                F,
                ideal_px[a] if ia.size == len(ideal_px[a]) else ideal_px[a][ia],  # (all: the cached distances)
                ideal_px[b] if ib.size == len(ideal_px[b]) else ideal_px[b][ib],
                None if sizes_px[a] is None else sizes_px[a][ia],
                None if sizes_px[b] is None else sizes_px[b][ib],
                others,
            )
            if idx.shape[0] == 0:
                continue
            det = np.full((idx.shape[0], V), -1, dtype=np.int64)
            det[:, a], det[:, b] = ia[idx[:, 0]], ib[idx[:, 1]]
            self._attach_other_views(det, (a, b), ideal_px, used)
            det = det[self._seen_where_expected(det, ideal_px)]
            for v in range(V):
                hit = det[:, v] >= 0
                used[v][det[hit, v]] = True
            rows.append(det)
        if not rows:
            return StereoCandidates(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, V), dtype=np.int64))
        det = np.concatenate(rows)
        pixels, valid = self._gather(det, ideal_px)
        X = triangulate(self._projections, pixels, valid=valid, refine_iters=3)
        cov = triangulation_covariance(self._projections, X, pixel_sigma_px=self._sigma, valid=valid)
        ok = np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))
        return StereoCandidates(X[ok], cov[ok], det[ok])

    def _epipolar(self, a: int, b: int, F: np.ndarray, pa: np.ndarray, pb: np.ndarray, keep: bool) -> np.ndarray:
        """``epipolar_distances(F, pa, pb)`` of views a, b, reused while called on the same
        arrays; ``keep``: store it for the next call (``may_match``, then ``match``)."""
        hit = self._epi_cache.get((a, b))
        if hit is not None and hit[0] is pa and hit[1] is pb:
            return hit[2]
        dist = epipolar_distances(F, pa, pb)
        if keep:
            self._epi_cache[(a, b)] = (pa, pb, dist)
        return dist

    def may_match(self, ideal_px: Sequence[np.ndarray | None]) -> bool:
        """False when :meth:`match` would find nothing: no camera pair has two leftovers
        within the epipolar gate of each other (checked without triangulating)."""
        for a, b, F in self.pairs:
            pa, pb = ideal_px[a], ideal_px[b]
            if pa is None or pb is None or len(pa) == 0 or len(pb) == 0:
                continue
            if (self._epipolar(a, b, F, pa, pb, True) < self._epi_gate_px).any():
                return True
        self._epi_cache.clear()
        return False

    def _pairs_by_ambiguity(self, ideal_px) -> list:
        """Camera pairs with detections on both sides, least ambiguous first.

        Ambiguity is the mean number of epipolar-gated partners per detection: a pair whose
        baseline lines up with a formation's rows sees whole rows on one epipolar line, while
        a pair with a skew baseline sees one or two candidates; matching the clear pair first
        leaves the ambiguous one only what is left.
        """
        pairs = [
            (a, b, F)
            for a, b, F in self.pairs
            if ideal_px[a] is not None and ideal_px[b] is not None and len(ideal_px[a]) and len(ideal_px[b])
        ]
        if len(pairs) < 2:
            return pairs
        ambiguity = []
        for a, b, F in pairs:
            n_gated = np.count_nonzero(self._epipolar(a, b, F, ideal_px[a], ideal_px[b], True) < self._epi_gate_px)
            ambiguity.append(n_gated / max(1, min(len(ideal_px[a]), len(ideal_px[b]))))
        return [pairs[i] for i in np.argsort(ambiguity, kind="stable")]

    def _match_pair(
        self, a: int, b: int, F: np.ndarray, pa: np.ndarray, pb: np.ndarray, sa=None, sb=None, others=None
    ) -> np.ndarray:
        """(K, 2) local indices of matched (a, b) leftovers."""
        ma, mb, _ = self._pair_candidates(a, b, F, pa, pb, sa, sb, others)
        return np.stack([ma, mb], axis=1)

    def pair_up(
        self,
        a: int,
        b: int,
        F: np.ndarray,
        pa: np.ndarray,
        pb: np.ndarray,
        sa: np.ndarray | None = None,
        sb: np.ndarray | None = None,
    ):
        """Match ideal pixels ``pa`` of view a to ``pb`` of view b one-to-one; with box sizes
        ``sa``, ``sb`` (px, 0 = unknown) the size cue gates and costs the pairs too.

        Returns (ia, ib, positions (K, 3), covariances (K, 3, 3)) of the admissible matches.
        """
        ma, mb, X = self._pair_candidates(a, b, F, pa, pb, sa, sb)
        if ma.size == 0:
            return ma, mb, np.zeros((0, 3)), np.zeros((0, 3, 3))
        X, cov = self.triangulate_pairs(a, b, pa[ma], pb[mb])
        ok = np.all(np.isfinite(cov), axis=(1, 2))
        return ma[ok], mb[ok], X[ok], cov[ok]

    def triangulate_pairs(self, a: int, b: int, pa: np.ndarray, pb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Refined points (K, 3) (m) of pairs ``(pa[k], pb[k])`` of ideal pixels of views a, b,
        and their covariances (K, 3, 3) (m²) at the current pixel noise."""
        X = triangulate(self._projections[[a, b]], np.stack([pa, pb], axis=1), refine_iters=3)
        return X, triangulation_covariance(self._projections[[a, b]], X, pixel_sigma_px=self._sigma)

    def admissible_pairs(
        self, a: int, b: int, pa: np.ndarray, pb: np.ndarray, sa: np.ndarray | None = None, sb: np.ndarray | None = None
    ) -> np.ndarray:
        """(K,) whether each pair ``(pa[k], pb[k])`` (ideal px of views a, b) may be one drone:
        its DLT point lies in front of both cameras, inside the admissible range and, with box
        sizes ``sa``, ``sb`` ((K,) px, 0 = unknown), implies a plausible object size."""
        if pa.shape[0] == 0:
            return np.zeros(0, bool)
        X = triangulate(self._projections[[a, b]], np.stack([pa, pb], axis=1), refine_iters=0)
        ok = self._admissible(X, (a, b))
        if sa is not None and sb is not None:
            ok &= self._plausible_size(X, a, b, sa, sb)
        return ok

    def pair_size_cost(
        self, a: int, b: int, pa: np.ndarray, pb: np.ndarray, sa: np.ndarray, sb: np.ndarray
    ) -> np.ndarray:
        """(K,) the size cue's cost (normalised squared log-ratio mismatch, ~χ²(1) for one drone)
        of the pairs ``(pa[k], pb[k])`` (ideal px of views a, b) with box sizes ``sa``, ``sb``
        ((K,) px, 0 = unknown), at their DLT points."""
        if pa.shape[0] == 0:
            return np.zeros(0)
        X = triangulate(self._projections[[a, b]], np.stack([pa, pb], axis=1), refine_iters=0)
        return self._size_cost(X, a, b, sa, sb)

    def size_cost_at(self, X: np.ndarray, a: int, b: int, sa: np.ndarray, sb: np.ndarray) -> np.ndarray:
        """(K,) the size cue's cost of boxes ``sa``, ``sb`` (px) seen in views a, b of points ``X`` (K, 3)."""
        return self._size_cost(X, a, b, sa, sb)

    def candidate_pairs(self, a: int, b: int, F: np.ndarray, pa: np.ndarray, pb: np.ndarray, sa=None, sb=None):
        """Every admissible pair of ideal pixels ``pa`` (view a) and ``pb`` (view b), before any
        one-to-one choice: (ia, ib, DLT points (K, 3), costs (K,)), the cost being the squared
        epipolar distance in pixel sigmas plus, with box sizes ``sa``, ``sb`` (px), the size
        cue's. A detection with several partners here is ambiguous."""
        dist = self._epipolar(a, b, F, pa, pb, False)
        ra, rb = np.nonzero(dist < self._epi_gate_px)
        if ra.size == 0:
            e = np.zeros(0, dtype=np.int64)
            return e, e.copy(), np.zeros((0, 3)), np.zeros(0)
        pixels = np.stack([pa[ra], pb[rb]], axis=1)
        X = triangulate(self._projections[[a, b]], pixels, refine_iters=0)  # DLT: enough to gate
        ok = self._admissible(X, (a, b))
        ra, rb, X = ra[ok], rb[ok], X[ok]
        cost = (dist[ra, rb] / self._sigma) ** 2
        if sa is not None and sb is not None:
            plausible = self._plausible_size(X, a, b, sa[ra], sb[rb])
            ra, rb, X, cost = ra[plausible], rb[plausible], X[plausible], cost[plausible]
        if sa is not None and sb is not None and self._size_sigma > 0:
            size_cost = self._size_cost(X, a, b, sa[ra], sb[rb])
            keep = size_cost < self._epi_gate_sigmas**2
            ra, rb, X, cost = ra[keep], rb[keep], X[keep], cost[keep] + size_cost[keep]
        return ra, rb, X, cost

    def _pair_candidates(self, a, b, F, pa, pb, sa=None, sb=None, others=None):
        ra, rb, X, cost = self.candidate_pairs(a, b, F, pa, pb, sa, sb)
        if ra.size == 0:
            return ra, rb, X
        shape = (pa.shape[0], pb.shape[0])
        if others:
            cost = cost + self._other_view_cost(X, (a, b), others)
        ma, mb = assign(ra, rb, cost, miss_cost=2.0 * (self._epi_gate_px / self._sigma) ** 2, shape=shape)
        # the chosen pairs' points, looked up by (ra, rb) position: the candidates come in
        # row-major order (``np.nonzero``, then filtered), so their flat keys are sorted
        keys = ra * shape[1] + rb
        sel = keys.searchsorted(ma * shape[1] + mb)
        return ma, mb, X[sel] if sel.size else np.zeros((0, 3))

    def _other_view_cost(self, X: np.ndarray, pair: tuple[int, int], others) -> np.ndarray:
        """Support of each pair's point from the other views: squared Mahalanobis distance of
        its reprojection to the nearest free detection, capped at the gate (a point that
        projects into a view with no detection near it pays the full gate). With three or
        more cameras this is what separates true pairs from pairings of two drones that
        share an epipolar line (formation rows), which two views alone cannot tell apart.
        """
        from scipy.spatial import cKDTree

        out = np.zeros(X.shape[0])
        if X.shape[0] == 0:
            return out
        cov = triangulation_covariance(self._projections[list(pair)], X, pixel_sigma_px=self._sigma)
        for v, free_px in others:
            cam = self._cameras[v]
            with np.errstate(divide="ignore", invalid="ignore"):
                uv, J, depth = cam.project_ideal_jacobian(X)
                S = J @ cov @ np.swapaxes(J, 1, 2) + np.eye(2) * self._sigma**2
            inside = (
                (depth > 0)
                & np.all(np.isfinite(S), axis=(1, 2))
                & (uv[:, 0] >= 0)
                & (uv[:, 0] <= cam.width)
                & (uv[:, 1] >= 0)
                & (uv[:, 1] <= cam.height)
            )
            best = np.full(X.shape[0], self._reproj_gate2)
            rows = np.flatnonzero(inside)
            if rows.size and free_px.shape[0]:
                lam = _largest_eigenvalue_bound(S[rows])
                hits = cKDTree(free_px).query_ball_point(uv[rows], np.sqrt(self._reproj_gate2 * lam))
                counts = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(hits))
                if counts.sum():
                    k = np.repeat(np.arange(rows.size), counts)
                    j = np.fromiter((i for h in hits for i in h), dtype=np.int64, count=int(counts.sum()))
                    nu = free_px[j] - uv[rows[k]]
                    d2 = np.einsum("ki,kij,kj->k", nu, np.linalg.inv(S[rows[k]]), nu)
                    np.minimum.at(best, rows[k], np.minimum(d2, self._reproj_gate2))
            # Outside the view: maybe a drone at its edge, maybe a ghost at a wrong depth; a
            # mild penalty lets pairs that the view confirms win the tie.
            out += np.where(inside, best, 0.5 * self._reproj_gate2)
        return out

    def _seen_where_expected(self, det: np.ndarray, ideal_px) -> np.ndarray:
        """(K,) keep candidates that every delivered view they project into also detected.

        Only applies with three or more delivered views; a two-view candidate that a third
        camera should have seen but did not is more likely a wrong pairing than a miss.
        """
        delivered = [v for v in range(len(self._cameras)) if ideal_px[v] is not None]
        if len(delivered) < 3 or det.shape[0] == 0:
            return np.ones(det.shape[0], bool)
        pixels, valid = self._gather(det, ideal_px)
        X = triangulate(self._projections, pixels, valid=valid, refine_iters=0)
        keep = np.ones(det.shape[0], bool)
        for v in delivered:
            missing = det[:, v] < 0
            if not missing.any():
                continue
            cam = self._cameras[v]
            rows = np.flatnonzero(missing & np.all(np.isfinite(X), axis=1))
            keep[rows] &= ~cam.is_visible(X[rows], margin_px=5.0)
        return keep

    def _plausible_size(self, X: np.ndarray, a: int, b: int, size_a: np.ndarray, size_b: np.ndarray) -> np.ndarray:
        """(K,) False where the boxes at the triangulated depth imply an object outside the
        drone size range (by more than the box-noise allowance): a pairing of two drones
        at different ranges usually lands far too near (tiny) or far too far (huge).
        Boxes of unknown size (0) pass."""
        lo, hi = self._size_range_m
        out = np.ones(X.shape[0], bool)
        for v, size in ((a, size_a), (b, size_b)):
            cam = self._cameras[v]
            known = size > 0
            if not known.any():
                continue
            implied = size * (X @ cam.R[2] + cam.t[2]) / cam.focal_px  # m
            slack = (1.0 + 2.0 * self._size_prior_sigma) * (1.0 + 1.0 / np.maximum(size, 1.0))  # noise + 1 px
            out &= ~known | ((implied >= lo / slack) & (implied <= hi * slack))
        return out

    def _size_cost(self, X: np.ndarray, a: int, b: int, size_a: np.ndarray, size_b: np.ndarray) -> np.ndarray:
        """Squared normalised mismatch of ``ln(size_a/size_b)`` against ``ln(depth_b f_a / (depth_a f_b))``.

        Box sizes carry relative noise ``size_ratio_sigma`` plus about one pixel of
        quantisation (or what :meth:`set_size_sigma` set, the online estimate); boxes of
        unknown size (0) cost nothing.
        """
        za = X @ self._cameras[a].R[2] + self._cameras[a].t[2]
        zb = X @ self._cameras[b].R[2] + self._cameras[b].t[2]
        return self.size_cost_of_depths(a, b, size_a, size_b, za, zb)

    def size_cost_of_depths(
        self, a: int, b: int, size_a: np.ndarray, size_b: np.ndarray, za: np.ndarray, zb: np.ndarray
    ) -> np.ndarray:
        """(K,) the size cue's cost of boxes ``size_a``, ``size_b`` (px) seen in views a, b of
        objects at depths ``za``, ``zb`` (m); boxes of unknown size (0) cost nothing."""
        known = (size_a > 0) & (size_b > 0)
        if np.count_nonzero(known) == known.size:  # the usual case: no gathers
            return self._size_mismatch2(a, b, size_a, size_b, za, zb)
        out = np.zeros(size_a.shape[0])
        if known.any():
            out[known] = self._size_mismatch2(a, b, size_a[known], size_b[known], za[known], zb[known])
        return out

    def size_log_ratio(
        self, a: int, b: int, sa: np.ndarray, sb: np.ndarray, za: np.ndarray, zb: np.ndarray
    ) -> np.ndarray:
        """(K,) the size cue's residual ``ln(sa za f_b / (sb zb f_a))`` of known box sides
        ``sa``, ``sb`` (px) at depths ``za``, ``zb`` (m) in views a, b: 0 for one drone with
        exact boxes (a box side is ``f s / z``, f the camera's ``sqrt(fx fy)``, px)."""
        ratio = (sa * za) / (sb * zb)
        fa, fb = self._box_focal_px[a], self._box_focal_px[b]
        return np.log(ratio if fa == fb else ratio * (fb / fa))

    def box_focal_ratio2(self, a: int, b: int) -> float:
        """``(f_a / f_b)²`` of views a, b (their ``sqrt(fx fy)``): one drone's box areas and
        depths satisfy ``w_a h_a z_a² = (f_a / f_b)² w_b h_b z_b²``."""
        return float((self._box_focal_px[a] / self._box_focal_px[b]) ** 2)

    def _size_mismatch2(
        self, a: int, b: int, sa: np.ndarray, sb: np.ndarray, za: np.ndarray, zb: np.ndarray
    ) -> np.ndarray:
        """The squared residual :meth:`size_log_ratio` over its variance, for known sizes (px)."""
        mismatch = self.size_log_ratio(a, b, sa, sb, za, zb)
        var = (2 * self._size_sigma**2) + self._size_quant_px2 * (1.0 / (sa * sa) + 1.0 / (sb * sb))
        return mismatch * mismatch / var

    def _admissible(self, X: np.ndarray, views: Sequence[int]) -> np.ndarray:
        ok = np.all(np.isfinite(X), axis=1)
        for v in views:
            cam = self._cameras[v]
            ok &= (X @ cam.R[2] + cam.t[2]) > 0
        rng = np.linalg.norm(X - self._center, axis=1)
        return ok & (rng >= self._range[0]) & (rng <= self._range[1])

    def _attach_other_views(self, det: np.ndarray, pair: tuple[int, int], ideal_px, used) -> None:
        """Give each candidate the best unused leftover of every other view within the gate.

        The gate is on the Mahalanobis distance with ``S = J Cov(X) J' + σ² I``: a point
        triangulated from one pair is uncertain mostly along its range, which reprojects
        into another view as several pixels (3 px at 10-30 m for a 2 m baseline), well
        above the detection noise, so a fixed pixel radius misses many true third views.
        Points behind camera ``v`` (whose projection flips sign) are never attached to it.
        """
        others = [v for v in range(len(self._cameras)) if v not in pair and ideal_px[v] is not None]
        if not others:
            return
        pixels, valid = self._gather(det, ideal_px)
        X = triangulate(self._projections, pixels, valid=valid, refine_iters=1)
        cov = triangulation_covariance(self._projections, X, pixel_sigma_px=self._sigma, valid=valid)
        for v in others:
            free = np.flatnonzero(~used[v])
            if free.size == 0:
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                uv, J, depth = self._cameras[v].project_ideal_jacobian(X)
                S = J @ cov @ np.swapaxes(J, 1, 2) + np.eye(2) * self._sigma**2
            ok = np.flatnonzero((depth > 0) & np.all(np.isfinite(S), axis=(1, 2)) & np.all(np.isfinite(uv), axis=1))
            if ok.size == 0:
                continue
            nu = ideal_px[v][free][None, :, :] - uv[ok][:, None, :]  # (K_ok, n_free, 2)
            d2 = np.einsum("kdi,kij,kdj->kd", nu, np.linalg.inv(S[ok]), nu)
            r, c = np.nonzero(d2 < self._reproj_gate2)
            mr, mc = assign(r, c, d2[r, c], miss_cost=self._reproj_gate2)
            det[ok[mr], v] = free[mc]

    def _gather(self, det: np.ndarray, ideal_px) -> tuple[np.ndarray, np.ndarray]:
        K, V = det.shape
        pixels = np.full((K, V, 2), np.nan)
        valid = det >= 0
        for v in range(V):
            if ideal_px[v] is not None and np.any(valid[:, v]):
                pixels[valid[:, v], v] = ideal_px[v][det[valid[:, v], v]]
        return pixels, valid


def _largest_eigenvalue_bound(S: np.ndarray) -> np.ndarray:
    """(K,) an upper bound, tight to 1e-9, on the largest eigenvalue of symmetric 2 × 2 ``S``
    (closed form, lower triangle as LAPACK reads it): a search radius that holds the gate
    ellipse, which the exact Mahalanobis test then trims."""
    a, b, d = S[:, 0, 0], S[:, 1, 0], S[:, 1, 1]
    half = 0.5 * (a - d)
    lam = 0.5 * (a + d) + np.sqrt(half * half + b * b)
    return lam * (1.0 + 1e-9) + 1e-300
