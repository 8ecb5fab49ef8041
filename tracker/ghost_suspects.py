"""Ghost suspects: live tracks whose detections go back into the pool for the new-track
matcher to re-pair.

With three or more cameras, a confirmed track that gets exactly two views for a few frames
while a third camera delivers is the signature of a ghost (two drones on one epipolar line,
paired). With two cameras, the pairing-swap CUSUM of ``tracker.swap`` collects the evidence
that a pair is two drones crossed (an exchange with the leftovers or with another young
track fits better) or that its boxes disagree with its range.
"""

from __future__ import annotations

import numpy as np

from geometry.epipolar import paired_epipolar_distances
from tracker.context import Role, TrackerContext
from tracker.data_association import free_detections
from tracker.measurement import box_size
from tracker.small_arrays import any_true, filled, true_indices
from tracker.state import TrackerState, one_view_span
from tracker.swap import SWAP_DRIFT, SWAP_THRESHOLD, crossed_tracks_log_likelihood, cusum, swap_log_likelihood
from tracker.track_table import CONFIRMED

_GHOST_STREAK_FRAMES = 3  # frames short of a view before a two-view track's detections are pooled
_OFF_LINE_SIGMAS = 1.5  # tracks older than ``swap_probe_age_s`` are probed whose detections lie this far off each other's epipolar lines


