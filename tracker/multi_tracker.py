"""``MultiDroneTracker``: the tracker's per-frame pipeline over its roles.

Per frame (time from the frame's timestamp, never its index), ``step`` runs:

1. ``Predictor`` (``tracker.prediction``): every track to the frame time;
2. ``Lifecycle.retire_stale``: tracks unobserved too long retire before they can claim
   detections;
3. ``Associator`` (``tracker.data_association``): detections to tracks, all cameras at once,
   by Hungarian assignment on gated Mahalanobis distances;
4. ``SplitViewRepair`` (``tracker.split_views``): two tracks holding one view each of one
   drone are merged; a confirmed track's lost view is given back;
5. ``Updater`` (``tracker.update``) then ``ManoeuvreEstimator`` (``tracker.manoeuvre``): the
   image-space update, then each track's acceleration, turn rate and adaptive level;
   ``CameraNoise`` (``tracker.camera_noise``) learns the cameras' pixel noise from it;
6. ``Lifecycle`` (``tracker.lifecycle``): confirmation, coasting, retirement, with
   ``Reacquirer`` (``tracker.reacquisition``) handing old IDs to tracks that continue them;
7. ``GhostSuspects`` (``tracker.ghost_suspects``) pool the detections of suspected ghosts,
   and ``Initiator`` (``tracker.initiation``) starts tentative tracks from the pooled
   detections, replacing the ghosts a better explanation takes them from.

The roles share one ``TrackerState`` (``tracker.state``) and the fixed
``TrackerContext`` (``tracker.context``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import numpy as np

from geometry.errors import InputError
from geometry.rig import Rig
from geometry.triangulation import triangulate
from tracker.box_size_noise import BoxSizeNoise
from tracker.camera_noise import CameraNoise
from tracker.config import TrackerConfig
from tracker.context import TrackerContext
from tracker.data_association import Associator
from tracker.ghost_suspects import GhostSuspects
from tracker.initiation import Initiator, leftovers, owner_of
from tracker.lifecycle import Lifecycle
from tracker.manoeuvre import ManoeuvreEstimator
from tracker.measurement import frame_views
from tracker.prediction import Predictor
from tracker.reacquisition import Reacquirer
from tracker.small_arrays import any_true, filled, readonly, true_indices
from tracker.split_views import SplitViewRepair
from tracker.state import TrackerState
from tracker.track_table import TrackTable
from tracker.types import FrameDetections, FrameResult, TrackEvent
from tracker.update import Updater


class MultiDroneTracker:
    """Tracks many drones in 3D from per-camera 2D detections of a calibrated rig.

    >>> # tracker = MultiDroneTracker(rig, TrackerConfig()); result = tracker.step(frame)
    """

    def __init__(self, rig: Rig, config: TrackerConfig | None = None, *, report_measurements: bool = False) -> None:
        self.rig = rig
        self.config = cfg = config or TrackerConfig()
        self._report_measurements = report_measurements
        ctx = self._ctx = TrackerContext(rig, cfg)
        V = len(ctx.cameras)
        st = self._state = TrackerState(
            tracks=TrackTable.empty(cfg.n_models, V), dormant=TrackTable.empty(cfg.n_models, V)
        )
        self._camera_noise = CameraNoise(ctx, st)
        self._box_noise = BoxSizeNoise(ctx, st)
        self._predictor = Predictor(ctx, st)
        self._associator = Associator(ctx, st, self._camera_noise)
        self._updater = Updater(ctx, st, self._camera_noise)
        self._manoeuvre = ManoeuvreEstimator(ctx, st)
        self._reacquirer = Reacquirer(ctx, st, self._camera_noise)
        self._lifecycle = Lifecycle(ctx, st, self._reacquirer)
        self._split_views = SplitViewRepair(ctx, st, self._predictor, self._lifecycle)
        self._ghosts = GhostSuspects(ctx, st)
        self._initiator = Initiator(ctx, st, self._camera_noise, self._predictor, self._lifecycle)

    # ------------------------------------------------------------------ public API
    def run(self, frames: Iterable[FrameDetections]) -> Iterator[FrameResult]:
        """Track a whole sequence, yielding one result per input frame."""
        for frame in frames:
            yield self.step(frame)

    @property
    def state(self) -> TrackerState:
        """The live and dormant tracks and the clock (read them; the roles write them)."""
        return self._state

    @property
    def pixel_sigma_px(self) -> dict[str, float]:
        """Camera name -> the detection noise (px per axis) the tracker uses now (estimated
        with ``pixel_noise="auto"``)."""
        return self._camera_noise.sigma_px

    def step(self, frame: FrameDetections) -> FrameResult:
        """Advance to ``frame.time_s`` and process the frame's detections."""
        st = self._state
        t = float(frame.time_s)
        self._advance_time(frame.frame, t)
        fv = frame_views(self.rig, frame)
        views = fv.views
        st.delivered, st.view_shift, st.det_shift = fv.delivered, fv.view_shift, fv.det_shift
        events: list[TrackEvent] = []
        self._lifecycle.retire_stale(frame.frame, t, events)
        track_dets, projections = self._associator.associate(views)
        merge = self._split_views.merge_split_views(track_dets, views, projections)
        self._split_views.restore_stereo(merge, views, projections, t)
        prior = st.tracks
        nis, nis_dof, masks = self._updater.update(merge.update_dets, views, projections)
        self._manoeuvre.after_update(prior, nis, nis_dof, masks)
        self._camera_noise.refresh(t)
        self._box_noise.observe(t, merge.update_dets, views, projections)
        masks = self._split_views.apply(merge, masks, frame.frame, t, events)
        restarted_ids = st.tracks.ids[np.asarray(merge.rows, np.int64)] if merge.rows else None
        ids_assigned = st.tracks.ids.copy()
        st.pre_streak, st.pre_status = st.tracks.short_streak, st.tracks.status
        st.pre_swap, st.pre_born_s = st.tracks.swap_score, st.tracks.born_s
        events += self._lifecycle.update(frame.frame, t, masks, merge.delete)
        alive = st.alive_rows
        assigned = merge.assigned_dets if merge.assigned_dets is not None else track_dets
        all_alive = alive.size == assigned.shape[0]
        if not all_alive:
            assigned = assigned.copy()
            dead = np.ones(assigned.shape[0], bool)
            dead[alive] = False
            assigned[dead] = -1  # detections of tracks deleted this frame are free again
        assignments = self._assignment_map(views, assigned, ids_assigned, alive)
        holders = self._ghosts.two_view_holders(assigned, projections, views, alive)
        swapping, size_suspects = self._ghosts.swap_suspects(assigned, views, alive, projections)
        lone = self._ghosts.one_view_holders(assigned, projections, views, alive)
        holders |= swapping | lone
        swap_rows = lone_rows = owner = None
        if any_true(holders):
            owner = filled(assigned.shape, -1, dtype=np.int64)  # post-lifecycle row holding a contested detection
            post_row = filled(assigned.shape[0], -1, dtype=np.int64)
            post_row[alive] = np.arange(alive.size)
            owner[holders] = post_row[holders][:, None]
            swap_rows = np.zeros(alive.size, bool)
            swap_rows[post_row[swapping]] = True
            lone_rows = np.zeros(alive.size, bool)
            lone_rows[post_row[lone]] = True
            free = assigned.copy()
            free[holders] = -1  # their detections go back into the pool
        else:
            free = assigned
        if free is assigned:  # the usual frame: the leftovers are the detections the map leaves unassigned
            pooled: list[np.ndarray | None] = [None] * len(self._ctx.cameras)
            for v, _, _ in views:
                pooled[v] = true_indices(assignments[self._ctx.names[v]] < 0)
        else:
            pooled = leftovers(views, len(self._ctx.cameras), free)
        contested = [
            None if idx is None or owner is None else owner_of(idx, owner[:, v], assigned[:, v])
            for v, idx in enumerate(pooled)
        ]
        candidates, n_new, removed = self._initiator.spawn(
            frame.frame, t, pooled, contested, views, events, assignments, swap_rows, size_suspects, lone_rows
        )
        if n_new or not all_alive or any_true(removed):
            keep_rows = ~removed
            nis = np.concatenate([nis[alive][keep_rows], filled(n_new, np.nan)])
            nis_dof = np.concatenate([nis_dof[alive][keep_rows], np.zeros(n_new, np.int64)])
            masks = np.concatenate([masks[alive][keep_rows], np.zeros(n_new, np.int64)])
            prior_x = np.concatenate([prior.x[alive][keep_rows], filled((n_new, 6), np.nan)])
            prior_P = np.concatenate([prior.P[alive][keep_rows], filled((n_new, 6, 6), np.nan)])
        else:
            prior_x, prior_P = prior.x.copy(), prior.P.copy()  # (the rows the update started from)
        measurements = (
            self._measurements(views, assigned, candidates) if self._report_measurements else np.zeros((0, 3))
        )
        tr = st.tracks
        restarted = np.zeros(tr.ids.size, bool)
        if restarted_ids is not None:
            restarted |= np.isin(tr.ids, restarted_ids)
        handed_over = [e.track_id for e in events if e.kind == "reacquired"]
        if handed_over:
            restarted |= np.isin(tr.ids, handed_over)
        return FrameResult(
            frame=frame.frame,
            time_s=t,
            track_ids=readonly(tr.ids),
            status=readonly(tr.status),
            states=readonly(tr.x),
            covariances=readonly(tr.P),
            age_s=t - tr.born_s,
            time_since_update_s=t - tr.last_update_s,
            nis=nis,
            nis_dof=nis_dof,
            camera_masks=masks,
            assignments=assignments,
            measurements_world=measurements,
            events=tuple(events),
            mode_probs=tr.mode_probs.copy() if self._ctx.imm is not None else None,
            accel_level_mps2=self._predictor.forecast_levels(tr) if self._ctx.adaptive else None,
            restarted=restarted,
            accel_input_mps2=tr.accel_in_mps2.copy() if self._ctx.accel_input else None,
            predicted_states=readonly(prior_x),
            predicted_covariances=readonly(prior_P),
        )

    def _advance_time(self, frame: int, t: float) -> None:
        """Check the frame's time and predict every track to it."""
        st = self._state
        if not math.isfinite(t):
            raise InputError(f"frame {frame}: time must be finite, got {t}")
        if st.time is not None and t < st.time:
            raise InputError(f"frame {frame}: time {t:.6f} s is before the previous frame's {st.time:.6f} s")
        st.dt = dt = 0.0 if st.time is None else t - st.time
        self._predictor.predict(dt)
        st.time, st.frame = t, frame

    def _assignment_map(
        self, views, track_dets: np.ndarray, ids_assigned: np.ndarray, alive: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Camera name -> track ID per detection (-1: none), with IDs as they stand after lifecycle."""
        if alive.size == ids_assigned.size:  # nobody deleted this frame
            final_ids = self._state.tracks.ids[: alive.size]  # (re-acquisition may have changed some)
        else:
            final_ids = filled(ids_assigned.shape, -1, dtype=np.int64)  # deleted this frame: unassigned
            final_ids[alive] = self._state.tracks.ids[: alive.size]
        out = {}
        for v, dets, _ in views:
            a = filled(len(dets), -1, dtype=np.int64)
            col = track_dets[:, v]
            got = col >= 0
            a[col[got]] = final_ids[got]
            out[self._ctx.names[v]] = a
        return out

    def _measurements(self, views, track_dets: np.ndarray, candidates) -> np.ndarray:
        """Points triangulated this frame from each track's multi-view detections, plus new candidates."""
        ideal_by_view = {v: ideal for v, _, ideal in views}
        N, V = track_dets.shape
        multi = (track_dets >= 0).sum(axis=1) >= 2
        pts = [candidates.positions_world]
        if np.any(multi):
            rows = true_indices(multi)
            pixels = filled((rows.size, V, 2), np.nan)
            for v in range(V):
                got = track_dets[rows, v] >= 0
                if np.any(got):
                    pixels[got, v] = ideal_by_view[v][track_dets[rows[got], v]]
            proj = np.stack([c.projection for c in self._ctx.cameras])
            X = triangulate(proj, pixels, refine_iters=2)
            pts.append(X[np.all(np.isfinite(X), axis=1)])
        return np.concatenate(pts)
