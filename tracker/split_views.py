"""Ghost repair by views: tracks that hold one view each of one drone, and confirmed tracks
that lost a view the drone is still in.

A wrong stereo pairing makes a ghost that later keeps only one of its detections, while
the drone's other view feeds another such track: the two are merged onto the one whose
prediction the triangulated point fits (``merge_split_views``). A manoeuvre can leave a
drone's second view outside its track's gate: a detection that repeats on the track's
epipolar line, where the drone may have gone, gives it back (``restore_stereo``). Both
restart the track's position at the triangulated point (``apply``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry.epipolar import epipolar_distances
from tracker.context import Role, TrackerContext
from tracker.data_association import free_detections
from tracker.measurement import box_size
from tracker.small_arrays import any_true, filled, true_indices, with_rows
from tracker.state import TrackerState, one_view_span, point_fits
from tracker.track_table import MOTION_COLUMNS, TENTATIVE

_SPLIT_STREAK_FRAMES = 2  # frames with one view before a track may be merged with another
_RESTORE_STREAK_FRAMES = 2  # one-view frames before a confirmed track's lost view is sought
_RESTORE_MANOEUVRE = 0.5  # ... and only while its manoeuvre level is above this share of its top level


@dataclass
class SplitMerge:
    """Outcome of ``merge_split_views`` and ``restore_stereo`` for one frame (rows index the
    live tracks): the detections to update with, the rows restarted at triangulated
    ``positions`` (m) / ``covariances`` (m²) from view ``pairs``, the rows to delete and each
    one's ``partner``."""

    update_dets: np.ndarray
    rows: list
    pairs: list
    positions: list
    covariances: list
    delete: np.ndarray
    partner: np.ndarray
    assigned_dets: np.ndarray | None = None
    restored: list = field(default_factory=list)  # rows of ``rows`` that got their second view back