class GhostSuspects(Role):
    """Both tests read the tracks' columns as they stood before this frame's lifecycle
    (``TrackerState.pre_*``) and return pre-lifecycle rows."""

    def __init__(self, ctx: TrackerContext, state: TrackerState) -> None:
        super().__init__(ctx, state)
        self._pair_F, self._size_cue, self._size_q_limit = ctx.pair_F, ctx.size_cue, ctx.size_q_limit

    def two_view_holders(self, assigned: np.ndarray, projections, views, alive: np.ndarray) -> np.ndarray:
        """(N,) rows (pre-lifecycle) of live confirmed tracks that got exactly two views for a few
        frames while a third camera delivered — with three or more cameras, the signature of a
        ghost (a wrong pairing of two drones on one epipolar line). Their detections are offered
        to the new-track matcher: if they fit a three-view drone elsewhere, that drone wins."""
        N = assigned.shape[0]
        out = np.zeros(N, bool)
        delivered = [v for v, _, _ in views]
        if len(delivered) < 3 or N == 0:
            return out
        got = assigned >= 0
        n_got = got.sum(axis=1)
        # Short of a view: two views while a third camera delivered this frame. A ghost may
        # even sit where the third camera cannot see it (its depth is wrong), so the test is on
        # the delivered cameras, not on where the track predicts itself.
        short = (n_got == 2) & (len(delivered) > n_got)
        streak = np.where(short, self._st.pre_streak + 1, 0)
        is_alive = np.zeros(N, bool)
        is_alive[alive] = True
        self._st.tracks = self._st.tracks.with_(short_streak=streak[alive])
        # A real drone misses one camera now and then; a ghost lacks its third view for good.
        return is_alive & short & (streak >= _GHOST_STREAK_FRAMES) & (self._st.pre_status == CONFIRMED)

    def one_view_holders(self, assigned: np.ndarray, projections, views, alive: np.ndarray) -> np.ndarray:
        """(N,) rows (pre-lifecycle) of live confirmed tracks that got exactly one view this frame
        and have had one view for at least ``restore_repeat_s`` (s), while another camera that
        delivered detections, and inside whose image they are predicted, gave them none. Their
        detections are offered to the new-track matcher: a drone's two views that repeat where
        the track is not replace a ghost's remnant (``tracker.initiation``)."""
        N = assigned.shape[0]
        out = np.zeros(N, bool)
        if N == 0 or len(self._cameras) < 2:
            return out
        got = assigned >= 0
        one = got.sum(axis=1) == 1
        if not any_true(one):
            return out
        unseen_inside = np.zeros(N, bool)  # predicted inside a crowded delivering camera that gave it nothing
        for v, dets, _ in views:
            proj = projections.get(v)
            if proj is not None and self._crowded(v, len(dets)):
                unseen_inside |= ~got[:, v] & proj[2]
        cand = one & unseen_inside & (self._st.pre_status == CONFIRMED)
        if not any_true(cand):
            return out
        assert self._st.time is not None  # set by the frame's clock before any role runs
        span = np.zeros(N)
        span[alive] = one_view_span(self._st.tracks, self._st.time)  # post-lifecycle rows, this frame's update in
        is_alive = np.zeros(N, bool)
        is_alive[alive] = True
        return cand & is_alive & (span >= self.config.restore_repeat_s)

    def _crowded(self, v: int, n_dets: int) -> bool:
        """Whether camera ``v``'s ``n_dets`` detections put, on average, at least one on any
        epipolar line's gate band (2 × ``epipolar_gate_px`` wide, as long as the image's longer
        side): then a same-frame pairing is often a ghost, and a one-view track may be a
        ghost's remnant. In a sparse scene a one-view track is a drone the camera misses, and
        an object on its epipolar line is something else."""
        cam = self._cameras[v]
        band = 2.0 * self._matcher.epipolar_gate_px / min(cam.width, cam.height)
        return n_dets * band >= 1.0

    def swap_suspects(
        self, assigned: np.ndarray, views, alive: np.ndarray, projections
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(N,) rows (pre-lifecycle) of live two-view tracks whose pairing-swap CUSUM
        (``tracker.swap``) crossed its threshold this frame, and the post-lifecycle rows among
        them whose evidence was their boxes' disagreement with their range (None: none);
        updates every live track's score.

        Only frames with exactly two cameras: with a third, ``two_view_holders`` covers
        ghosts. Cost per frame: epipolar distances of the two-view tracks to the leftovers
        (N × a few) and of the young tracks to all (N_young × N, start-up only); nothing
        when neither applies and no score is pending.
        """
        N = assigned.shape[0]
        out = np.zeros(N, bool)
        size_rows = None  # post-lifecycle rows the box-size evidence flagged
        score = self._st.pre_swap
        delivered = [(v, dets, ideal) for v, dets, ideal in views if len(dets)]
        has_young: bool | np.bool = False
        has_free = has_sizes = False
        # Crossed pairings are made when tracks are born, and caught within a few frames of
        # confirmation: only young confirmed tracks are probed (tentative ones are mostly
        # clutter, and die or confirm soon), so a settled swarm pays nothing here.
        confirmed = self._st.pre_status == CONFIRMED
        assert self._st.time is not None  # set by the frame's clock before any role runs
        young = self._st.time - self._st.pre_born_s <= self.config.swap_probe_age_s
        young_rows = young & confirmed
        off_line = np.zeros(N, bool)
        if N and len(views) == 2 and len(delivered) == 2:
            (a, dets_a, ideal_a), (b, dets_b, ideal_b) = delivered
            # ... and, at any age, a pair whose two detections lie off each other's epipolar
            # lines: the signature of a ghost of two drones moving apart
            off_line = self._off_epipolar(assigned, a, b, ideal_a, ideal_b)
            young_rows |= off_line & confirmed
            has_young = any_true(young_rows)
            if has_young:
                free_a, free_b = (
                    free_detections(assigned[:, a], len(dets_a)),
                    free_detections(assigned[:, b], len(dets_b)),
                )
                has_free = free_a.size > 0 and free_b.size > 0
            has_sizes = self._size_cue
        pending = any_true(score)  # scores to decay or raise
        if N == 0 or not (has_free or has_young or has_sizes or pending):
            return out, None
        probing = has_free or has_young or has_sizes
        if probing:
            is_alive = np.zeros(N, bool)
            is_alive[alive] = True
            got = assigned >= 0
            rows = (is_alive & got[:, a] & got[:, b]).nonzero()[0]
        size_llr = None
        if probing and rows.size:
            ha, hb = assigned[rows, a], assigned[rows, b]
            if has_sizes:
                # A pair of two drones at different ranges (one seen by each camera) has boxes
                # that disagree with any one range, frame after frame: half the size cue's χ²
                # at the track's predicted depths is its evidence (a true pair's averages 1/2,
                # below the drift, so only a lasting disagreement accumulates). A gated
                # track's depths are positive.
                box_a, box_b = dets_a.sizes_px[ha], dets_b.sizes_px[hb]
                za, zb = projections[a][3][rows], projections[b][3][rows]
                # q = num / den = (size_a z_a / (size_b z_b))² = exp(2 m): a χ² m² / var above
                # 2 × drift needs |m| > 2 σ sqrt(drift) (var >= 2 σ²); most frames no pair comes near
                # (and f_a / f_b, the cameras' focal lengths, on the right of q = 1)
                num, den = (box_a[:, 0] * box_a[:, 1]) * (za * za), (box_b[:, 0] * box_b[:, 1]) * (zb * zb)
                den = den * self._matcher.box_focal_ratio2(a, b)
                lim = self._size_q_limit ** (self._matcher.size_sigma / self.config.size_ratio_sigma)
                if not (has_young or pending) and not any_true((num > den * lim) | (num * lim < den)):
                    return out, None  # the usual frame: every pair's boxes agree with its range, no score to keep
                cost = self._matcher.size_cost_of_depths(
                    a, b, np.sqrt(box_a[:, 0] * box_a[:, 1]), np.sqrt(box_b[:, 0] * box_b[:, 1]), za, zb
                )
                size_llr = np.where(confirmed[rows], 0.5 * cost, 0.0)
        new = np.maximum(score - SWAP_DRIFT, 0.0)
        if probing and rows.size:
            size_a, size_b = box_size(dets_a.sizes_px), box_size(dets_b.sizes_px)
            post = np.zeros(N, np.int64)
            post[alive] = np.arange(alive.size)
            F, sig, g2 = self._pair_F[(a, b)], self._matcher.epipolar_sigma_px, self._matcher.epipolar_gate2
            llr, found = np.zeros(rows.size), np.zeros(rows.size, bool)
            if has_free:

                def admissible_ab(n, k):
                    return self._matcher.admissible_pairs(
                        a, b, ideal_a[ha[n]], ideal_b[free_b[k]], size_a[ha[n]], size_b[free_b[k]]
                    )

                def admissible_ba(n, k):
                    return self._matcher.admissible_pairs(
                        a, b, ideal_a[free_a[k]], ideal_b[hb[n]], size_a[free_a[k]], size_b[hb[n]]
                    )

                probe = true_indices(young_rows[rows])
                llr_p, found_p = swap_log_likelihood(
                    F,
                    ideal_a[ha[probe]],
                    ideal_b[hb[probe]],
                    ideal_a[free_a],
                    ideal_b[free_b],
                    sigma_d_px=sig,
                    gate2=g2,
                    admissible_ab=lambda n, k: admissible_ab(probe[n], k),
                    admissible_ba=lambda n, k: admissible_ba(probe[n], k),
                )
                llr[probe], found[probe] = llr_p, found_p
            partner = filled(rows.size, -1, dtype=np.int64)
            young = true_indices(
                (self._st.time - self._st.pre_born_s[rows] <= self.config.swap_probe_age_s) | off_line[rows]
            )
            if young.size:

                def admissible_held(n, m):
                    return self._matcher.admissible_pairs(
                        a, b, ideal_a[ha[n]], ideal_b[hb[m]], size_a[ha[n]], size_b[hb[m]]
                    )

                def size_cost_held(n, m):
                    return self._matcher.pair_size_cost(
                        a, b, ideal_a[ha[n]], ideal_b[hb[m]], size_a[ha[n]], size_b[hb[m]]
                    )

                def own_size_cost(n):  # the held pairs' size costs at their tracks' own positions
                    return self._matcher.size_cost_at(
                        self._st.tracks.x[post[rows[n]], :3], a, b, size_a[ha[n]], size_b[hb[n]]
                    )

                llr_x, partner = crossed_tracks_log_likelihood(
                    F,
                    ideal_a[ha],
                    ideal_b[hb],
                    young,
                    sigma_d_px=sig,
                    gate2=g2,
                    admissible=admissible_held,
                    size_cost=size_cost_held if self._size_cue else None,
                    own_size_cost=own_size_cost,
                )
                crossed = (partner >= 0) & (~found | (llr_x > llr))
                llr, found = np.where(crossed, llr_x, llr), found | crossed
                partner = np.where(crossed, partner, -1)
            by_size = None
            if size_llr is not None:  # where no exchange was found, the boxes' disagreement is the evidence
                by_size = ~found & (size_llr > 0.0)
                llr, found = np.where(found, llr, size_llr), found | by_size
            new[rows] = cusum(score[rows], llr, found)
            hit = new[rows] >= SWAP_THRESHOLD
            hit[partner[hit & (partner >= 0)]] = True  # a crossed pair is re-paired together
            out[rows] = hit
            if by_size is not None and any_true(hit & by_size):
                size_rows = post[rows[hit & by_size]]
            new[out] = 0.0  # the evidence is spent on one re-pairing attempt
        self._st.tracks = self._st.tracks.with_(swap_score=new[alive])
        return out, size_rows

    def _off_epipolar(
        self, assigned: np.ndarray, a: int, b: int, ideal_a: np.ndarray, ideal_b: np.ndarray
    ) -> np.ndarray:
        """(N,) rows holding detections in both views whose symmetric epipolar distance exceeds
        ``_OFF_LINE_SIGMAS`` of its noise: a true pair does so in about 1 % of frames, a ghost
        of two drones whose images drift apart across the epipolar lines ever more often."""
        out = np.zeros(assigned.shape[0], bool)
        both = true_indices((assigned[:, a] >= 0) & (assigned[:, b] >= 0))
        if both.size == 0:
            return out
        d = paired_epipolar_distances(self._pair_F[(a, b)], ideal_a[assigned[both, a]], ideal_b[assigned[both, b]])
        out[both] = d > _OFF_LINE_SIGMAS * self._matcher.epipolar_sigma_px
        return out
