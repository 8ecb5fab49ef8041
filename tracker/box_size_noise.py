"""Box-size noise from the data: the relative std of detection box sizes that the stereo size
cue uses (``tracker.views``), estimated online from the confirmed tracks' two-view updates.

A drone seen by cameras ``a`` and ``b`` (focal lengths ``f_a``, ``f_b``: ``sqrt(fx fy)``, px)
at depths ``z_a``, ``z_b`` (m) has boxes whose sides ``s_a``, ``s_b`` (px, ``sqrt(w h)``) give
the cue's residual ``m = ln(s_a z_a f_b / (s_b z_b f_a))``, of variance
``2 σ² + κ (1/s_a² + 1/s_b²)`` (σ the relative size noise, κ the variance of a box side's
absolute error, px²: the prior is a pixel), as the cue assumes; both are fitted, per camera
pair, from the residual exactly as the cue computes it (``LeftoverMatcher.size_log_ratio``),
and the largest pair's is used, once every pair has enough residuals. A detector's σ is
anything from a few per cent (a tight box) to 30 % or more; a ghost pair of two drones at
different ranges has boxes that disagree with any one range, so the cue separates it from a
drone by that much more when σ is small. The estimate is robust (medians, so merged blobs and
wrong pairings do not inflate it), follows the data over ``pixel_noise_memory_s`` and is
refreshed every ``pixel_noise_refresh_s`` of data time; ``size_ratio_sigma`` is its prior,
used until enough residuals are in.

Only the two-view *ratio* is measured here. How a box relates to the object's physical size (a
detector's boxes may be larger or smaller than the drone by a common factor, which cancels in
the ratio) is not, so the matcher's size-range plausibility test keeps the prior's allowance.
Units: s, px, m; σ dimensionless.
"""

from __future__ import annotations

import numpy as np

from tracker.context import Role, TrackerContext
from tracker.small_arrays import any_true, true_indices
from tracker.state import TrackerState
from tracker.track_table import CONFIRMED

_MIN_SAMPLES = 200  # residuals before the estimate replaces the prior
_MAX_SAMPLES = 20000  # the most recent ones kept
_MIN_SIGMA = 0.02  # a floor: 2 % (box edges are never exact)
_MAX_SIGMA = 1.0
_CHI2_1_MEDIAN = 0.45494  # median of χ² with 1 degree of freedom
_MIN_QUANT_PX2 = 0.04  # a box side is never known better than 0.2 px ...
_MAX_QUANT_PX2 = 4.0  # ... nor taken as worse than 2 px (beyond that the relative part grows)


class BoxSizeNoise(Role):
    """``observe(t, track_dets, views, projections)`` each frame; the matcher's size cue then
    uses the estimate (with ``pixel_noise="auto"``; ``"fixed"`` keeps ``size_ratio_sigma``)."""

    def __init__(self, ctx: TrackerContext, state: TrackerState) -> None:
        super().__init__(ctx, state)
        self.enabled = self.config.pixel_noise == "auto" and ctx.size_cue and len(ctx.cameras) >= 2
        self.sigma = float(self.config.size_ratio_sigma)
        self.quantisation_px2 = 1.0  # the cue's prior: a pixel
        # per camera pair: (times s, squared residuals, quantisation variances) of recent updates
        self._samples = {(a, b): (np.zeros(0), np.zeros(0), np.zeros(0)) for a, b, _ in self._matcher.pairs}
        self._next_refresh_s = -np.inf

    def observe(self, t: float, track_dets: np.ndarray, views, projections) -> None:
        """Take the residuals of this frame's confirmed two-view updates (rows of ``track_dets``,
        pre-lifecycle, with depths from ``projections``) and refresh the estimate when due."""
        if not self.enabled or track_dets.shape[0] == 0:
            return
        confirmed = self._st.tracks.status == CONFIRMED
        sizes = {v: dets.sizes_px for v, dets, _ in views}
        horizon = t - self.config.pixel_noise_memory_s
        for a, b, _ in self._matcher.pairs:
            if a not in sizes or b not in sizes or a not in projections or b not in projections:
                continue
            rows = true_indices(confirmed & (track_dets[:, a] >= 0) & (track_dets[:, b] >= 0))
            if rows.size == 0:
                continue
            box_a, box_b = sizes[a][track_dets[rows, a]], sizes[b][track_dets[rows, b]]
            sa, sb = np.sqrt(box_a[:, 0] * box_a[:, 1]), np.sqrt(box_b[:, 0] * box_b[:, 1])
            za, zb = projections[a][3][rows], projections[b][3][rows]
            ok = (sa > 0) & (sb > 0) & (za > 0) & (zb > 0)
            if not any_true(ok):
                continue
            sa, sb, za, zb = sa[ok], sb[ok], za[ok], zb[ok]
            m = self._matcher.size_log_ratio(a, b, sa, sb, za, zb)
            ts, m2, q = self._samples[(a, b)]
            keep = ts >= horizon
            self._samples[(a, b)] = (
                np.concatenate([ts[keep], np.full(m.size, t)])[-_MAX_SAMPLES:],
                np.concatenate([m2[keep], m * m])[-_MAX_SAMPLES:],
                np.concatenate([q[keep], 1.0 / (sa * sa) + 1.0 / (sb * sb)])[-_MAX_SAMPLES:],
            )
        if t < self._next_refresh_s:
            return
        self._next_refresh_s = t + self.config.pixel_noise_refresh_s
        sigma2, quant = 0.0, _MIN_QUANT_PX2
        for ts, m2, q in self._samples.values():
            recent = ts >= horizon
            if np.count_nonzero(recent) < _MIN_SAMPLES:
                return  # a pair without enough residuals: keep the current values
            s2, k = _fit(m2[recent], q[recent])
            sigma2, quant = max(sigma2, s2), max(quant, k)
        self.sigma = float(np.clip(np.sqrt(sigma2), _MIN_SIGMA, _MAX_SIGMA))
        self.quantisation_px2 = float(np.clip(quant, _MIN_QUANT_PX2, _MAX_QUANT_PX2))
        self._matcher.set_size_sigma(self.sigma, self.quantisation_px2)


def _fit(m2: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """Robust fit of ``E[m²] = 2 σ² + κ q`` (σ² dimensionless, κ px²): the medians of the
    squared residuals of the small-box and the large-box halves (by ``q``), each over the
    median of χ²₁, solved for the two unknowns (neither below 0)."""
    order = np.argsort(q)
    lo, hi = order[: order.size // 2], order[order.size // 2 :]
    v_lo, v_hi = float(np.median(m2[lo])) / _CHI2_1_MEDIAN, float(np.median(m2[hi])) / _CHI2_1_MEDIAN
    q_lo, q_hi = float(np.median(q[lo])), float(np.median(q[hi]))
    k = (v_hi - v_lo) / (q_hi - q_lo) if q_hi > q_lo * (1.0 + 1e-6) else 0.0
    k = max(k, 0.0)
    s2 = max(0.5 * (v_lo - k * q_lo), 0.0)
    if s2 == 0.0 and q_lo > 0:  # the small boxes explain everything: κ from the lower half alone
        k = max(k, v_lo / q_lo)
    return s2, k