class SplitViewRepair(Role):
    def __init__(self, ctx: TrackerContext, state: TrackerState, predictor, lifecycle) -> None:
        super().__init__(ctx, state)
        self._predictor, self._lifecycle = predictor, lifecycle

    def merge_split_views(self, track_dets: np.ndarray, views, projections) -> SplitMerge:
        """Resolve pairs of tracks that each got one view of what is one drone.

        A wrong stereo pairing (two drones on one epipolar line) makes a ghost track that
        later keeps only one of its two detections; the drone's other view then feeds
        another such track. When a track that got only view ``a`` (while predicted inside
        ``b``) and a track that got only view ``b`` (predicted inside ``a``) hold detections
        that are epipolar-consistent and triangulate to an admissible point, they are one
        drone: the track whose prediction the point fits takes both detections and restarts
        there; the other is deleted. When the point fits both (two real tracks side by side,
        as in a crossing) nothing is merged.
        """
        N, V = track_dets.shape
        got = track_dets >= 0
        n_got = got.sum(axis=1)
        single_now = n_got == 1
        # consecutive updates with one view: a frame that brought the track nothing (its camera
        # delivers at another rate, or missed it) neither extends nor ends the streak
        old = self._st.tracks.single_streak
        streak = np.where(single_now, old + 1, np.where(n_got == 0, old, 0))
        self._st.tracks = self._st.tracks.with_(single_streak=streak)
        # A ghost's lost view stays lost; a real drone's miss rarely lasts two frames.
        single = single_now & (streak >= _SPLIT_STREAK_FRAMES)
        merge = SplitMerge(
            update_dets=track_dets,
            rows=[],
            pairs=[],
            positions=[],
            covariances=[],
            delete=np.zeros(N, bool),
            partner=filled(N, -1, np.int64),
        )
        if N < 2 or single.sum() < 2:
            return merge
        ideal_by_view = {v: ideal for v, _, ideal in views}
        dets = track_dets.copy()
        for a, b, F in self._matcher.pairs:
            if a not in projections or b not in projections:
                continue
            A = true_indices(single & got[:, a] & projections[b][2] & ~merge.delete)
            B = true_indices(single & got[:, b] & projections[a][2] & ~merge.delete)
            if A.size == 0 or B.size == 0:
                continue
            ia, ib, X, cov = self._matcher.pair_up(
                a, b, F, ideal_by_view[a][track_dets[A, a]], ideal_by_view[b][track_dets[B, b]]
            )
            for k in range(ia.size):
                ta, tb = A[ia[k]], B[ib[k]]
                fits = [r for r in (ta, tb) if point_fits(self._st.tracks, self._gate3, r, X[k], cov[k])]
                if len(fits) != 1:
                    # none: two drones that happen to share an epipolar line; both: two
                    # real tracks close together (crossing, merged blobs) — leave them be.
                    continue
                keep = fits[0]
                drop = tb if keep == ta else ta
                dets[keep, a], dets[keep, b] = track_dets[ta, a], track_dets[tb, b]
                dets[drop] = -1
                merge.delete[drop] = True
                merge.partner[drop] = keep
                merge.rows.append(keep)
                merge.pairs.append((a, b))
                merge.positions.append(X[k])
                merge.covariances.append(cov[k])
        if merge.rows:
            merge.assigned_dets = dets
            update_dets = dets.copy()
            update_dets[merge.rows] = -1  # restarted from the triangulation instead
            merge.update_dets = update_dets
        return merge

    def restore_stereo(self, merge: SplitMerge, views, projections, t: float) -> None:
        """Give back its second view to a confirmed track that lost it while the drone stayed in sight.

        A manoeuvre the gate was too tight for can leave a drone's detection in camera ``b``
        outside its track's gate while camera ``a`` keeps updating it; one view does not
        observe range, so the track drifts along ``a``'s line of sight and its ``b`` gate
        never finds the drone again. When a confirmed track has had only view ``a`` for a
        few frames while predicted inside ``b``, its ``a`` detection is matched (epipolar
        Hungarian, ``LeftoverMatcher.pair_up``) against the detections of ``b`` no track
        took. A clutter point on the epipolar line would fit once; the drone fits frame after
        frame, so the match must repeat: the triangulated point has to lie within reach of
        the previous frame's candidate (``max_speed_mps`` × the interval, plus 3 σ of both
        points). Then the track takes both detections and restarts its position there (the
        split-view merge's restart), keeping its ID and velocity.
        """
        tr = self._st.tracks
        # candidates of the last ``restore_repeat_s`` (cameras at other rates deliver every few frames)
        seen = self._st.restore_seen
        self._st.restore_seen = {k: v for k, v in seen.items() if t - v[0] < self.config.restore_repeat_s}
        # the rarest condition first: most frames end here. A raised manoeuvre level says the
        # range may have drifted; soon after the loss only (a long one-view stretch's stale range
        # is ``tracker.reacquisition``'s case)
        assert self._st.time is not None  # set by the frame's clock before any role runs
        span = one_view_span(tr, self._st.time)  # since a second camera last updated it (s)
        lone = (
            (tr.q_scale > _RESTORE_MANOEUVRE * self.config.adaptive_max_scale)
            & (span <= self.config.restore_max_one_view_s)
            & (tr.single_streak >= _RESTORE_STREAK_FRAMES)
        )
        if not any_true(lone):
            return
        base = merge.assigned_dets if merge.assigned_dets is not None else merge.update_dets
        got = base >= 0
        lone &= (got.sum(axis=1) == 1) & (tr.status != TENTATIVE) & ~merge.delete
        if merge.rows:
            lone[np.asarray(merge.rows)] = False
        if not any_true(lone):
            return
        ideal_by_view = {v: ideal for v, _, ideal in views}
        size_by_view = {v: box_size(dets.sizes_px) for v, dets, _ in views}
        base = base.copy()
        restored: list[int] = []
        for a, b, F in self._matcher.pairs:
            for held, other in ((a, b), (b, a)):
                if held not in projections or other not in projections:
                    continue
                R = (lone & got[:, held] & projections[other][2]).nonzero()[0]
                if R.size == 0:
                    continue
                free = free_detections(base[:, other], len(ideal_by_view[other]))
                if free.size == 0:
                    continue
                mine = ideal_by_view[held][base[R, held]]
                theirs = ideal_by_view[other][free]
                pa, pb = (mine, theirs) if held == a else (theirs, mine)
                if not any_true(epipolar_distances(F, pa, pb) < self._matcher.epipolar_gate_px):
                    continue  # nothing on the epipolar lines (the usual case: clutter elsewhere)
                # Box sizes must agree too: another drone on the same epipolar line repeats as
                # well as the lost view does, but at another range its boxes are another size.
                s_mine, s_theirs = size_by_view[held][base[R, held]], size_by_view[other][free]
                sa, sb = (s_mine, s_theirs) if held == a else (s_theirs, s_mine)
                ia, ib, X, cov = self._matcher.pair_up(a, b, F, pa, pb, sa, sb)
                rows, dets = (R[ia], free[ib]) if held == a else (R[ib], free[ia])
                for k in range(rows.size):
                    r, track_id = int(rows[k]), int(tr.ids[rows[k]])
                    before = seen.get(track_id)
                    self._st.restore_seen[track_id] = (t, X[k], cov[k])
                    if before is None or not self._same_point(before, (t, X[k], cov[k])):
                        continue
                    # an unmodelled 2 g held over the one-view streak: where a drone that
                    # manoeuvred out of its gate may be
                    gap = float(span[r])
                    if not point_fits(
                        self._st.tracks,
                        self._gate3,
                        r,
                        X[k],
                        cov[k],
                        slack_m=0.5 * self.config.manoeuvre_accel_mps2 * gap * gap,
                    ):
                        continue  # repeats, but where the drone cannot have gone: another object
                    restored.append(r)
                    base[r, other] = dets[k]
                    lone[r] = False
                    merge.rows.append(r)
                    merge.pairs.append((a, b))
                    merge.positions.append(X[k])
                    merge.covariances.append(cov[k])
        if restored:
            merge.restored.extend(restored)
            merge.assigned_dets = base
            update_dets = merge.update_dets.copy()
            update_dets[merge.rows] = -1  # restarted from the triangulation instead
            merge.update_dets = update_dets

    def _same_point(self, before: tuple, now: tuple) -> bool:
        """Whether two ``(time_s, point (3,), covariance (3, 3))`` candidates can be one drone."""
        (t0, X0, C0), (t1, X1, C1) = before, now
        if not 0.0 < t1 - t0 <= self.config.restore_repeat_s:
            return False
        reach = self.config.max_speed_mps * (t1 - t0) + 3.0 * np.sqrt(np.trace(C0) + np.trace(C1))
        return float(np.linalg.norm(X1 - X0)) <= reach

    def apply(self, merge: SplitMerge, masks: np.ndarray, frame: int, t: float, events) -> np.ndarray:
        if not merge.rows:
            return masks
        rows = np.asarray(merge.rows)
        x, P = self._st.tracks.x.copy(), self._st.tracks.P.copy()
        x[rows, :3] = np.asarray(merge.positions)
        restarted = rows[~np.isin(rows, merge.restored)]  # a restored track keeps its velocity
        x[restarted, 3:] = 0.0
        P[rows] = 0.0
        P[rows, :3, :3] = np.asarray(merge.covariances)
        P[rows, 3:, 3:] = np.eye(3) * self.config.init_speed_std_mps**2
        forget = {k: getattr(self._st.tracks, k).copy() for k in MOTION_COLUMNS}
        for column in forget.values():
            column[rows] = 0.0  # a restart forgets the old (wrong) track's motion
        self._st.tracks = self._st.tracks.with_(x=x, P=P, **forget)
        if self._imm is not None:
            cols = self._predictor.new_models(x[rows], P[rows])
            self._st.tracks = self._st.tracks.with_(
                **{k: with_rows(getattr(self._st.tracks, k), rows, v) for k, v in cols.items()}
            )
        masks = masks.copy()
        for r, (a, b) in zip(rows, merge.pairs):
            masks[r] = (1 << a) | (1 << b)
        for d in true_indices(merge.delete):
            why = f"split view: its detection pairs with track {int(self._st.tracks.ids[merge.partner[d]])}'s"
            events.append(self._lifecycle.removal_event(d, why, t, frame))
        return masks
