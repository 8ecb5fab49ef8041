"""Cross-view matching of the detections no track claimed: new-track candidates.

Tracks do most of the cross-view association (their predictions projected into every
view pick their detections). What is left over may be a drone not yet tracked: the
leftovers of each camera pair are matched by Hungarian assignment on the symmetric
epipolar distance, pairs are triangulated (DLT + Gauss–Newton, Hartley–Zisserman §12),
checked for positive depth and admissible range, and completed with any further
camera whose leftover detection reprojects close to the point.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations
from typing import Sequence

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
    ) -> None:
        self._cameras = tuple(cameras)
        self._projections = np.stack([c.projection for c in cameras])
        self._pairs = [(a, b, fundamental_matrix(cameras[a], cameras[b])) for a, b in combinations(range(len(cameras)), 2)]
        self._sigma = pixel_sigma_px
        self._epi_gate_px = gate_sigmas * pixel_sigma_px * np.sqrt(2.0)
        self._reproj_gate_px = gate_sigmas * pixel_sigma_px * 1.5
        self._range = (min_range_m, max_range_m)
        self._center = np.mean([c.center_world for c in cameras], axis=0)

    def match(self, ideal_px: Sequence[np.ndarray | None]) -> StereoCandidates:
        """Candidates from per-view leftovers ``ideal_px[v]`` ((n_v, 2) ideal pixels or None)."""
        V = len(self._cameras)
        used = [np.zeros(0 if p is None else len(p), dtype=bool) for p in ideal_px]
        rows: list[np.ndarray] = []
        for a, b, F in self._pairs:
            if ideal_px[a] is None or ideal_px[b] is None:
                continue
            ia, ib = np.flatnonzero(~used[a]), np.flatnonzero(~used[b])
            if ia.size == 0 or ib.size == 0:
                continue
            idx = self._match_pair(a, b, F, ideal_px[a][ia], ideal_px[b][ib])
            if idx.shape[0] == 0:
                continue
            det = np.full((idx.shape[0], V), -1, dtype=np.int64)
            det[:, a], det[:, b] = ia[idx[:, 0]], ib[idx[:, 1]]
            self._attach_other_views(det, (a, b), ideal_px, used)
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

    def _match_pair(self, a: int, b: int, F: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
        """(K, 2) local indices of matched (a, b) leftovers."""
        dist = epipolar_distances(F, pa, pb)
        ra, rb = np.nonzero(dist < self._epi_gate_px)
        if ra.size == 0:
            return np.zeros((0, 2), dtype=np.int64)
        pixels = np.stack([pa[ra], pb[rb]], axis=1)
        X = triangulate(self._projections[[a, b]], pixels, refine_iters=2)
        ok = self._admissible(X, (a, b))
        ra, rb = ra[ok], rb[ok]
        cost = (dist[ra, rb] / self._sigma) ** 2
        ma, mb = assign(ra, rb, cost, miss_cost=(self._epi_gate_px / self._sigma) ** 2)
        return np.stack([ma, mb], axis=1)

    def _admissible(self, X: np.ndarray, views: Sequence[int]) -> np.ndarray:
        ok = np.all(np.isfinite(X), axis=1)
        for v in views:
            cam = self._cameras[v]
            ok &= (X @ cam.R[2] + cam.t[2]) > 0
        rng = np.linalg.norm(X - self._center, axis=1)
        return ok & (rng >= self._range[0]) & (rng <= self._range[1])

    def _attach_other_views(self, det: np.ndarray, pair: tuple[int, int], ideal_px, used) -> None:
        """Give each candidate the nearest unused leftover of every other view within the gate."""
        others = [v for v in range(len(self._cameras)) if v not in pair and ideal_px[v] is not None]
        if not others:
            return
        pixels, valid = self._gather(det, ideal_px)
        X = triangulate(self._projections, pixels, valid=valid, refine_iters=2)
        for v in others:
            free = np.flatnonzero(~used[v])
            if free.size == 0:
                continue
            proj = self._cameras[v].project_ideal(X)
            d = np.linalg.norm(proj[:, None, :] - ideal_px[v][free][None, :, :], axis=2)
            r, c = np.nonzero(d < self._reproj_gate_px)
            mr, mc = assign(r, c, d[r, c], miss_cost=self._reproj_gate_px)
            det[mr, v] = free[mc]

    def _gather(self, det: np.ndarray, ideal_px) -> tuple[np.ndarray, np.ndarray]:
        K, V = det.shape
        pixels = np.full((K, V, 2), np.nan)
        valid = det >= 0
        for v in range(V):
            if ideal_px[v] is not None and np.any(valid[:, v]):
                pixels[valid[:, v], v] = ideal_px[v][det[valid[:, v], v]]
        return pixels, valid
