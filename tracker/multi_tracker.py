"""``MultiDroneTracker``: the one stateful class of the tracker.

Per frame (time from the frame's timestamp, never its index):

1. predict every track to the frame time (constant velocity, white-noise acceleration);
2. per camera that delivered this frame, project the predictions into the image and assign
   detections to tracks by Hungarian assignment on gated Mahalanobis distance (chi-square
   gate), confirmed tracks before tentative ones;
3. update each track in image space with the detections of every camera it got (iterated
   EKF on the stacked pixel measurements): one camera is enough to keep a track alive;
4. lifecycle: tentative → confirmed after M stereo hits in the first N frames; confirmed →
   coasting when unobserved → retired after ``max_coast_secs``; retired tracks stay
   re-acquirable for ``reacquire_secs``;
5. leftover detections are matched across views (epipolar Hungarian) and triangulated into
   tentative tracks, unless an existing track already explains them; the detections of a
   suspected ghost (a two-view track short of a third camera's view, or one whose stereo
   pair the pairing-swap test of ``tracker.swap`` finds crossed) join the leftovers, and a
   better explanation of them replaces it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Iterable, Iterator

import numpy as np
from scipy.spatial import cKDTree

from geometry.epipolar import epipolar_distances
from geometry.errors import InputError
from geometry.rig import Rig
from geometry.triangulation import triangulate
from tracker import imm, kalman
from tracker.association import assign, gate_pairs_mahalanobis
from tracker.config import TrackerConfig
from tracker.pixel_noise import HUBER_K2, PixelNoiseEstimator, huber_inflation
from tracker.motion import (acceleration_input, cv_process_noise, cv_transition, shrunk_acceleration, shrunk_turn_rate,
                            turn_rate_evidence)
from tracker.swap import SWAP_DRIFT, SWAP_THRESHOLD, crossed_tracks_log_likelihood, cusum, swap_log_likelihood
from tracker.track_table import TrackTable
from tracker.types import CameraDetections, FrameDetections, FrameResult, TrackEvent, TrackStatus
from tracker.views import LeftoverMatcher

_VISIBLE_MARGIN_PX = 20.0  # predictions this far outside the image may still match a detection
_MIN_DEPTH_M = 0.05
# Plain ints: comparing an int8 array with an IntEnum member goes through Python's enum
# machinery and costs ~10 µs a time in the per-frame loop.
_TENTATIVE, _CONFIRMED, _COASTING = int(TrackStatus.TENTATIVE), int(TrackStatus.CONFIRMED), int(TrackStatus.COASTING)
_GHOST_STREAK_FRAMES = 3  # frames short of a view before a two-view track's detections are pooled
_MANOEUVRE_MPS2 = 19.6  # 2 g: the acceleration a drone may show beyond its motion model
_SPLIT_STREAK_FRAMES = 2  # frames with one view before a track may be merged with another
_RESTORE_STREAK_FRAMES = 2  # one-view frames before a confirmed track's lost view is sought
_RESTORE_MANOEUVRE = 0.5  # ... and only while its manoeuvre level is above this share of its top level
_GHOST_HEIR_MAX_DIST_M = 3.0  # a removed ghost's heir lies within this of it (m): a pairing undone soon
_HEIR_RATIO = 0.5  # a removed ghost's heir must be this much nearer than any other new pair it links to
_RESTORE_MAX_ONE_VIEW_S = 1.0  # ... within this long of losing the view
_RESTORE_MAX_GAP_SECS = 0.2  # a lost view's candidate must repeat within this time (tracker._restore_stereo)
_XYZXYZ = np.array([0, 1, 2, 0, 1, 2])  # an acceleration's axis for each state entry
_SWAP_YOUNG_FRAMES = 15  # tracks this young are probed for a crossed partner (tracker.swap)
_UNSEEN_TURN_RATE_RADPS = 0.3  # a drone one camera follows may be turning this fast along its ray
_CONSIDER_AFTER_S = 0.1  # one-view updates hold the range as a consider parameter after this long (s)
_ONE_VIEW_TURN_TAU_S = 4.0  # a track without stereo updates forgets its turn rate this slowly (s)
_MULTIVIEW_WINDOW_S = 0.1  # views of one drone this close in time make a stereo hit (s)
_TWO_POINT_WINDOW_S = 0.25  # births this recent may give a new birth its velocity (``_two_point_velocity``)
_RELIN_TOL_PX = 5.0  # the iterated update relinearises a row whose step moves its pixels more than this
_NOISE_TAU_S = 10.0  # the pixel-noise estimate's memory (s): it follows a camera whose noise changes
_NOISE_REFRESH_S = 0.25  # data time between refreshes of the pixel-noise estimate
_DEFAULT_PRIOR_WEIGHT = 20.0  # detections the default start of the pixel-noise estimate counts for
_DEFAULT_CAMERA_WEIGHT = 10.0  # detections a camera needs before its estimate leaves the rig's pooled one
_GIVEN_PRIOR_WEIGHT = 500.0  # both, when the user gives the noise (``pixel_sigma_px``)


class MultiDroneTracker:
    """Tracks many drones in 3D from per-camera 2D detections of a calibrated rig.

    >>> # tracker = MultiDroneTracker(rig, TrackerConfig()); result = tracker.step(frame)
    """

    def __init__(self, rig: Rig, config: TrackerConfig | None = None, *, report_measurements: bool = False) -> None:
        self.rig = rig
        self.config = config or TrackerConfig()
        self._cameras = tuple(rig.cameras)
        self._names = tuple(rig.names)
        self._report_measurements = report_measurements
        cfg = self.config
        self._gate2 = cfg.gate_chi2(2)
        self._gate3 = cfg.gate_chi2(3)
        self._gate6 = cfg.gate_chi2(6)
        # Pixel noise per camera: estimated online from the innovations (``pixel_noise="auto"``,
        # starting from ``pixel_sigma_px`` as a weak prior) or fixed at ``pixel_sigma_px``.
        V = len(self._cameras)
        # A value the user gives counts as a firm prior (the data still move it over hundreds
        # of detections); the default start is a weak one, which the first tracks overrule.
        self._noise = PixelNoiseEstimator(
            V, prior_sigma_px=cfg.initial_pixel_sigma_px, tau_s=_NOISE_TAU_S,
            prior_weight=_GIVEN_PRIOR_WEIGHT if cfg.pixel_sigma_px is not None else _DEFAULT_PRIOR_WEIGHT,
            camera_weight=_GIVEN_PRIOR_WEIGHT if cfg.pixel_sigma_px is not None else _DEFAULT_CAMERA_WEIGHT,
        ) if cfg.pixel_noise == "auto" else None
        self._sigma2 = np.full(V, cfg.initial_pixel_sigma_px**2)  # (V,) σ_c² in use (px²)
        self._sigma2_uniform: float | None = float(self._sigma2[0])  # the common σ² while all cameras share it
        self._noise_refresh_s: float | None = None  # data time of the last noise refresh
        self._R_px = np.eye(2) * self._sigma2_uniform
        self._view_shift: np.ndarray | None = None  # (V,) this frame's observation time minus frame time (s)
        self._det_shift: dict[int, np.ndarray] = {}  # view -> (n,) per-detection offsets (s), when any
        self._assigned_m2: np.ndarray | None = None  # (N, V) Mahalanobis² of each assigned detection
        self._noise_obs: tuple | None = None  # this frame's (rows, views, innovations, A) for the noise estimate
        self._noise_buffer: list[tuple] = []  # (views, innovations, A) kept since the last refresh
        # births of the last ``_TWO_POINT_WINDOW_S``: positions (m), covariances (m²), times (s)
        self._recent_births = (np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0))
        self._view_bits = 1 << np.arange(len(self._cameras), dtype=np.int64)
        self._view_index = np.arange(len(self._cameras), dtype=np.int64)
        # camera index of a one-bit view mask (a table while masks are small)
        self._bit_table = np.full(1 << len(self._cameras), -1, np.int64) if len(self._cameras) <= 16 else None
        if self._bit_table is not None:
            self._bit_table[1 << self._view_index] = self._view_index
        self._projector = _RigProjector(self._cameras)
        # a drone nobody sees may manoeuvre: its re-acquisition gate grows at this level (m/s²)
        self._unseen_accel_mps2 = max(cfg.accel_std_mps2, cfg.one_view_accel_mps2)
        self._camera_centres = np.stack([c.center_world for c in self._cameras])  # (V, 3) m
        self._matcher = LeftoverMatcher(
            self._cameras, pixel_sigma_px=cfg.initial_pixel_sigma_px, gate_sigmas=cfg.epipolar_gate_sigmas,
            min_range_m=cfg.min_range_m, max_range_m=cfg.max_range_m, size_ratio_sigma=cfg.size_ratio_sigma,
            size_range_m=(cfg.min_drone_size_m, cfg.max_drone_size_m),
        )
        self._pair_F = {(a, b): F for a, b, F in self._matcher.pairs}
        self._size_cue = cfg.size_ratio_sigma > 0
        # squared box-size ratio beyond which a pair's size evidence may exceed the swap drift
        self._size_q_limit = math.exp(4.0 * math.sqrt(SWAP_DRIFT) * cfg.size_ratio_sigma)
        self._no_candidates = self._matcher.match([None] * len(self._cameras))
        for column in vars(self._no_candidates).values():
            column.setflags(write=False)  # shared by every frame without candidates
        self._imm = replace(cfg.imm, cv_accel_std_mps2=cfg.accel_std_mps2) if cfg.motion == "imm" else None
        self._adaptive = self._imm is None and cfg.adaptive_max_scale > 1.0
        self._accel_input = self._adaptive and cfg.accel_tau_s > 0
        self._turn_input = self._accel_input and cfg.turn_tau_s > 0
        self._dt = 0.0
        self._level_cache: tuple[TrackTable | None, np.ndarray] = (None, np.zeros(0))
        self._heir_of: dict[int, int] = {}  # new track ID -> ID of the ghost it replaced (``_ghost_heirs``)
        self._restore_seen: dict[int, tuple] = {}  # track ID -> (time, point, covariance) of a lost view's candidate
        self._tracks = TrackTable.empty(cfg.n_models, len(self._cameras))
        self._dormant = TrackTable.empty(cfg.n_models, len(self._cameras))  # retired confirmed tracks
        self._dormant_state_s = np.zeros(0)  # time each dormant state refers to (its retirement)
        self._next_id = 1
        self._time: float | None = None
        self._frame: int | None = None
        self._alive_rows = np.zeros(0, np.int64)
        self._merged_var: np.ndarray | None = None

    # ------------------------------------------------------------------ public API
    def run(self, frames: Iterable[FrameDetections]) -> Iterator[FrameResult]:
        """Track a whole sequence, yielding one result per input frame."""
        for frame in frames:
            yield self.step(frame)

    def step(self, frame: FrameDetections) -> FrameResult:
        """Advance to ``frame.time_s`` and process the frame's detections."""
        t = float(frame.time_s)
        self._advance_time(frame.frame, t)
        views = self._views(frame)
        self._delivered = np.zeros(len(self._cameras), bool)  # cameras with an image this frame
        self._delivered[[v for v, _, _ in views]] = True
        events: list[TrackEvent] = []
        self._retire_stale(frame.frame, t, events)
        track_dets, projections = self._associate(views)
        merge = self._merge_split_views(track_dets, views, projections)
        self._restore_stereo(merge, views, projections, t)
        nis, nis_dof, masks = self._update(merge.update_dets, views, projections)
        self._refresh_pixel_noise(t)
        masks = self._apply_merge(merge, masks, frame.frame, t, events)
        ids_assigned = self._tracks.ids.copy()
        self._pre_streak, self._pre_status = self._tracks.short_streak, self._tracks.status
        self._pre_swap, self._pre_n_frames = self._tracks.swap_score, self._tracks.n_frames
        events += self._lifecycle(frame.frame, t, masks, merge.delete)
        alive = self._alive_rows
        assigned = merge.assigned_dets if merge.assigned_dets is not None else track_dets
        all_alive = alive.size == assigned.shape[0]
        if not all_alive:
            assigned = assigned.copy()
            dead = np.ones(assigned.shape[0], bool)
            dead[alive] = False
            assigned[dead] = -1  # detections of tracks deleted this frame are free again
        assignments = self._assignment_map(views, assigned, ids_assigned, alive)
        holders = self._two_view_holders(assigned, projections, views, alive)
        swapping, size_suspects = self._swap_suspects(assigned, views, alive, projections)
        holders |= swapping
        swap_rows = owner = None
        if _any(holders):
            owner = _full(assigned.shape, -1, dtype=np.int64)  # post-lifecycle row holding a contested detection
            post_row = _full(assigned.shape[0], -1, dtype=np.int64)
            post_row[alive] = np.arange(alive.size)
            owner[holders] = post_row[holders][:, None]
            swap_rows = np.zeros(alive.size, bool)
            swap_rows[post_row[swapping]] = True
            free = assigned.copy()
            free[holders] = -1  # their detections go back into the pool
        else:
            free = assigned
        if free is assigned:  # the usual frame: the leftovers are the detections the map leaves unassigned
            leftovers: list[np.ndarray | None] = [None] * len(self._cameras)
            for v, _, _ in views:
                leftovers[v] = _indices(assignments[self._names[v]] < 0)
        else:
            leftovers = self._leftovers(views, free)
        contested = [None if idx is None or owner is None else self._owner_of(idx, owner[:, v], assigned[:, v])
                     for v, idx in enumerate(leftovers)]
        candidates, n_new, removed = self._spawn(frame.frame, t, leftovers, contested, views, events, assignments,
                                                 swap_rows, size_suspects)
        if n_new or not all_alive or _any(removed):
            keep_rows = ~removed
            nis = np.concatenate([nis[alive][keep_rows], _full(n_new, np.nan)])
            nis_dof = np.concatenate([nis_dof[alive][keep_rows], np.zeros(n_new, np.int64)])
            masks = np.concatenate([masks[alive][keep_rows], np.zeros(n_new, np.int64)])
        measurements = self._measurements(views, assigned, candidates) if self._report_measurements else np.zeros((0, 3))
        tr = self._tracks
        return FrameResult(
            frame=frame.frame, time_s=t, track_ids=_readonly(tr.ids), status=_readonly(tr.status), states=_readonly(tr.x),
            covariances=_readonly(tr.P), age_s=t - tr.born_s, time_since_update_s=t - tr.last_update_s,
            nis=nis, nis_dof=nis_dof, camera_masks=masks, assignments=assignments,
            measurements_world=measurements, events=tuple(events),
            mode_probs=tr.mode_probs.copy() if self._imm is not None else None,
            accel_level_mps2=self._forecast_levels(tr) if self._adaptive else None,
        )

    def _forecast_levels(self, tracks: TrackTable) -> np.ndarray:
        """(N,) the white-acceleration std (m/s²) the next prediction uses per track (see
        ``_advance_time``: the calm level while one camera updates the track), plus the
        uncertainty of its acceleration input."""
        return np.sqrt(self._level_variance(tracks))

    def _level_variance(self, tracks: TrackTable) -> np.ndarray:
        """(N,) white-acceleration variance (m²/s⁴) of each track's next prediction (kept for
        the next frame's prediction while the table is unchanged; read-only)."""
        cached_for, sigma2 = self._level_cache
        if cached_for is tracks:
            return sigma2
        sigma2 = np.square(_prediction_scale(tracks) * self.config.accel_std_mps2)
        if self._accel_input:
            sigma2 += tracks.accel_in_var
        sigma2.setflags(write=False)
        self._level_cache = (tracks, sigma2)
        return sigma2

    # ------------------------------------------------------------------ steps
    def _advance_time(self, frame: int, t: float) -> None:
        if not math.isfinite(t):
            raise InputError(f"frame {frame}: time must be finite, got {t}")
        if self._time is not None and t < self._time:
            raise InputError(f"frame {frame}: time {t:.6f} s is before the previous frame's {self._time:.6f} s")
        dt = 0.0 if self._time is None else t - self._time
        self._dt = dt
        if dt > 0 and len(self._tracks):
            if self._imm is not None:
                self._tracks = self._predict_imm(self._tracks, dt)
            else:
                tr = self._tracks
                F, Q = _cv_models(dt, self.config.accel_std_mps2)
                if self._accel_input:  # the acceleration estimate as a known input, its error as noise
                    # Q = σ² G G' = σ² · spread: the input's error variance adds to each track's level
                    gain, spread = acceleration_input(dt)
                    x, P = kalman.predict(tr.x, tr.P, F, self._level_variance(tr)[:, None, None] * spread)
                    x += tr.accel_in_mps2[:, _XYZXYZ] * gain
                else:
                    if self._adaptive and tr.q_scale.max() > 1.0:  # per-track manoeuvre level
                        Q = Q * (_prediction_scale(tr) ** 2)[:, None, None]
                    x, P = kalman.predict(tr.x, tr.P, F, Q)
                self._add_line_of_sight_noise(tr, P, dt)
                self._tracks = tr.with_(x=x, P=P)
        self._time, self._frame = t, frame

    def _add_line_of_sight_noise(self, tr: TrackTable, P: np.ndarray, dt: float) -> None:
        """Let the range of tracks that one camera alone updates grow honestly (in place on the
        predicted ``P``).

        One view measures bearing, not range: along that camera's line of sight ``u`` a drone
        may accelerate unseen. The prediction keeps the track's level across the line of sight
        (where the bearings keep the track honest) and adds white acceleration along ``u``,
        ``Q += q · G G' ⊗ u u'`` with ``q = min(one_view_accel_mps2² - σ², 4 |a|²)`` (``a`` the
        track's running acceleration estimate), so the range uncertainty grows as fast as this
        drone's range may really drift. When a second camera sees it
        again, its detection falls in the track's gate, stretched along that camera's epipolar
        line, and resolves the range on the same track."""
        views = tr.last_views
        single = (views != 0) & ((views & (views - 1)) == 0) & (tr.status != _TENTATIVE)
        if not _any(single):
            return
        rows = _indices(single)
        # the track's own evidence of acceleration (twice its running estimate, before the
        # view was lost) on top of its level, capped at the one-view level: a hovering drone's
        # range stays tight, a manoeuvring one's opens up
        a2 = np.square(tr.accel_mps2[rows]).sum(axis=1)
        # ... and a moving drone may turn unseen: |v| times a modest turn rate (its running
        # acceleration estimate fades while no second camera feeds it)
        v2 = np.square(tr.x[rows, 3:]).sum(axis=1) * _UNSEEN_TURN_RATE_RADPS**2
        extra = np.minimum(np.maximum(self.config.one_view_accel_mps2**2 - self._level_variance(tr)[rows], 0.0),
                           np.maximum(4.0 * a2, v2))
        if not _any(extra > 0):
            return
        los = tr.x[rows, :3] - self._camera_centres[self._view_of_bit(views[rows])]
        los *= (np.sqrt(extra) / np.maximum(np.linalg.norm(los, axis=1), _MIN_DEPTH_M))[:, None]
        uu = los[:, :, None] * los[:, None, :]  # extra · u u' (n, 3, 3)
        g0, g1 = 0.5 * dt * dt, dt
        Q = np.empty((rows.size, 6, 6))  # G G' ⊗ u u'
        Q[:, :3, :3] = (g0 * g0) * uu
        Q[:, :3, 3:] = Q[:, 3:, :3] = (g0 * g1) * uu
        Q[:, 3:, 3:] = (g1 * g1) * uu
        P[rows] += Q

    def _predict_imm(self, tracks: TrackTable, dt: float) -> TrackTable:
        """IMM interaction + per-model prediction; ``x``/``P`` become the combined prediction
        weighted by the predicted mode probabilities, which ``mode_probs`` now holds."""
        M = imm.mode_transition_matrix(dt, self._imm.mean_sojourn_secs)
        x0, P0, cbar = imm.mix(tracks.model_x, tracks.model_P, tracks.mode_probs, M)
        mx, mP = imm.predict(x0, P0, *imm.imm_models(dt, self._imm))
        xc, Pc = imm.combine(mx, mP, cbar)
        return tracks.with_(x=xc[:, :6], P=Pc[:, :6, :6], model_x=mx, model_P=mP, mode_probs=cbar)

    def _new_models(self, x: np.ndarray, P: np.ndarray) -> dict[str, np.ndarray]:
        """Model columns for tracks (re)started at ``x (n, 6)``, ``P (n, 6, 6)``."""
        n = x.shape[0]
        if self._imm is None:
            return {"model_x": np.zeros((n, 0, 9)), "model_P": np.zeros((n, 0, 9, 9)), "mode_probs": np.zeros((n, 0))}
        mx, mP, mu = imm.initial_models(x, P, self._imm)
        return {"model_x": mx, "model_P": mP, "mode_probs": mu}

    def _views(self, frame: FrameDetections) -> list[tuple[int, CameraDetections, np.ndarray]]:
        """(camera index, detections, ideal pixels) for each camera that delivered this frame."""
        out = []
        view_shift = None
        self._det_shift = {}
        for name, dets in frame.views.items():
            try:
                v = self.rig.index(name)
            except (KeyError, InputError) as err:
                raise InputError(f"frame {frame.frame}: unknown camera {name!r}; the rig has {list(self._names)}") from err
            out.append((v, dets, self._cameras[v].undistort(dets.centers_px)))
            shift = self._observation_shift(frame, v, dets)
            if shift is not None:
                if view_shift is None:
                    view_shift = np.zeros(len(self._cameras))
                view_shift[v] = float(np.median(shift)) if shift.size else 0.0
                self._det_shift[v] = shift
        out.sort(key=lambda item: item[0])
        self._view_shift = view_shift
        return out

    def _observation_shift(self, frame: FrameDetections, v: int, dets: CameraDetections) -> np.ndarray | None:
        """(n,) exposure time of each detection of camera ``v`` minus the frame time (s), on the
        rig's common clock (``obs_time_s`` or the frame time, plus the camera's
        ``time_offset_s``); None when they all coincide with the frame time."""
        offset = float(getattr(self._cameras[v], "time_offset_s", 0.0) or 0.0)
        obs = getattr(dets, "obs_time_s", None)
        if obs is None:
            return None if offset == 0.0 else _full(len(dets), offset)
        shift = np.asarray(obs, np.float64) - float(frame.time_s) + offset
        if shift.shape != (len(dets),) or not np.all(np.isfinite(shift)):
            raise InputError(f"frame {frame.frame}, camera {self._names[v]!r}: obs_time_s must be {len(dets)} finite "
                             f"times (s), got {np.asarray(obs)!r}")
        if not np.any(shift):
            return None
        return shift

    def _associate(self, views) -> tuple[np.ndarray, dict[int, tuple[np.ndarray, np.ndarray]]]:
        """(N, V) index of the detection each track got from each view (-1: none), and the
        predicted ideal pixels, Jacobians, in-image flags and depths (m)
        ``{view: ((N, 2), (N, 2, 3), (N,), (N,))}``."""
        tr = self._tracks
        N = len(tr)
        track_dets = _full((N, len(self._cameras)), -1, dtype=np.int64)
        projections: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._merged_var = None
        self._assigned_m2 = None
        self._noise_obs = None
        if N == 0:
            return track_dets, projections
        seen = [(v, ideal) for v, dets, ideal in views if len(dets)]
        if not seen:
            return track_dets, projections
        # All images at once: rows are (view, track) pairs, columns all detections of the frame.
        P_pos = tr.P[:, :3, :3]
        seen_views = [v for v, _ in seen]
        if self._view_shift is None:
            uv_v, J_v, depth_v = self._projector.project(seen_views, tr.x[:, :3])  # (V', N, ...)
            A_v = (J_v @ P_pos[None]) @ np.ascontiguousarray(J_v.swapaxes(-1, -2))
        else:  # each image predicted at its exposure time: p + δ v, covariance of that point
            d = self._view_shift[seen_views][:, None, None]  # (V', 1, 1)
            uv_v, J_v, depth_v = self._projector.project(seen_views, tr.x[None, :, :3] + d * tr.x[None, :, 3:])
            P_pv = tr.P[:, :3, 3:]
            P_eff = P_pos[None] + d[..., None] * (P_pv + P_pv.swapaxes(-1, -2))[None] + (d * d)[..., None] * tr.P[None, :, 3:, 3:]
            A_v = (J_v @ P_eff) @ np.ascontiguousarray(J_v.swapaxes(-1, -2))
        uv = uv_v.reshape(-1, 2)
        A_all = A_v.reshape(-1, 2, 2)  # (V' N, 2, 2) the state's part of each innovation covariance
        if self._sigma2_uniform is not None:
            S_all = A_all + self._R_px
        else:
            S_all = A_all.copy()
            r = np.repeat(self._sigma2[seen_views], N)
            S_all[:, 0, 0] += r
            S_all[:, 1, 1] += r
        S_inv, logdet, extent = _gating_inverse_2x2(S_all)
        *_, centre, reach = self._projector.subset(seen_views)
        inside_v = (depth_v > _MIN_DEPTH_M) & (np.abs(uv_v - centre) <= reach).all(axis=-1)
        inside = inside_v.reshape(-1)
        uv_rows, J_rows, inside_rows, depth_rows = list(uv_v), list(J_v), list(inside_v), list(depth_v)
        for k, (v, _) in enumerate(seen):
            projections[v] = (uv_rows[k], J_rows[k], inside_rows[k], depth_rows[k])
        radius = np.where(inside, np.sqrt(self._gate2 * extent), np.nan)  # the gate ellipse's box
        dets_px = np.concatenate([ideal for _, ideal in seen])
        det_view = np.arange(len(seen)).repeat([len(ideal) for _, ideal in seen])
        det_offset = [0]
        for _, ideal in seen:
            det_offset.append(det_offset[-1] + len(ideal))
        row_view = np.arange(len(seen)).repeat(N)
        ri, di, d2 = gate_pairs_mahalanobis(uv, S_inv, radius, dets_px, gate_chi2=self._gate2,
                                            row_group=row_view, col_group=det_view)
        # Confirmed tracks outbid tentative ones: a penalty of one gate width.
        cost = d2 + logdet[ri] + self._gate2 * (tr.status[ri % N] == _TENTATIVE)
        # any constant above every admissible cost; rows outside the image have no pairs anyway
        top = logdet.max()  # finite unless a prediction is undefined (then take the finite ones)
        if not np.isfinite(top):
            top = np.max(logdet, initial=0.0, where=np.isfinite(logdet))
        miss = 2.0 * self._gate2 + max(float(top), 0.0) + 1.0
        mr, md = assign(ri, di, cost, miss_cost=miss, shape=(uv.shape[0], dets_px.shape[0]))
        view_local = mr // N
        track_rows, det_views = mr - view_local * N, np.asarray(seen_views)[view_local]
        track_dets[track_rows, det_views] = md - np.asarray(det_offset)[view_local]
        # Each assigned detection's Mahalanobis² (its update's robust weight) and, for the noise
        # estimate, its innovation and the state's part of its covariance.
        y = dets_px[md] - uv[mr]
        Si = S_inv[mr].reshape(-1, 4)
        y0, y1 = y[:, 0], y[:, 1]
        m2 = Si[:, 0] * y0 * y0 + (Si[:, 1] + Si[:, 2]) * y0 * y1 + Si[:, 3] * y1 * y1
        self._assigned_m2 = _full((N, len(self._cameras)), np.nan)
        self._assigned_m2[track_rows, det_views] = m2
        self._noise_obs = (track_rows, det_views, y, A_all[mr]) if self._noise is not None else None
        self._merged_var = self._merged_blob_variance(ri, di, mr, md, uv, N, dets_px.shape[0], [v for v, _ in seen])
        return track_dets, projections

    def _merged_blob_variance(self, ri, di, mr, md, uv, N: int, n_dets: int, views: list[int]) -> np.ndarray | None:
        """(N, V) extra pixel variance for detections that may be two drones merged into one blob.

        When a detection a track got also lies in the gate of another track that got
        nothing in that view, the blob is likely both drones: its centre is biased by up to
        half their predicted separation, so the owner's update gets that much more variance
        (the other track simply coasts in that view) — this keeps crossing tracks from
        bending toward each other and swapping.
        """
        if mr.size == 0 or ri.size == mr.size:
            return None  # no detection was wanted by a track that went without: nothing merged
        owner = _full(n_dets, -1, dtype=np.int64)
        owner[md] = mr
        got = np.zeros(uv.shape[0], bool)
        got[mr] = True
        contested = (~got[ri]) & (owner[di] >= 0)
        if not _any(contested):
            return None
        wanting, own = ri[contested], owner[di[contested]]
        gap = uv[wanting] - uv[own]
        extra = np.zeros((N, len(self._cameras)))
        np.maximum.at(extra, (own % N, np.asarray(views)[own // N]), 0.25 * (gap * gap).sum(axis=1))
        return extra

    def _update(self, track_dets: np.ndarray, views, projections) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image-space update of every track that got detections; returns NIS, its dof, camera masks.

        One batched iterated-EKF update over all updated tracks: the measurement stacks the
        pixels of every camera that assigned anything this frame, and the cameras a track
        did not get a detection from are masked out (zero Jacobian rows, zero innovation).
        """
        N = track_dets.shape[0]
        nis = _full(N, np.nan)
        dof = np.zeros(N, np.int64)
        got = track_dets >= 0
        masks = got @ self._view_bits  # bit v set: camera v gave a detection
        rows = masks.nonzero()[0]
        if rows.size == 0:
            return nis, dof, masks
        cams = got.any(axis=0).nonzero()[0].tolist()
        ideal_by_view = {v: ideal for v, _, ideal in views}
        every = rows.size == N  # all tracks got detections (the usual frame)
        # The CV filter updates every row: a track with nothing this frame has every entry
        # masked out (zero Jacobian, zero innovation), so its update is exactly the identity,
        # which is cheaper than gathering the others and scattering them back.
        whole = every or self._imm is None
        got_rc = got if whole and len(cams) == got.shape[1] else got[:, cams] if whole else got[rows][:, cams]
        valid = None if _all(got_rc) else got_rc.repeat(2, axis=1)  # None: every entry present
        # (a view a track got nothing from gathers index -1, some detection: ``valid`` masks it)
        z = np.concatenate([ideal_by_view[v][track_dets[:, v] if whole else track_dets[rows, v]] for v in cams], axis=1)
        first = (np.concatenate([projections[v][0] if whole else projections[v][0][rows] for v in cams], axis=1),
                 np.concatenate([projections[v][1] if whole else projections[v][1][rows] for v in cams], axis=1))
        measure = _stacked_projection([self._cameras[v] for v in cams])
        R, isotropic = self._measurement_noise(cams, rows, whole)
        prior = self._tracks
        if self._imm is not None:
            x, P = self._tracks.x.copy(), self._tracks.P.copy()
            tr = self._tracks
            mx, mP, mu = tr.model_x.copy(), tr.model_P.copy(), tr.mode_probs.copy()
            mx[rows], mP[rows], loglik, nis_m = imm.update(mx[rows], mP[rows], z, measure, R, valid=valid,
                                                           iterations=self.config.iekf_iterations)
            # One view does not observe range: a model that fits the bearings by accelerating
            # in depth must not gain weight from it (it would run the range away), so
            # single-view updates leave the mode probabilities at their prediction.
            stereo = got_rc.sum(axis=1) >= 2
            mu[rows] = np.where(stereo[:, None], imm.mode_probabilities(tr.mode_probs[rows], loglik), tr.mode_probs[rows])
            xc, Pc = imm.combine(mx[rows], mP[rows], mu[rows])
            x[rows], P[rows] = xc[:, :6], Pc[:, :6, :6]
            nis[rows] = np.sum(tr.mode_probs[rows] * nis_m, axis=1)  # prediction-weighted NIS
            self._tracks = tr.with_(x=x, P=P, model_x=mx, model_P=mP, mode_probs=mu)
            dof[rows] = 2 * got_rc.sum(axis=1)
        elif self._view_shift is not None:  # images exposed off the frame time: each at its own time
            shift = np.zeros((got_rc.shape[0], len(cams)))
            for k, v in enumerate(cams):
                per_det = self._det_shift.get(v)
                if per_det is not None and per_det.size:
                    idx = track_dets[:, v]
                    shift[:, k] = np.where(idx >= 0, per_det[idx], 0.0)
            x, P, nis = kalman.timed_iterated_update(self._tracks.x, self._tracks.P, z,
                                                     _stacked_point_projection([self._cameras[v] for v in cams]), R,
                                                     shift, valid=valid, iterations=self.config.iekf_iterations)
            if not every:
                nis[masks == 0] = np.nan
            self._tracks = self._tracks.with_(x=x, P=P)
            dof = 2 * got_rc.sum(axis=1)
        else:
            relin_tol = _RELIN_TOL_PX
            if not isotropic:  # whiten: R is diagonal, so z / σ, h / σ, J / σ have noise I (same posterior, NIS)
                relin_tol, z, first, measure, R = _whitened(R, z, first, measure, relin_tol)
            x, P, nis = kalman.iterated_update(self._tracks.x, self._tracks.P, z, measure, R, valid=valid, first=first,
                                               iterations=self.config.iekf_iterations, isotropic_noise=True,
                                               relin_tol=relin_tol)
            if not every:
                nis[masks == 0] = np.nan  # (their identity update's NIS is 0 over no entries)
            self._tracks = self._tracks.with_(x=x, P=P)
            dof = 2 * got_rc.sum(axis=1)
        if self._imm is None:
            self._keep_range_unknown(prior, track_dets, masks, views, projections)
        if self._adaptive:
            q_floor = None
            if self._accel_input:
                q_floor = self._update_acceleration(prior, dof >= 4)
            if every:
                self._adapt_process_noise(rows, nis, dof, missed=None, q_floor=q_floor)
            else:
                self._adapt_process_noise(rows, nis[rows], dof[rows], missed=masks == 0,
                                          q_floor=None if q_floor is None else q_floor[rows])
        return nis, dof, masks

    def _keep_range_unknown(self, prior: TrackTable, track_dets: np.ndarray, masks: np.ndarray, views,
                            projections) -> None:
        """Redo the update of confirmed tracks that exactly one camera updated this frame, with
        their range along that camera's ray held as a consider parameter.

        Bearings of a drone from one static camera leave its range and range rate unobservable
        (the trajectory may be scaled along the rays). An EKF linearised at its own moving
        estimate nevertheless corrects and shrinks them a little every frame, and ends up sure
        of a range it never measured while its mean runs away (the classic bearings-only
        failure). Here the gain along the line of sight ``u`` (position and velocity) is zeroed
        (``kalman.schmidt_update``): the bearings move the track across the ray only, and the
        range uncertainty grows as the prediction says (``_add_line_of_sight_noise``), so the
        second camera's detection, when it comes back, falls in the track's gate."""
        single = (masks != 0) & ((masks & (masks - 1)) == 0) & (prior.status != _TENTATIVE)
        if not _any(single):
            return
        rows = _indices(single)
        # (an isolated one-view frame teaches the EKF next to nothing false about the range: only
        # tracks one camera has held for ``_CONSIDER_AFTER_S`` are redone)
        rows = rows[_seen_span(prior.view_seen_s[rows], self._time) >= _CONSIDER_AFTER_S]
        if rows.size == 0:
            return
        cam = self._view_of_bit(masks[rows])
        ideal_by_view = {v: ideal for v, _, ideal in views}
        n = rows.size
        y, H = np.empty((n, 2)), np.zeros((n, 2, 6))
        var = self._sigma2[cam]
        if self._assigned_m2 is not None:
            var = var * huber_inflation(self._assigned_m2[rows, cam])
        for v in np.unique(cam).tolist():
            sel = cam == v
            r = rows[sel]
            uv, J = projections[v][0][r], projections[v][1][r]
            y[sel] = ideal_by_view[v][track_dets[r, v]] - uv
            H[sel, :, :3] = J
            if self._view_shift is not None:
                H[sel, :, 3:] = J * self._view_shift[v]
        u = prior.x[rows, :3] - self._camera_centres[cam]
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), _MIN_DEPTH_M)
        R = var[:, None, None] * _EYE2
        x_new, P_new = kalman.schmidt_update(prior.x[rows], prior.P[rows], y, H, R, u)
        x, P = self._tracks.x.copy(), self._tracks.P.copy()
        x[rows], P[rows] = x_new, P_new
        self._tracks = self._tracks.with_(x=x, P=P)

    def _measurement_noise(self, cams: list[int], rows: np.ndarray, whole: bool) -> tuple[np.ndarray, bool]:
        """The stacked pixel noise ``R`` of the update over cameras ``cams`` ((m, m) shared, or
        (N', m, m) per track) and whether it is ``σ² I``.

        Each camera's variance is its current estimate; a detection whose innovation lies
        beyond the χ²₂ 99 % point has its variance inflated by ``sqrt(m² / k²)`` (Huber's
        weight: a heavy-tailed detector error moves the track by a bounded amount); a
        detection that may be two drones merged gets half their separation more
        (``_merged_blob_variance``)."""
        m = 2 * len(cams)
        uniform = self._sigma2_uniform
        var = None  # (N', C) per-track variances, when they differ from the cameras'
        m2 = self._assigned_m2
        if m2 is not None:
            m2 = m2[:, cams] if whole else m2[np.ix_(rows, cams)]
            if _any(m2 > HUBER_K2):
                var = huber_inflation(m2) * self._sigma2[cams]
        extra = None if self._merged_var is None else self._merged_var[:, cams] if whole \
            else self._merged_var[np.ix_(rows, cams)]
        if extra is not None and _any(extra > 0):
            var = (self._sigma2[cams] if var is None else var) + extra
        if var is not None:
            return np.repeat(var, 2, axis=1)[:, :, None] * np.eye(m), False
        if uniform is not None:
            return _pixel_noise(m, math.sqrt(uniform)), True
        return np.diag(np.repeat(self._sigma2[cams], 2)), False

    def _refresh_pixel_noise(self, t: float) -> None:
        """Keep this frame's innovations of confirmed tracks for the pixel-noise estimate and,
        every ``_NOISE_REFRESH_S`` of data time, feed what was kept to it and put the new
        per-camera σ² to use in the gates, updates and matcher."""
        if self._noise is None:
            return
        if self._noise_obs is not None:
            rows, views, y, A = self._noise_obs
            # Confirmed tracks only (a tentative one may be clutter). Manoeuvring ones stay in:
            # their larger state part A is in the model, and leaving them out would bias the
            # estimate low (an estimate below the truth raises the NIS, which raises the level).
            keep = self._tracks.status[rows] != _TENTATIVE
            if self._merged_var is not None:
                keep &= self._merged_var[rows, views] <= 0
            if _any(keep):
                self._noise_buffer.append((views[keep], y[keep], A[keep]))
        # (a millisecond of slack: times read back from a file at microsecond precision must
        # refresh on the same frames as the exact ones)
        if self._noise_refresh_s is not None and t - self._noise_refresh_s < _NOISE_REFRESH_S - 1e-3:
            return
        if self._noise_buffer:
            views, y, A = (np.concatenate(parts) for parts in zip(*self._noise_buffer))
            self._noise_buffer = []
            self._noise.observe(t, views, y, A)
            self._set_pixel_variance(self._noise.variance_px2)
        self._noise_refresh_s = t

    def _set_pixel_variance(self, var: np.ndarray) -> None:
        self._sigma2 = np.array(var, np.float64)
        self._sigma2_uniform = float(var[0]) if np.all(var == var[0]) else None
        if self._sigma2_uniform is not None:
            self._R_px = np.eye(2) * self._sigma2_uniform
        self._matcher.set_pixel_sigma(float(np.sqrt(self._sigma2.max())))

    def _view_of_bit(self, masks: np.ndarray) -> np.ndarray:
        """Camera index of each one-bit view mask."""
        if self._bit_table is not None:
            return self._bit_table[masks]
        return np.log2(masks).astype(np.int64)

    @property
    def pixel_sigma_px(self) -> dict[str, float]:
        """Camera name -> the detection noise (px per axis) the tracker uses now (estimated
        with ``pixel_noise="auto"``)."""
        return {name: float(math.sqrt(v)) for name, v in zip(self._names, self._sigma2)}

    def _update_acceleration(self, prior: TrackTable, stereo: np.ndarray) -> np.ndarray:
        """Refresh each track's running acceleration (and turn-rate) estimate; returns (N,)
        the manoeuvre level it implies for every track (a floor for ``q_scale``).

        With the acceleration input ``a_in`` of the prediction, the velocity the update
        settles on changed by ``a_in dt + Δv`` over the frame (``Δv`` the update's velocity
        correction): ``a = a_in + Δv / dt`` is this frame's acceleration sample (m/s², world),
        and under a consistent filter the corrections are independent with covariance
        ``C = (P⁻_vv - P⁺_vv) / dt²``. A stereo update feeds

        * the turn rate (``turn_tau_s > 0``): the evidence ``(hᵀC⁻¹h, hᵀC⁻¹a)``,
          ``h = ẑ × v`` (the predicted ``v``: the updated one holds this very correction; ``C``
          then also counts that velocity's error, ``ω² (ẑ×) P⁻_vv (ẑ×)'``), is added to sums
          faded by ``exp(-dt / turn_tau_s)``; the shrunk rate
          ``ω`` is their weighted least-squares solution (``motion.turn_rate_evidence``);
        * the rest of the acceleration, ``a - ω_in h`` (``ω_in`` the rate of the last input):
          an exponential average of time constant ``accel_tau_s``, ``m ← λ m + (1 - λ) a``,
          ``λ = exp(-dt / τ)``, with noise variance ``var ← λ² var + (1 - λ)² tr C``.

        The next input is ``ω h + shrunk(m)``: a coordinated turn's acceleration turns with
        the velocity instead of lagging behind it, and a far drone's turn is read off its
        well-measured cross-range motion. Frames without a stereo update (one camera: range
        unobserved; or none) feed nothing: ``m`` fades (its noise variance is kept, so its
        input shrinks away faster still) and so do the turn-rate sums, so nothing is
        extrapolated for long along a line of sight nobody measures. The level is
        ``sqrt(1 + κ τ² / σ_a²)`` with ``τ² = max(|m|² - var, 0)`` the remaining acceleration's
        estimated power and ``κ = accel_level_gain``: a turn the input follows does not raise it.
        """
        cfg, tr, dt = self.config, self._tracks, self._dt
        turn = self._turn_input
        # Per-track arithmetic runs on rows, one quantity of every track contiguous: (3, N)
        # vectors and (k, N) covariance entries. Numpy takes several times longer over the
        # strided columns of (N, k) arrays; the stored (N, 3) columns are these rows transposed.
        v = np.ascontiguousarray(tr.x[:, 3:].T)  # (3, N) updated velocity
        m, var = np.ascontiguousarray(tr.accel_mps2.T), tr.accel_var
        post = tr.P.reshape(-1, 36).T[_VV_ENTRIES]  # (4, N) P⁺ entries vv: xx, xy, yy, zz
        if turn:
            info, moment = tr.turn_info, tr.turn_moment
        if dt > 0:
            lam = math.exp(-dt / cfg.accel_tau_s)
            fed = 1.0 if _all(stereo) else stereo.astype(np.float64)  # 1: the usual frame, every track a sample
            v_prior = np.ascontiguousarray(prior.x[:, 3:].T)
            sample = (v - v_prior) * (1.0 / dt) + prior.accel_in_mps2.T  # (3, N) this frame's a, m/s²
            pre = prior.P.reshape(-1, 36).T[_VV_ENTRIES]  # (4, N) P⁻ entries
            dP = pre - post
            noise = np.maximum(dP[0] + dP[2] + dP[3], 0.0) * ((((1.0 - lam) / dt) ** 2) * fed)
            if turn:
                fade = math.exp(-dt / cfg.turn_tau_s)
                # h from the predicted velocity (the updated one holds this very correction); its
                # error makes ω h err by ω (ẑ × δv): that covariance, ω² R₉₀ P⁻_vv R₉₀', adds to
                # the sample's (errors in variables), or a poorly known range velocity would
                # feed a spurious turn through the well-measured cross-range direction
                w_in = tr.turn_rate
                wv = (w_in * w_in) * (dt * dt)
                d_info, d_moment = turn_rate_evidence(v_prior.T, sample.T, dP[0] + wv * pre[2], dP[2] + wv * pre[0],
                                                      dP[1] - wv * pre[1], scale=dt * dt)
                if not isinstance(fed, float):  # rows without a stereo update keep their turn longer
                    fade = np.where(stereo, fade, math.exp(-dt / max(cfg.turn_tau_s, _ONE_VIEW_TURN_TAU_S)))
                info = info * fade + d_info * fed
                moment = moment * fade + d_moment * fed
                sample[0] += w_in * v[1]  # the turn input's part of the sample, w_in (ẑ × v), is not the rest's
                sample[1] -= w_in * v[0]
            # rows without a stereo update get no sample: m only fades, its noise variance is kept
            m = m * lam + sample * ((1.0 - lam) * fed)
            var = var * (1.0 - (1.0 - lam * lam) * fed) + noise
        a_in, a_var, power = shrunk_acceleration(m.T, var, with_power=True)
        if turn:
            w, w_var = shrunk_turn_rate(info, moment, cfg.max_turn_rate_radps)
            a_rows = a_in.T  # (3, N) view
            a_rows[0] -= w * v[1]
            a_rows[1] += w * v[0]
            # error of w (ẑ × v): var(w) |v_h|² + (w² + var(w)) tr P_vhvh, spread over the two horizontal axes
            half_tr = 0.5 * (post[0] + post[2])  # (P_vxvx + P_vyvy) / 2
            a_var += w_var * (0.5 * (v[0] * v[0] + v[1] * v[1]) + half_tr) + (w * w) * half_tr
            self._tracks = tr.with_(accel_mps2=m.T, accel_var=var, accel_in_mps2=a_in, accel_in_var=a_var,
                                    turn_info=info, turn_moment=moment, turn_rate=w)
        else:
            self._tracks = tr.with_(accel_mps2=m.T, accel_var=var, accel_in_mps2=a_in, accel_in_var=a_var)
        # (a track without a stereo update this frame keeps its level: see _adapt_process_noise)
        return np.sqrt(1.0 + (cfg.accel_level_gain / cfg.accel_std_mps2**2) * power)

    def _adapt_process_noise(self, rows: np.ndarray, nis: np.ndarray, dof: np.ndarray, *, missed: np.ndarray | None,
                             q_floor: np.ndarray | None = None) -> None:
        """Adjustable process noise (Bar-Shalom, Li & Kirubarajan 2001, §11.2): a track whose
        normalised innovation is well above its expectation is manoeuvring, so its white
        acceleration level goes up (up to ``adaptive_max_scale`` × the base); calm frames let
        it decay back to the base, but not below ``q_floor`` (len(rows),), the level its
        acceleration estimate implies. One scalar per track keeps the filter a plain CV
        filter (the prediction uses the calm level while a single camera updates the track)."""
        cfg = self.config
        hot = nis > cfg.adaptive_nis_factor * dof
        # (only after a stereo hit: a track kept alive by one camera has no range to lose)
        confirmed_miss = None if missed is None else \
            missed & (self._tracks.status != _TENTATIVE) & ((self._tracks.hits & 1) == 1)
        missing = confirmed_miss is not None and _any(confirmed_miss)
        raised = q_floor is not None and _any(q_floor > 1.0)
        if not _any(hot) and not missing and not raised and self._tracks.q_scale.max(initial=1.0) <= 1.0:
            return  # all calm: nothing to raise or decay
        every = rows.size == len(self._tracks)  # (then ``missed`` is None: every track was updated)
        q = self._tracks.q_scale if every else self._tracks.q_scale[rows]
        q = np.where(hot, np.minimum(q * 1.5, cfg.adaptive_max_scale), np.maximum(q * 0.95, 1.0))
        if raised:
            q = np.minimum(np.maximum(q, q_floor), cfg.adaptive_max_scale)
        if not every:
            q_rows, q = q, self._tracks.q_scale.copy()
            q[rows] = q_rows
        if missing:
            # A confirmed track that found nothing in its gate may have started a manoeuvre the
            # gate was too tight for: open it fully for the next frame (it decays back if calm).
            q[confirmed_miss] = cfg.adaptive_max_scale
        self._tracks = self._tracks.with_(q_scale=q)

    def _merge_split_views(self, track_dets: np.ndarray, views, projections) -> "_SplitMerge":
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
        single_now = got.sum(axis=1) == 1
        streak = np.where(single_now, self._tracks.single_streak + 1, 0)
        self._tracks = self._tracks.with_(single_streak=streak)
        # A ghost's lost view stays lost; a real drone's miss rarely lasts two frames.
        single = single_now & (streak >= _SPLIT_STREAK_FRAMES)
        merge = _SplitMerge(update_dets=track_dets, rows=[], pairs=[], positions=[], covariances=[],
                            delete=np.zeros(N, bool), partner=_full(N, -1, np.int64))
        if N < 2 or single.sum() < 2:
            return merge
        ideal_by_view = {v: ideal for v, _, ideal in views}
        dets = track_dets.copy()
        for a, b, F in self._matcher.pairs:
            if a not in projections or b not in projections:
                continue
            A = _indices(single & got[:, a] & projections[b][2] & ~merge.delete)
            B = _indices(single & got[:, b] & projections[a][2] & ~merge.delete)
            if A.size == 0 or B.size == 0:
                continue
            ia, ib, X, cov = self._matcher.pair_up(a, b, F, ideal_by_view[a][track_dets[A, a]], ideal_by_view[b][track_dets[B, b]])
            for k in range(ia.size):
                ta, tb = A[ia[k]], B[ib[k]]
                fits = [r for r in (ta, tb) if self._point_fits(r, X[k], cov[k])]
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

    def _restore_stereo(self, merge: _SplitMerge, views, projections, t: float) -> None:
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
        tr = self._tracks
        seen, self._restore_seen = self._restore_seen, {}
        # the rarest condition first: most frames end here. A raised manoeuvre level says the
        # range may have drifted; soon after the loss only (a long one-view stretch's stale range
        # is ``_take_over_one_view``'s case)
        span = tr.single_streak * self._dt
        lone = (tr.q_scale > _RESTORE_MANOEUVRE * self.config.adaptive_max_scale) & (span <= _RESTORE_MAX_ONE_VIEW_S) \
            & (tr.single_streak >= _RESTORE_STREAK_FRAMES)
        if not _any(lone):
            return
        base = merge.assigned_dets if merge.assigned_dets is not None else merge.update_dets
        got = base >= 0
        lone &= (got.sum(axis=1) == 1) & (tr.status != _TENTATIVE) & ~merge.delete
        if merge.rows:
            lone[np.asarray(merge.rows)] = False
        if not _any(lone):
            return
        ideal_by_view = {v: ideal for v, _, ideal in views}
        size_by_view = {v: _box_size(dets.sizes_px) for v, dets, _ in views}
        base = base.copy()
        restored: list[int] = []
        for a, b, F in self._matcher.pairs:
            for held, other in ((a, b), (b, a)):
                if held not in projections or other not in projections:
                    continue
                R = (lone & got[:, held] & projections[other][2]).nonzero()[0]
                if R.size == 0:
                    continue
                free = self._free(base[:, other], len(ideal_by_view[other]))
                if free.size == 0:
                    continue
                mine = ideal_by_view[held][base[R, held]]
                theirs = ideal_by_view[other][free]
                pa, pb = (mine, theirs) if held == a else (theirs, mine)
                if not _any(epipolar_distances(F, pa, pb) < self._matcher.epipolar_gate_px):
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
                    self._restore_seen[track_id] = (t, X[k], cov[k])
                    if before is None or not self._same_point(before, (t, X[k], cov[k])):
                        continue
                    # an unmodelled 2 g held over the one-view streak: where a drone that
                    # manoeuvred out of its gate may be
                    span = float(tr.single_streak[r]) * self._dt
                    if not self._point_fits(r, X[k], cov[k], slack_m=0.5 * _MANOEUVRE_MPS2 * span * span):
                        continue  # repeats, but where the drone cannot have gone: another object
                    base[r, other] = dets[k]
                    lone[r] = False
                    restored.append(r)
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
        if not 0.0 < t1 - t0 <= _RESTORE_MAX_GAP_SECS:
            return False
        reach = self.config.max_speed_mps * (t1 - t0) + 3.0 * np.sqrt(np.trace(C0) + np.trace(C1))
        return float(np.linalg.norm(X1 - X0)) <= reach

    def _point_fits(self, row: int, position: np.ndarray, covariance: np.ndarray, *, slack_m: float = 0.0) -> bool:
        """Whether a triangulated point lies inside the 3D gate of track ``row``'s prediction,
        widened isotropically by ``slack_m`` (std, m) for motion the model did not expect."""
        diff = self._tracks.x[row, :3] - position
        S = self._tracks.P[row, :3, :3] + covariance
        if slack_m > 0:
            S = S + np.eye(3) * slack_m * slack_m
        return float(diff @ np.linalg.solve(S, diff)) < self._gate3

    def _apply_merge(self, merge: "_SplitMerge", masks: np.ndarray, frame: int, t: float, events) -> np.ndarray:
        if not merge.rows:
            return masks
        rows = np.asarray(merge.rows)
        x, P = self._tracks.x.copy(), self._tracks.P.copy()
        x[rows, :3] = np.asarray(merge.positions)
        restarted = rows[~np.isin(rows, merge.restored)]  # a restored track keeps its velocity
        x[restarted, 3:] = 0.0
        P[rows] = 0.0
        P[rows, :3, :3] = np.asarray(merge.covariances)
        P[rows, 3:, 3:] = np.eye(3) * self.config.init_speed_std_mps**2
        forget = {k: getattr(self._tracks, k).copy() for k in _MOTION_COLUMNS}
        for column in forget.values():
            column[rows] = 0.0  # a restart forgets the old (wrong) track's motion
        self._tracks = self._tracks.with_(x=x, P=P, **forget)
        if self._imm is not None:
            cols = self._new_models(x[rows], P[rows])
            self._tracks = self._tracks.with_(**{k: _set_rows(getattr(self._tracks, k), rows, v) for k, v in cols.items()})
        masks = masks.copy()
        for r, (a, b) in zip(rows, merge.pairs):
            masks[r] = (1 << a) | (1 << b)
        for d in _indices(merge.delete):
            why = f"split view: its detection pairs with track {int(self._tracks.ids[merge.partner[d]])}'s"
            events.append(self._removal_event(d, why, t, frame))
        return masks

    def _lifecycle(self, frame: int, t: float, masks: np.ndarray, force_delete: np.ndarray) -> list[TrackEvent]:
        cfg = self.config
        tr = self._tracks
        events: list[TrackEvent] = []
        updated = masks > 0
        every = _all(updated)  # the usual frame: no coasting, no one times out
        # A stereo hit: updated now, and by two or more cameras within ``_MULTIVIEW_WINDOW_S``
        # (unsynchronised cameras rarely deliver in the same frame; their views of one drone
        # still arrive within a frame interval of each other).
        # Only in frames that show the rig is unsynchronised (images exposed off the frame time,
        # or cameras missing from the frame): a synchronised rig counts per frame.
        got = ((masks[:, None] >> self._view_index) & 1).astype(bool)
        seen = np.where(got, t, tr.view_seen_s)
        tentative = tr.status == _TENTATIVE
        if self._view_shift is not None or not _all(self._delivered):
            stereo = updated & (np.count_nonzero(seen >= t - _MULTIVIEW_WINDOW_S, axis=1) >= 2)
        else:
            stereo = _popcount(masks) >= 2
        window = (1 << cfg.confirm_window) - 1
        hits = ((tr.hits << 1) | stereo) & window
        n_frames = tr.n_frames + 1
        N = len(tr)
        was_confirmed = tr.status == _CONFIRMED
        if every:
            last, since = _full(N, t), np.zeros(N)
        else:
            last = np.where(updated, t, tr.last_update_s)
            since = t - last
        if _any(tentative):
            status = tr.status.copy()
            confirm = tentative & (_popcount(hits) >= cfg.confirm_hits) & ~force_delete
            if every:
                drop_tentative = tentative & ~confirm & ~force_delete & (n_frames >= cfg.confirm_window)
                status[~tentative | confirm] = _CONFIRMED
                retire = np.zeros(N, bool)
            else:
                drop_tentative = tentative & ~confirm & ~force_delete & ((n_frames >= cfg.confirm_window)
                                                                         | (since > cfg.tentative_max_coast_secs))
                confirmed_like = ~tentative | confirm
                status[confirmed_like & updated] = _CONFIRMED
                status[confirmed_like & ~updated] = _COASTING
                retire = confirmed_like & (since > cfg.max_coast_secs) & ~force_delete
            shelve = force_delete & ~tentative  # confirmed tracks a split-view merge removes stay re-acquirable
        else:  # most frames: no tentative track to confirm or drop
            confirm, drop_tentative, shelve = np.zeros(N, bool), np.zeros(N, bool), force_delete
            if every:
                status = tr.status if np.count_nonzero(was_confirmed) == N else _full(N, _CONFIRMED, np.int8)
                retire = np.zeros(N, bool)
            else:
                status = _STATUS_OF_UPDATED[updated.view(np.int8)]
                retire = (since > cfg.max_coast_secs) & ~force_delete
        implausible = ~force_delete & self._implausible(tr)
        if _any(implausible):
            for i in _indices(implausible):
                events.append(TrackEvent(t, frame, int(tr.ids[i]), "deleted",
                                         f"implausible: faster than {cfg.max_speed_mps:g} m/s or beyond {cfg.max_range_m:g} m"))
            force_delete = force_delete | implausible
            retire &= ~implausible
            drop_tentative &= ~implausible
        started_coasting = was_confirmed & ~updated & ~retire
        if not every and _any(started_coasting):
            for i in _indices(started_coasting):
                events.append(TrackEvent(t, frame, int(tr.ids[i]), "coasting", "no detection in any camera"))
        if _any(drop_tentative):
            for i in _indices(drop_tentative):
                why = "not confirmed in time" if since[i] <= cfg.tentative_max_coast_secs else "lost before confirmation"
                events.append(TrackEvent(t, frame, int(tr.ids[i]), "deleted", why))
        tr = tr.with_(status=status, hits=hits, n_frames=n_frames, last_update_s=last, view_seen_s=seen,
                      last_views=masks if every else np.where(updated, masks, tr.last_views))
        if not every and _any(retire):
            self._retire(tr.select(retire), t, frame, events)
        if _any(shelve):
            self._shelve(tr.select(shelve), t)
        alive = ~(drop_tentative | retire | force_delete)
        self._alive_rows = alive.nonzero()[0]
        self._tracks = tr if _all(alive) else tr.select(alive)
        new_confirmed = confirm[alive]
        if _any(new_confirmed):
            events += self._confirm(new_confirmed.nonzero()[0], t, frame)
        self._expire_dormant(t, frame, events)
        return events

    def _implausible(self, tr: TrackTable) -> np.ndarray:
        """(N,) tracks moving faster than a drone can, or gone beyond the admissible range."""
        c = self._matcher.centre
        bound = np.abs(tr.x).max(axis=0, initial=0.0)  # the usual frame: every track far inside both limits
        if (3.0 * float(bound[3:] @ bound[3:]) <= self.config.max_speed_mps**2
                and math.sqrt(3.0 * float(bound[:3] @ bound[:3])) + math.sqrt(float(c @ c)) <= self.config.max_range_m):
            return np.zeros(len(tr), bool)
        sq = np.square(tr.x) @ _POS_VEL_NORMS  # (N, 2): |p|², |v|²
        range2 = sq[:, 0] - 2.0 * (tr.x[:, :3] @ c) + float(c @ c)  # |p - c|²
        return (sq[:, 1] > self.config.max_speed_mps**2) | (range2 > self.config.max_range_m**2)

    def _retire_stale(self, frame: int, t: float, events: list[TrackEvent]) -> None:
        """Retire tracks unobserved for longer than their coast limit *before* association, so
        a long-lost track with a grown covariance cannot claim a new drone's detections."""
        tr = self._tracks
        if len(tr) == 0:
            return
        since = t - tr.last_update_s
        if since.max() <= min(self.config.max_coast_secs, self.config.tentative_max_coast_secs):
            return
        tentative = tr.status == _TENTATIVE
        stale_confirmed = ~tentative & (since > self.config.max_coast_secs)
        stale_tentative = tentative & (since > self.config.tentative_max_coast_secs)
        if not (_any(stale_confirmed) or _any(stale_tentative)):
            return
        for i in _indices(stale_tentative):
            events.append(TrackEvent(t, frame, int(tr.ids[i]), "deleted", "lost before confirmation"))
        if _any(stale_confirmed):
            self._retire(tr.select(stale_confirmed), t, frame, events)
        self._tracks = tr.select(~(stale_confirmed | stale_tentative))

    def _ghost_heirs(self, positions: np.ndarray, owners: np.ndarray, removed: np.ndarray) -> dict[int, int]:
        """{new pair k: ID} of the confirmed tracks removed as ghosts whose detections the new
        pairs ``positions (n, 3)`` take (``owners (n, V)``: their rows, -1 none). A shared
        detection links a ghost to a new pair; the links within ``_GHOST_HEIR_MAX_DIST_M`` are
        resolved one to one by least total distance, and a ghost keeps its heir only when that
        one is clearly the nearer: when a crossed pairing is undone soon after it was made, a
        ghost's state still sits near its own drone, whose new track takes the old ID."""
        tr = self._tracks
        k, v = np.nonzero(owners >= 0)
        if k.size == 0:
            return {}
        rows = owners[k, v]
        ok = removed[rows] & (tr.status[rows] != _TENTATIVE)
        k, rows = k[ok], rows[ok]
        if k.size == 0:
            return {}
        dist = np.linalg.norm(positions[k] - tr.x[rows, :3], axis=1)
        cap = min(self.config.reacquire_max_dist_m, _GHOST_HEIR_MAX_DIST_M)
        mk, mr = assign(k, rows, dist, miss_cost=cap)
        heirs = {}
        for a, b in zip(mk, mr):
            # only a clear heir: at least twice nearer than any other new pair the ghost links to
            # (two drones at one range leave their ghosts about as near to either)
            mine = dist[(k == a) & (rows == b)].min()
            others = dist[(rows == b) & (k != a)]
            if others.size == 0 or mine <= _HEIR_RATIO * others.min():
                heirs[int(a)] = int(tr.ids[b])
        return heirs

    def _removal_event(self, row: int, why: str, t: float, frame: int) -> TrackEvent:
        """The event of a track removed as a ghost (split view, pairing swap): a confirmed one
        is ``lost`` and stays re-acquirable (see ``_shelve``), a tentative one is ``deleted``."""
        tid = int(self._tracks.ids[row])
        if self._tracks.status[row] != _TENTATIVE and self.config.reacquire_secs > 0:
            return TrackEvent(t, frame, tid, "lost", f"{why}; re-acquirable for {self.config.reacquire_secs:g} s")
        return TrackEvent(t, frame, tid, "deleted", why)

    def _shelve(self, removed: TrackTable, t: float) -> None:
        """Keep confirmed tracks re-acquirable (dormant, their states as of ``t``): retired
        ones, and ones removed as ghosts.

        A merged blob or a crossing can make a real drone's track look like a ghost for a
        frame; its drone then gets a new track, which takes the old ID back when it is where
        the old track could have gone (``_reacquire``) or is its clear heir (``_ghost_heirs``).
        A true ghost sits where no drone is, so nothing re-acquires it and it expires with
        the other dormant tracks."""
        if self.config.reacquire_secs > 0 and len(removed):
            self._dormant = self._dormant.concat(removed)
            self._dormant_state_s = np.concatenate([self._dormant_state_s, _full(len(removed), t)])

    def _retire(self, retired: TrackTable, t: float, frame: int, events: list[TrackEvent]) -> None:
        for i in range(len(retired)):
            events.append(TrackEvent(t, frame, int(retired.ids[i]), "lost",
                                     f"unobserved for {self.config.max_coast_secs:g} s; re-acquirable for "
                                     f"{self.config.reacquire_secs:g} s"))
        if self.config.reacquire_secs > 0:
            self._shelve(retired, t)
        else:
            for i in range(len(retired)):
                events.append(TrackEvent(t, frame, int(retired.ids[i]), "deleted", "unobserved too long"))

    def _expire_dormant(self, t: float, frame: int, events: list[TrackEvent]) -> None:
        if len(self._dormant) == 0:
            return
        expired = t - self._dormant.last_update_s > self.config.max_coast_secs + self.config.reacquire_secs
        if not _any(expired):
            return
        for i in _indices(expired):
            events.append(TrackEvent(t, frame, int(self._dormant.ids[i]), "deleted", "not re-acquired"))
        self._dormant = self._dormant.select(~expired)
        self._dormant_state_s = self._dormant_state_s[~expired]
        if self._heir_of:  # heirs of IDs that are gone no longer inherit anything
            alive = set(self._dormant.ids.tolist())
            self._heir_of = {k: v for k, v in self._heir_of.items() if v in alive}

    def _confirm(self, rows: np.ndarray, t: float, frame: int) -> list[TrackEvent]:
        """Confirm tentative tracks; hand a retired track's ID to one that continues it."""
        events = []
        reacquired = self._reclaim_heirs(rows)
        rest = np.array([r for r in rows if int(r) not in reacquired], dtype=np.int64)
        reacquired.update(self._reacquire(rest, t))
        taken_over, coasting_rows = self._take_over_coasting(np.array([r for r in rows if int(r) not in reacquired],
                                                                      dtype=np.int64), t)
        reacquired.update(taken_over)
        taken_one, one_view_rows = self._take_over_one_view(
            np.array([r for r in rows if int(r) not in reacquired], dtype=np.int64), coasting_rows)
        reacquired.update(taken_one)
        coasting_rows = np.concatenate([coasting_rows, one_view_rows]).astype(np.int64)
        ids = self._tracks.ids.copy()
        for r in rows:
            old = reacquired.get(int(r))
            if old is None:
                events.append(TrackEvent(t, frame, int(ids[r]), "confirmed", "stereo hits"))
            else:
                events.append(TrackEvent(t, frame, old, "reacquired", f"continues as track {old} (was tentative {ids[r]})"))
                ids[r] = old
        self._tracks = self._tracks.with_(ids=ids)
        if coasting_rows.size:  # the coasting tracks whose IDs moved on
            keep = np.ones(len(self._tracks), bool)
            keep[coasting_rows] = False
            self._tracks = self._tracks.select(keep)
            self._alive_rows = self._alive_rows[keep]
        return events

    def _take_over_one_view(self, rows: np.ndarray, taken: np.ndarray) -> tuple[dict[int, int], np.ndarray]:
        """Hand the ID of a confirmed track that one camera alone has followed for a while to a
        newly confirmed multi-view track on that camera's ray.

        During a one-view stretch a track's range is dead-reckoned: its bearing stays right,
        its range drifts with every unmodelled turn. When the other cameras see the drone again
        their detections may lie outside its gates and start a new track, while the old one
        keeps the one camera's bearing. The two are the same drone when the new track's
        position, seen from the old track's camera, lies in the old track's bearing gate
        (χ²₂ on both covariances and that camera's pixel noise) and its distance along the
        ray is within reach of the stale range (an unmodelled 2 g over the one-view span,
        plus 3 σ). Then the new track takes the old ID (one to one, nearest bearing first) and
        the old one is removed."""
        tr = self._tracks
        if rows.size == 0:
            return {}, np.zeros(0, np.int64)
        views = tr.last_views
        span = _one_view_span(tr, self._time)
        old = (tr.status != _TENTATIVE) & (views != 0) & ((views & (views - 1)) == 0) \
            & (span >= _RESTORE_MAX_GAP_SECS)
        old[rows] = False
        old[taken] = False
        cand = _indices(old)
        if cand.size == 0:
            return {}, np.zeros(0, np.int64)
        ri, ci, cost = [], [], []
        for c in cand.tolist():
            v = int(np.log2(views[c]))
            cam = self._cameras[v]
            uv_old, J_old, _ = cam.project_ideal_jacobian(tr.x[c:c + 1, :3])
            uv_new, J_new, _ = cam.project_ideal_jacobian(tr.x[rows, :3])
            S = J_new @ (tr.P[rows, :3, :3] + tr.P[c, :3, :3][None]) @ J_new.swapaxes(1, 2) \
                + np.eye(2) * (2.0 * self._sigma2[v])
            d = uv_new - uv_old
            d2 = np.einsum("ki,kij,kj->k", d, np.linalg.inv(S), d)
            centre = self._camera_centres[v]
            along = np.linalg.norm(tr.x[rows, :3] - centre, axis=1) - np.linalg.norm(tr.x[c, :3] - centre)
            reach = 0.5 * _MANOEUVRE_MPS2 * span[c] ** 2 + 3.0 * math.sqrt(float(np.trace(tr.P[c, :3, :3])))
            # a new track without a view in the old track's camera cannot be another drone that
            # camera sees on the same ray (it would hold its own detection there): the stale
            # range may then be off by any amount
            elsewhere = (tr.last_views[rows] & (1 << v)) == 0
            ok = (d2 < self._gate2) & ((np.abs(along) <= reach) | elsewhere)
            for k in _indices(ok).tolist():
                ri.append(k)
                ci.append(c)
                cost.append(d2[k])
        if not ri:
            return {}, np.zeros(0, np.int64)
        mr, mc = assign(np.asarray(ri), np.asarray(ci), np.asarray(cost), miss_cost=self._gate2)
        return {int(rows[a]): int(tr.ids[b]) for a, b in zip(mr, mc)}, np.asarray(mc, np.int64)

    def _take_over_coasting(self, rows: np.ndarray, t: float) -> tuple[dict[int, int], np.ndarray]:
        """Hand the ID of a coasting track to a newly confirmed track that continues it.

        A manoeuvre sharper than the motion model lets the drone leave its track's gate; a
        new track then starts on its detections while the old one coasts. If the new track
        sits where the old one could have gone — its gate widened by an unmodelled 2 g over
        the coasting time — it is the same drone and keeps the old ID.
        """
        tr = self._tracks
        coasting = _indices(tr.status == _COASTING)
        if rows.size == 0 or coasting.size == 0:
            return {}, np.zeros(0, np.int64)
        gap = t - tr.last_update_s[coasting]
        pos_slack, vel_slack = 0.5 * _MANOEUVRE_MPS2 * gap**2, _MANOEUVRE_MPS2 * gap
        slack = np.zeros((coasting.size, 6, 6))
        slack[:, [0, 1, 2], [0, 1, 2]] = (pos_slack**2)[:, None]
        slack[:, [3, 4, 5], [3, 4, 5]] = (vel_slack**2)[:, None]
        diff = tr.x[rows][:, None, :] - tr.x[coasting][None, :, :]
        S = tr.P[rows][:, None] + (tr.P[coasting] + slack)[None, :]
        d2 = np.einsum("abi,abi->ab", diff, np.linalg.solve(S, diff[..., None])[..., 0])
        dist = np.linalg.norm(diff[..., :3], axis=2)
        r, c = np.nonzero((d2 < self._gate6) & (dist < self.config.reacquire_max_dist_m))
        mr, mc = assign(r, c, d2[r, c], miss_cost=self._gate6)
        return {int(rows[a]): int(tr.ids[coasting[b]]) for a, b in zip(mr, mc)}, coasting[mc]

    def _reclaim_heirs(self, rows: np.ndarray) -> dict[int, int]:
        """{row: old ID} for newly confirmed tracks born as heirs of a removed ghost (see
        ``_ghost_heirs``) whose ID is still dormant; those dormant entries are used up."""
        if not self._heir_of or rows.size == 0:
            return {}
        dm_ids = self._dormant.ids
        out = {}
        for r in rows:
            old = self._heir_of.pop(int(self._tracks.ids[r]), None)
            if old is not None and _any(dm_ids == old) and old not in out.values():
                out[int(r)] = old
        if out:
            keep = ~np.isin(dm_ids, list(out.values()))
            self._dormant = self._dormant.select(keep)
            self._dormant_state_s = self._dormant_state_s[keep]
        return out

    def _reacquire(self, rows: np.ndarray, t: float) -> dict[int, int]:
        dm = self._dormant
        if len(dm) == 0 or rows.size == 0:
            return {}
        x_d, P_d = np.empty_like(dm.x), np.empty_like(dm.P)
        for k in range(len(dm)):  # each dormant track has its own gap
            dt = t - self._dormant_state_s[k]
            x_d[k:k + 1], P_d[k:k + 1] = kalman.predict(dm.x[k:k + 1], dm.P[k:k + 1], cv_transition(dt),
                                                        cv_process_noise(dt, self._unseen_accel_mps2))
            x_d[k] = _turning_mean(dm.x[k], float(dm.turn_rate[k]), dt)  # a turning drone keeps turning
        new = self._tracks.select(rows)
        diff = new.x[:, None, :] - x_d[None, :, :]  # (n_new, n_dormant, 6)
        S = new.P[:, None] + P_d[None, :]
        d2 = np.einsum("abi,abi->ab", diff, np.linalg.solve(S, diff[..., None])[..., 0])
        dist = np.linalg.norm(diff[..., :3], axis=2)
        r, c = np.nonzero((d2 < self._gate6) & (dist < self.config.reacquire_max_dist_m))
        mr, mc = assign(r, c, d2[r, c], miss_cost=self._gate6)
        result = {int(rows[a]): int(dm.ids[b]) for a, b in zip(mr, mc)}
        rest = np.setdiff1d(np.arange(len(dm)), mc)
        self._dormant = dm.select(rest)
        self._dormant_state_s = self._dormant_state_s[rest]
        return result

    def _leftovers(self, views, track_dets: np.ndarray) -> list[np.ndarray | None]:
        """Per rig view: indices of detections no track took (None: camera absent this frame)."""
        out: list[np.ndarray | None] = [None] * len(self._cameras)
        for v, dets, _ in views:
            taken = np.zeros(len(dets), bool)
            col = track_dets[:, v]
            taken[col[col >= 0]] = True
            out[v] = (~taken).nonzero()[0]
        return out

    def _two_view_holders(self, assigned: np.ndarray, projections, views, alive: np.ndarray) -> np.ndarray:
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
        streak = np.where(short, self._pre_streak + 1, 0)
        is_alive = np.zeros(N, bool)
        is_alive[alive] = True
        self._tracks = self._tracks.with_(short_streak=streak[alive])
        # A real drone misses one camera now and then; a ghost lacks its third view for good.
        return is_alive & short & (streak >= _GHOST_STREAK_FRAMES) & (self._pre_status == _CONFIRMED)

    def _swap_suspects(self, assigned: np.ndarray, views, alive: np.ndarray,
                       projections) -> tuple[np.ndarray, np.ndarray | None]:
        """(N,) rows (pre-lifecycle) of live two-view tracks whose pairing-swap CUSUM
        (``tracker.swap``) crossed its threshold this frame, and the post-lifecycle rows among
        them whose evidence was their boxes' disagreement with their range (None: none);
        updates every live track's score.

        Only frames with exactly two cameras: with a third, ``_two_view_holders`` covers
        ghosts. Cost per frame: epipolar distances of the two-view tracks to the leftovers
        (N × a few) and of the young tracks to all (N_young × N, start-up only); nothing
        when neither applies and no score is pending.
        """
        N = assigned.shape[0]
        out = np.zeros(N, bool)
        size_rows = None  # post-lifecycle rows the box-size evidence flagged
        score = self._pre_swap
        delivered = [(v, dets, ideal) for v, dets, ideal in views if len(dets)]
        has_free = has_young = has_sizes = False
        # Crossed pairings are made when tracks are born, and caught within a few frames of
        # confirmation: only young confirmed tracks are probed (tentative ones are mostly
        # clutter, and die or confirm soon), so a settled swarm pays nothing here.
        confirmed = self._pre_status == _CONFIRMED
        young_rows = (self._pre_n_frames <= _SWAP_YOUNG_FRAMES) & confirmed
        if N and len(views) == 2 and len(delivered) == 2:
            (a, dets_a, ideal_a), (b, dets_b, ideal_b) = delivered
            has_young = _any(young_rows)
            if has_young:
                free_a, free_b = self._free(assigned[:, a], len(dets_a)), self._free(assigned[:, b], len(dets_b))
                has_free = free_a.size > 0 and free_b.size > 0
            has_sizes = self._size_cue
        pending = _any(score)  # scores to decay or raise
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
                num, den = (box_a[:, 0] * box_a[:, 1]) * (za * za), (box_b[:, 0] * box_b[:, 1]) * (zb * zb)
                lim = self._size_q_limit
                if not (has_young or pending) and not _any((num > den * lim) | (num * lim < den)):
                    return out, None  # the usual frame: every pair's boxes agree with its range, no score to keep
                cost = self._matcher.size_cost_of_depths(np.sqrt(box_a[:, 0] * box_a[:, 1]),
                                                         np.sqrt(box_b[:, 0] * box_b[:, 1]), za, zb)
                size_llr = np.where(confirmed[rows], 0.5 * cost, 0.0)
        new = np.maximum(score - SWAP_DRIFT, 0.0)
        if probing and rows.size:
            size_a, size_b = _box_size(dets_a.sizes_px), _box_size(dets_b.sizes_px)
            post = np.zeros(N, np.int64)
            post[alive] = np.arange(alive.size)
            F, sig, g2 = self._pair_F[(a, b)], self._matcher.epipolar_sigma_px, self._matcher.epipolar_gate2
            llr, found = np.zeros(rows.size), np.zeros(rows.size, bool)
            if has_free:
                def admissible_ab(n, k):
                    return self._matcher.admissible_pairs(a, b, ideal_a[ha[n]], ideal_b[free_b[k]], size_a[ha[n]],
                                                          size_b[free_b[k]])

                def admissible_ba(n, k):
                    return self._matcher.admissible_pairs(a, b, ideal_a[free_a[k]], ideal_b[hb[n]], size_a[free_a[k]],
                                                          size_b[hb[n]])

                probe = _indices(young_rows[rows])
                llr_p, found_p = swap_log_likelihood(F, ideal_a[ha[probe]], ideal_b[hb[probe]], ideal_a[free_a],
                                                     ideal_b[free_b], sigma_d_px=sig, gate2=g2,
                                                     admissible_ab=lambda n, k: admissible_ab(probe[n], k),
                                                     admissible_ba=lambda n, k: admissible_ba(probe[n], k))
                llr[probe], found[probe] = llr_p, found_p
            partner = _full(rows.size, -1, dtype=np.int64)
            young = _indices(self._pre_n_frames[rows] <= _SWAP_YOUNG_FRAMES)
            if young.size:
                def admissible_held(n, m):
                    return self._matcher.admissible_pairs(a, b, ideal_a[ha[n]], ideal_b[hb[m]], size_a[ha[n]], size_b[hb[m]])

                def size_cost_held(n, m):
                    return self._matcher.pair_size_cost(a, b, ideal_a[ha[n]], ideal_b[hb[m]], size_a[ha[n]], size_b[hb[m]])

                def own_size_cost(n):  # the held pairs' size costs at their tracks' own positions
                    return self._matcher.size_cost_at(self._tracks.x[post[rows[n]], :3], a, b, size_a[ha[n]],
                                                      size_b[hb[n]])
                llr_x, partner = crossed_tracks_log_likelihood(F, ideal_a[ha], ideal_b[hb], young, sigma_d_px=sig,
                                                               gate2=g2, admissible=admissible_held,
                                                               size_cost=size_cost_held if self._size_cue else None,
                                                               own_size_cost=own_size_cost)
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
            if by_size is not None and _any(hit & by_size):
                size_rows = post[rows[hit & by_size]]
            new[out] = 0.0  # the evidence is spent on one re-pairing attempt
        self._tracks = self._tracks.with_(swap_score=new[alive])
        return out, size_rows

    @staticmethod
    def _free(col: np.ndarray, n_dets: int) -> np.ndarray:
        """Indices of one view's detections that no track holds (``col``: a column of ``assigned``)."""
        taken = np.zeros(n_dets, bool)
        taken[col[col >= 0]] = True
        return (~taken).nonzero()[0]

    @staticmethod
    def _owner_of(idx: np.ndarray, owner_col: np.ndarray, assigned_col: np.ndarray) -> np.ndarray:
        """Post-lifecycle row holding each pooled detection ``idx`` of one view (-1: free)."""
        out = _full(idx.size, -1, dtype=np.int64)
        held = _indices((assigned_col >= 0) & (owner_col >= 0))
        if held.size:
            lookup = dict(zip(assigned_col[held].tolist(), owner_col[held].tolist()))
            out = np.fromiter((lookup.get(int(i), -1) for i in idx), dtype=np.int64, count=idx.size)
        return out

    def _spawn(self, frame: int, t: float, leftovers, contested, views, events, assignments, swap_rows=None,
               size_suspects=None):
        """Start tentative tracks from the pooled detections; returns (candidates, n_born, removed)
        where ``removed`` (post-lifecycle rows) are two-view tracks a three-view drone replaced, or
        (``swap_rows``, post-lifecycle) crossed pairs whose two detections both went to new pairs,
        or (``size_suspects``, post-lifecycle rows) pairs whose boxes disagree with their range
        and one of whose detections went to a new pair."""
        removed = np.zeros(len(self._tracks), bool)
        ideal_by_view = {v: ideal for v, _, ideal in views}
        left_px = [None if idx is None else ideal_by_view[v][idx] for v, idx in enumerate(leftovers)]
        if not self._matcher.may_match(left_px):  # the usual frame: clutter off every epipolar line
            return self._no_candidates, 0, removed
        sizes = {v: dets.sizes_px for v, dets, _ in views}
        left_sizes = [None if idx is None else np.sqrt(sizes[v][idx, 0] * sizes[v][idx, 1])
                      for v, idx in enumerate(leftovers)]
        cand = self._matcher.match(left_px, left_sizes)
        K = cand.positions_world.shape[0]
        if K == 0:
            return cand, 0, removed
        det = cand.det_index
        owners = _full(det.shape, -1, dtype=np.int64)
        for v in range(det.shape[1]):
            hit = det[:, v] >= 0
            if contested[v] is not None and _any(hit):
                owners[hit, v] = contested[v][det[hit, v]]
        n_views = (det >= 0).sum(axis=1)
        for k in _indices((owners >= 0).any(axis=1)):
            for r in np.unique(owners[k][owners[k] >= 0]):
                if self._point_fits(int(r), cand.positions_world[k], cand.covariances[k]):
                    owners[k][owners[k] == r] = -2  # the holder's own drone: not a replacement
        steals = (owners != -1).any(axis=1) & ~(owners == -2).any(axis=1)
        owners[owners == -2] = -1
        uses_held = (owners >= 0).any(axis=1)
        # A swap suspect's detections may go to two-view pairs: re-pairing them is the test.
        swap_steal = np.zeros(K, bool)
        if swap_rows is not None and _any(swap_rows):
            swap_steal = steals & np.all((owners < 0) | swap_rows[np.maximum(owners, 0)], axis=1)
        keep = ~self._explained(cand.positions_world, cand.covariances, t) \
            & (~uses_held | (steals & ((n_views >= 3) | swap_steal)))
        if _any(swap_steal):
            one_sided = set() if size_suspects is None else set(size_suspects.tolist())
            for r in np.unique(owners[swap_steal & keep][owners[swap_steal & keep] >= 0]):
                users = keep & (owners == r).any(axis=1)
                # one of its detections found no new partner: the pair stands, unless its own boxes
                # disagree with its range (two drones, each seen by one camera, paired: the one
                # whose other view appeared takes its detection back, the other waits for its own)
                if np.count_nonzero(users) < 2 and int(r) not in one_sided:
                    keep &= ~users
        if not _any(keep):
            return cand, 0, removed
        removed[np.unique(owners[keep][owners[keep] >= 0])] = True
        heirs = self._ghost_heirs(cand.positions_world[keep], owners[keep], removed)
        for r in _indices(removed):
            if size_suspects is not None and r in size_suspects:
                why = "ghost: its two views' boxes disagree with its range (two drones paired)"
            elif swap_rows is not None and swap_rows[r]:
                why = "ghost: its stereo pair is two drones crossed (pairing swap)"
            else:
                why = "ghost: two of its views belong to a drone seen by three cameras"
            events.append(self._removal_event(r, why, t, frame))
            for a in assignments.values():
                a[a == self._tracks.ids[r]] = -1
        if _any(removed):
            self._shelve(self._tracks.select(removed & (self._tracks.status != _TENTATIVE)), t)
            self._tracks = self._tracks.select(~removed)
        pos, cov, det = cand.positions_world[keep], cand.covariances[keep], det[keep]
        if self._det_shift:
            cov = self._skew_inflated(pos, cov, det, leftovers)
        n = pos.shape[0]
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        x = np.zeros((n, 6))
        x[:, :3] = pos
        P = np.zeros((n, 6, 6))
        P[:, :3, :3] = cov
        P[:, 3:, 3:] = np.eye(3) * self.config.init_speed_std_mps**2
        self._two_point_velocity(x, P, t)
        born = TrackTable(ids=ids, x=x, P=P, status=_full(n, _TENTATIVE, np.int8),
                          born_s=_full(n, t), last_update_s=_full(n, t), hits=np.ones(n, np.int64),
                          n_frames=np.ones(n, np.int64), short_streak=np.zeros(n, np.int64),
                          single_streak=np.zeros(n, np.int64), q_scale=np.ones(n), swap_score=np.zeros(n),
                          accel_mps2=np.zeros((n, 3)), accel_var=np.zeros(n), accel_in_mps2=np.zeros((n, 3)),
                          accel_in_var=np.zeros(n), turn_info=np.zeros(n), turn_moment=np.zeros(n),
                          turn_rate=np.zeros(n), last_views=np.zeros(n, np.int64),
                          # the pair it was born from counts as its first hit, not as views
                          # later hits may lean on: a ghost pair keeps one real view at most
                          view_seen_s=_full((n, len(self._cameras)), -np.inf),
                          **self._new_models(x, P))
        self._tracks = self._tracks.concat(born)
        for k, old_id in heirs.items():
            self._heir_of[int(ids[k])] = old_id
        for k in range(n):
            events.append(TrackEvent(t, frame, int(ids[k]), "born", f"{int((det[k] >= 0).sum())}-view stereo match"))
            for v in _indices(det[k] >= 0):
                name = self._names[v]
                assignments[name][leftovers[v][det[k, v]]] = ids[k]
        return cand, n, removed

    def _skew_inflated(self, pos: np.ndarray, cov: np.ndarray, det: np.ndarray, leftovers) -> np.ndarray:
        """Triangulation covariances (n, 3, 3) of new pairs whose detections were exposed at
        different times, widened for the drone's unknown motion between them.

        The matcher triangulates as if the views were simultaneous; a drone moving at speed
        ``s`` over a skew ``Δt`` shifts one view by about ``f s Δt / Z`` px, which triangulation
        turns into a range error (amplified by range over baseline). Since a covariance of
        isotropic pixel noise scales with ``σ²``, the pair's covariance is scaled by
        ``(σ² + (f s Δt / Z)²) / σ²``, with ``s = 2 · init_speed_std_mps`` (the new track's own
        velocity prior, at 2 σ)."""
        n, V = det.shape
        times = _full((n, V), np.nan)
        for v in range(V):
            shift = self._det_shift.get(v)
            hit = det[:, v] >= 0
            if not _any(hit):
                continue
            if shift is None:
                times[hit, v] = 0.0
            elif shift.size:
                times[hit, v] = shift[leftovers[v][det[hit, v]]]
        skew = np.nanmax(times, axis=1) - np.nanmin(times, axis=1)
        if not _any(skew > 0):
            return cov
        focal = float(np.mean([c.focal_px for c in self._cameras]))
        depth = np.maximum(np.linalg.norm(pos - self._matcher.centre, axis=1), _MIN_DEPTH_M)
        motion_px = focal * 2.0 * self.config.init_speed_std_mps * skew / depth
        sigma2 = float(self._sigma2.max())
        return cov * (1.0 + motion_px * motion_px / sigma2)[:, None, None]

    def _two_point_velocity(self, x: np.ndarray, P: np.ndarray, t: float) -> None:
        """Start new tracks ``x (n, 6)``, ``P (n, 6, 6)`` (in place) with the velocity of two-point
        differencing where an earlier birth fits.

        A drone faster than the velocity prior (``init_speed_std_mps``) leaves its new track's
        gate before the track is confirmed, and is born again a frame later a few metres on.
        Births of the last ``_TWO_POINT_WINDOW_S`` are kept; a new one within reach of an
        earlier one (``max_speed_mps`` × the interval plus 3 σ of both points; one to one, nearest
        first) starts with their difference quotient as its velocity and that quotient's
        covariance ``(C₁ + C₂) / Δt²`` plus an unmodelled 2 g over the interval."""
        keep_from = t - _TWO_POINT_WINDOW_S
        pos_o, cov_o, t_o = self._recent_births
        live = t_o >= keep_from
        if not np.all(live):
            pos_o, cov_o, t_o = pos_o[live], cov_o[live], t_o[live]
        earlier = t_o < t
        if np.any(earlier) and x.shape[0]:
            po, co, to = pos_o[earlier], cov_o[earlier], t_o[earlier]
            dt = t - to  # (m,)
            diff = x[:, None, :3] - po[None]  # (n, m, 3)
            dist = np.linalg.norm(diff, axis=2)
            spread = np.sqrt(np.trace(P[:, :3, :3], axis1=1, axis2=2)[:, None] + np.trace(co, axis1=1, axis2=2)[None])
            reach = self.config.max_speed_mps * dt[None] + 3.0 * spread
            r, c = np.nonzero(dist <= reach)
            if r.size:
                mr, mc = assign(r, c, dist[r, c] / reach[r, c], miss_cost=1.0)
                for a, b in zip(mr, mc):
                    step = dt[b]
                    x[a, 3:] = diff[a, b] / step
                    slack = (_MANOEUVRE_MPS2 * step) ** 2
                    P[a, 3:, 3:] = (P[a, :3, :3] + co[b]) / (step * step) + np.eye(3) * slack
                    P[a, :3, 3:] = P[a, 3:, :3] = P[a, :3, :3] / step  # the new point's error is in both
        self._recent_births = (np.concatenate([pos_o, x[:, :3]]), np.concatenate([cov_o, P[:, :3, :3]]),
                               np.concatenate([t_o, _full(x.shape[0], t)]))

    def _explained(self, positions: np.ndarray, covariances: np.ndarray, t: float) -> np.ndarray:
        """(K,) True where a candidate lies inside the 3D gate of a track observed this frame.

        Coasting tracks do not count: their covariance has grown, and a drone that really
        is there should get a track rather than wait for them to retire.
        """
        tr = self._tracks
        tr = tr.select(tr.last_update_s >= t) if len(tr) else tr
        K = positions.shape[0]
        if len(tr) == 0:
            return np.zeros(K, bool)
        P_pos = tr.P[:, :3, :3]
        spread = np.sqrt(self._gate3 * (np.trace(P_pos, axis1=1, axis2=2).max() + np.trace(covariances, axis1=1, axis2=2)))
        tree = cKDTree(tr.x[:, :3])
        out = np.zeros(K, bool)
        for k, near in enumerate(tree.query_ball_point(positions, spread)):
            if not near:
                continue
            near = np.asarray(near)
            diff = tr.x[near, :3] - positions[k]
            S = P_pos[near] + covariances[k]
            d2 = np.einsum("ni,ni->n", diff, np.linalg.solve(S, diff[..., None])[..., 0])
            out[k] = bool(np.any(d2 < self._gate3))
        return out

    def _assignment_map(self, views, track_dets: np.ndarray, ids_assigned: np.ndarray, alive: np.ndarray) -> dict[str, np.ndarray]:
        """Camera name -> track ID per detection (-1: none), with IDs as they stand after lifecycle."""
        if alive.size == ids_assigned.size:  # nobody deleted this frame
            final_ids = self._tracks.ids[: alive.size]  # (re-acquisition may have changed some)
        else:
            final_ids = _full(ids_assigned.shape, -1, dtype=np.int64)  # deleted this frame: unassigned
            final_ids[alive] = self._tracks.ids[: alive.size]
        out = {}
        for v, dets, _ in views:
            a = _full(len(dets), -1, dtype=np.int64)
            col = track_dets[:, v]
            got = col >= 0
            a[col[got]] = final_ids[got]
            out[self._names[v]] = a
        return out

    def _measurements(self, views, track_dets: np.ndarray, candidates) -> np.ndarray:
        """Points triangulated this frame from each track's multi-view detections, plus new candidates."""
        ideal_by_view = {v: ideal for v, _, ideal in views}
        N, V = track_dets.shape
        multi = (track_dets >= 0).sum(axis=1) >= 2
        pts = [candidates.positions_world]
        if np.any(multi):
            rows = _indices(multi)
            pixels = _full((rows.size, V, 2), np.nan)
            for v in range(V):
                got = track_dets[rows, v] >= 0
                if np.any(got):
                    pixels[got, v] = ideal_by_view[v][track_dets[rows[got], v]]
            proj = np.stack([c.projection for c in self._cameras])
            X = triangulate(proj, pixels, refine_iters=2)
            pts.append(X[np.all(np.isfinite(X), axis=1)])
        return np.concatenate(pts)


@dataclass
class _SplitMerge:
    """Outcome of ``_merge_split_views`` for one frame (rows index the live tracks)."""

    update_dets: np.ndarray
    rows: list
    pairs: list
    positions: list
    covariances: list
    delete: np.ndarray
    partner: np.ndarray
    assigned_dets: np.ndarray | None = None
    restored: list = field(default_factory=list)  # rows of ``rows`` that got their second view back


def _stacked_projection(cameras):
    """Measurement function for ``kalman.iterated_update``: ideal pixels of all ``cameras`` stacked."""

    def measure(positions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        hs, Js = [], []
        for cam in cameras:
            uv, J, _ = cam.project_ideal_jacobian(positions)
            hs.append(uv)
            Js.append(J)
        return np.concatenate(hs, axis=1), np.concatenate(Js, axis=1)

    return measure


def _one_view_span(tracks: TrackTable, t: float) -> np.ndarray:
    """(N,) seconds since a second camera last updated each track (how long its range has been
    dead-reckoned); inf for one that never had two."""
    return _seen_span(tracks.view_seen_s, t)


def _seen_span(seen: np.ndarray, t: float) -> np.ndarray:
    """:func:`_one_view_span` of per-camera last-update times ``seen (n, V)``."""
    if seen.shape[1] < 2:
        return _full(seen.shape[0], np.inf)
    second = -np.partition(-seen, 1, axis=1)[:, 1]  # the second most recent camera's last update
    return t - second


def _turning_mean(x: np.ndarray, turn_rate_radps: float, dt_s: float) -> np.ndarray:
    """State ``[p, v]`` (6,) predicted ``dt_s`` ahead by a coordinated turn at ``turn_rate_radps``
    about +z (the horizontal velocity turns, the vertical one holds); constant velocity at 0."""
    w = turn_rate_radps
    out = x.copy()
    out[:3] += x[3:] * dt_s
    if abs(w * dt_s) < 1e-9:
        return out
    s, c = math.sin(w * dt_s), math.cos(w * dt_s)
    vx, vy = x[3], x[4]
    out[0] = x[0] + (s * vx - (1.0 - c) * vy) / w
    out[1] = x[1] + ((1.0 - c) * vx + s * vy) / w
    out[3], out[4] = c * vx - s * vy, s * vx + c * vy
    return out


def _whitened(R: np.ndarray, z: np.ndarray, first, measure, relin_tol_px: float):
    """The update's measurement scaled to unit noise: ``R`` diagonal ((m, m) or (N, m, m)) becomes
    ``I``, each entry of ``z``, ``h`` and ``J`` is divided by its noise std. The posterior and the
    NIS are unchanged; the relinearisation tolerance (px) is taken at the noisiest entry."""
    sd = np.sqrt(np.diagonal(R, axis1=-2, axis2=-1))  # (m,) or (N, m)
    w = 1.0 / sd
    h0, J0 = first
    if w.ndim == 1:
        def scaled(positions, rows):
            h, J = measure(positions, rows)
            return h * w, J * w[:, None]
        first_w = (h0 * w, J0 * w[:, None])
    else:
        def scaled(positions, rows):
            h, J = measure(positions, rows)
            return h * w[rows], J * w[rows][..., None]
        first_w = (h0 * w, J0 * w[..., None])
    return relin_tol_px * float(w.min()), z * w, first_w, scaled, _pixel_noise(R.shape[-1], 1.0)


def _stacked_point_projection(cameras):
    """Measurement function for ``kalman.timed_iterated_update``: camera ``k``'s ideal pixel of
    its own point ``points[:, k]``, stacked."""

    def measure(points: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        hs, Js = [], []
        for k, cam in enumerate(cameras):
            uv, J, _ = cam.project_ideal_jacobian(points[:, k])
            hs.append(uv)
            Js.append(J)
        return np.concatenate(hs, axis=1), np.concatenate(Js, axis=1)

    return measure


def _gating_inverse_2x2(S: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse, log-determinant and the larger diagonal entry of SPD 2×2 matrices (N, 2, 2).

    The ellipse ``ν' S⁻¹ ν <= g`` spans ``|ν_u| <= sqrt(g S_uu)``, ``|ν_v| <= sqrt(g S_vv)``:
    the larger diagonal entry gives the square gate box that holds it.
    """
    flat = S.reshape(-1, 4)
    a, b, c = flat[:, 0], flat[:, 1], flat[:, 3]
    det = a * c - b * b
    inv = flat[:, ::-1] * _ADJUGATE_2X2  # (d, -c, -b, a) / det
    inv /= det[:, None]
    return inv.reshape(-1, 2, 2), np.log(det), np.maximum(a, c)


def _in_image(uv: np.ndarray, width: int, height: int, margin: float) -> np.ndarray:
    return (uv[:, 0] >= -margin) & (uv[:, 0] <= width + margin) & (uv[:, 1] >= -margin) & (uv[:, 1] <= height + margin)


class _RigProjector:
    """Projection of many points into several cameras in one batched operation.

    Same math as ``Camera.project_ideal_jacobian`` (ideal pixels ``K (R X + t)`` and
    ``d(px)/dX = (K[:2] R - px R[2]) / z``), stacked over the rig so a frame costs one
    call instead of one per camera.
    """

    def __init__(self, cameras) -> None:
        self.M = np.stack([c.projection[:, :3] for c in cameras])  # (V, 3, 3) = K R
        self.MT = np.ascontiguousarray(np.swapaxes(self.M, 1, 2))  # (V, 3, 3) = (K R)'
        self.p4 = np.stack([c.projection[:, 3] for c in cameras])  # (V, 3) = K t
        self.R3 = np.stack([c.R[2] for c in cameras])  # (V, 3)
        self.size = np.array([[c.width, c.height] for c in cameras], dtype=float)
        self.centre_px = 0.5 * self.size  # (V, 2) image centre
        self.reach_px = self.centre_px + _VISIBLE_MARGIN_PX  # (V, 2) half extent of the visible area
        self._subsets: dict[tuple[int, ...], tuple[np.ndarray, ...]] = {}

    def subset(self, views: list[int]) -> tuple[np.ndarray, ...]:
        """(M, M', Kt, R3, centre, reach) of ``views``, stacked once per distinct camera set."""
        key = tuple(views)
        got = self._subsets.get(key)
        if got is None:
            got = self._subsets[key] = (self.M[views], self.MT[views], self.p4[views], self.R3[views],
                                        self.centre_px[views, None], self.reach_px[views, None])
        return got

    def project(self, views: list[int], points_world: np.ndarray):
        """(V', N, 2) ideal px, (V', N, 2, 3) Jacobians, (V', N) depths for ``views``."""
        M, MT, p4, R3, _, _ = self.subset(views)
        p = points_world @ MT + p4[:, None, :]  # (V', N, 3) = K (R X + t)
        z = p[..., 2:]
        inv_z = 1.0 / z
        uv = p[..., :2] * inv_z
        J = (M[:, None, :2, :] - uv[..., :, None] * R3[:, None, None, :]) * inv_z[..., None]
        return uv, J, z[..., 0]


@lru_cache(maxsize=16)
def _pixel_noise(m: int, sigma_px: float) -> np.ndarray:
    """R = σ² I (m, m), read-only and shared."""
    R = np.eye(m) * sigma_px**2
    R.setflags(write=False)
    return R


#: Flat indices into a (6, 6) covariance: velocity (x, x), (x, y), (y, y), (z, z).
_VV_ENTRIES = np.array([21, 22, 28, 35])
_ADJUGATE_2X2 = np.array([1.0, -1.0, -1.0, 1.0])  # flat (d, c, b, a) -> the adjugate of [[a, b], [c, d]]
_EYE2 = np.eye(2)
_STATUS_OF_UPDATED = np.array([_COASTING, _CONFIRMED], np.int8)  # a confirmed-like track's status, by update
_POS_VEL_NORMS = np.repeat(np.eye(2), 3, axis=0)  # (6, 2): squared state -> |p|², |v|²
#: Columns of a track's motion estimates, which a restart forgets.
_MOTION_COLUMNS = ("accel_mps2", "accel_var", "accel_in_mps2", "accel_in_var", "turn_info", "turn_moment", "turn_rate")


@lru_cache(maxsize=64)
def _cv_models(dt_secs: float, accel_std_mps2: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of one step, cached: frame intervals repeat (a fixed-rate camera)."""
    F, Q = cv_transition(dt_secs), cv_process_noise(dt_secs, accel_std_mps2)
    F.setflags(write=False)
    Q.setflags(write=False)
    return F, Q


def _set_rows(a: np.ndarray, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    out = a.copy()
    out[rows] = values
    return out


def _box_size(sizes_px: np.ndarray) -> np.ndarray:
    """(n,) box size ``sqrt(w h)`` (px) of (n, 2) box sizes, the stereo size cue's measure."""
    return np.sqrt(sizes_px[:, 0] * sizes_px[:, 1])


def _prediction_scale(tracks: TrackTable) -> np.ndarray:
    """(N,) factor on the calm acceleration level each track predicts with: its manoeuvre
    level. (While one camera alone updates a track, its range is a consider parameter of the
    update, ``MultiDroneTracker._keep_range_unknown``, so a raised level cannot run it away.)"""
    return tracks.q_scale


def _readonly(a: np.ndarray) -> np.ndarray:
    """The tracker never mutates its columns in place, so results can share them read-only."""
    a.setflags(write=False)
    return a


def _popcount(values: np.ndarray) -> np.ndarray:
    return np.bitwise_count(values)


# Small-array predicates on the per-frame path: np.count_nonzero and ndarray.nonzero skip the
# Python-level wrappers of ndarray.any/all and np.flatnonzero (about 3x faster on a few
# dozen entries, which is what a frame's masks are).
def _any(mask: np.ndarray) -> bool:
    return np.count_nonzero(mask) > 0


def _all(mask: np.ndarray) -> bool:
    return np.count_nonzero(mask) == mask.size


def _indices(mask: np.ndarray) -> np.ndarray:
    """Indices of the true entries of a 1-D mask."""
    return mask.nonzero()[0]


def _full(shape, value, dtype=np.float64) -> np.ndarray:
    """``np.full`` without its Python-level copyto (a frame builds several small ones)."""
    out = np.empty(shape, dtype)
    out.fill(value)
    return out
