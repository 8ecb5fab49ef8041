"""The updater: every track that got detections, corrected in image space.

One batched iterated-EKF update over all updated tracks, on the stacked ideal pixels of
every camera that assigned anything this frame (cameras a track got nothing from are masked
out); images exposed off the frame time are each taken at their own time
(``kalman.timed_iterated_update``); with the IMM, each model is updated and the mode
probabilities follow stereo updates only. A confirmed track that one camera alone updates
keeps its range along that camera's ray as a consider parameter (``kalman.schmidt_update``).
"""

from __future__ import annotations

from typing import cast

import numpy as np

from tracker import imm, kalman
from tracker.context import Role, TrackerContext
from tracker.measurement import EYE2, MIN_DEPTH_M, stacked_point_projection, stacked_projection, whitened
from tracker.pixel_noise import huber_inflation
from tracker.small_arrays import all_true, any_true, filled, true_indices
from tracker.state import TrackerState, seen_span
from tracker.track_table import TENTATIVE, TrackTable

_RELIN_TOL_PX = 5.0  # the iterated update relinearises a row whose step moves its pixels more than this


class Updater(Role):
    """``update(track_dets, views, projections)``: NIS, its degrees of freedom and the camera
    bit mask of every track's update this frame."""

    def __init__(self, ctx: TrackerContext, state: TrackerState, camera_noise) -> None:
        super().__init__(ctx, state)
        self._camnoise = camera_noise

    def update(self, track_dets: np.ndarray, views, projections) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image-space update of every track that got detections; returns NIS, its dof, camera masks.

        One batched iterated-EKF update over all updated tracks: the measurement stacks the
        pixels of every camera that assigned anything this frame, and the cameras a track
        did not get a detection from are masked out (zero Jacobian rows, zero innovation).
        """
        N = track_dets.shape[0]
        nis = filled(N, np.nan)
        dof = np.zeros(N, np.int64)
        got = track_dets >= 0
        masks = got @ self._view_bits  # bit v set: camera v gave a detection
        rows = masks.nonzero()[0]
        if rows.size == 0:
            return nis, dof, masks
        cams = cast(np.ndarray, got.any(axis=0)).nonzero()[0].tolist()  # (V,): the stubs allow a scalar
        ideal_by_view = {v: ideal for v, _, ideal in views}
        every = rows.size == N  # all tracks got detections (the usual frame)
        # The CV filter updates every row: a track with nothing this frame has every entry
        # masked out (zero Jacobian, zero innovation), so its update is exactly the identity,
        # which is cheaper than gathering the others and scattering them back.
        whole = every or self._imm is None
        got_rc = got if whole and len(cams) == got.shape[1] else got[:, cams] if whole else got[rows][:, cams]
        valid = None if all_true(got_rc) else got_rc.repeat(2, axis=1)  # None: every entry present
        # (a view a track got nothing from gathers index -1, some detection: ``valid`` masks it)
        z = np.concatenate([ideal_by_view[v][track_dets[:, v] if whole else track_dets[rows, v]] for v in cams], axis=1)
        first = (
            np.concatenate([projections[v][0] if whole else projections[v][0][rows] for v in cams], axis=1),
            np.concatenate([projections[v][1] if whole else projections[v][1][rows] for v in cams], axis=1),
        )
        measure = stacked_projection([self._cameras[v] for v in cams])
        R, isotropic = self._camnoise.measurement_noise(cams, rows, whole)
        prior = self._st.tracks
        if self._imm is not None:
            x, P = self._st.tracks.x.copy(), self._st.tracks.P.copy()
            tr = self._st.tracks
            mx, mP, mu = tr.model_x.copy(), tr.model_P.copy(), tr.mode_probs.copy()
            mx[rows], mP[rows], loglik, nis_m = imm.update(
                mx[rows], mP[rows], z, measure, R, valid=valid, iterations=self.config.iekf_iterations
            )
            # One view does not observe range: a model that fits the bearings by accelerating
            # in depth must not gain weight from it (it would run the range away), so
            # single-view updates leave the mode probabilities at their prediction.
            stereo = got_rc.sum(axis=1) >= 2
            mu[rows] = np.where(
                stereo[:, None], imm.mode_probabilities(tr.mode_probs[rows], loglik), tr.mode_probs[rows]
            )
            xc, Pc = imm.combine(mx[rows], mP[rows], mu[rows])
            x[rows], P[rows] = xc[:, :6], Pc[:, :6, :6]
            nis[rows] = np.sum(tr.mode_probs[rows] * nis_m, axis=1)  # prediction-weighted NIS
            self._st.tracks = tr.with_(x=x, P=P, model_x=mx, model_P=mP, mode_probs=mu)
            dof[rows] = 2 * got_rc.sum(axis=1)
        elif self._st.view_shift is not None:  # images exposed off the frame time: each at its own time
            shift = np.zeros((got_rc.shape[0], len(cams)))
            for k, v in enumerate(cams):
                per_det = self._st.det_shift.get(v)
                if per_det is not None and per_det.size:
                    idx = track_dets[:, v]
                    shift[:, k] = np.where(idx >= 0, per_det[idx], 0.0)
            x, P, nis = kalman.timed_iterated_update(
                self._st.tracks.x,
                self._st.tracks.P,
                z,
                stacked_point_projection([self._cameras[v] for v in cams]),
                R,
                shift,
                valid=valid,
                iterations=self.config.iekf_iterations,
            )
            if not every:
                nis[masks == 0] = np.nan
            self._st.tracks = self._st.tracks.with_(x=x, P=P)
            dof = 2 * got_rc.sum(axis=1)
        else:
            relin_tol = _RELIN_TOL_PX
            if not isotropic:  # whiten: R is diagonal, so z / σ, h / σ, J / σ have noise I (same posterior, NIS)
                relin_tol, z, first, measure, R = whitened(R, z, first, measure, relin_tol)
            x, P, nis = kalman.iterated_update(
                self._st.tracks.x,
                self._st.tracks.P,
                z,
                measure,
                R,
                valid=valid,
                first=first,
                iterations=self.config.iekf_iterations,
                isotropic_noise=True,
                relin_tol=relin_tol,
            )
            if not every:
                nis[masks == 0] = np.nan  # (their identity update's NIS is 0 over no entries)
            self._st.tracks = self._st.tracks.with_(x=x, P=P)
            dof = 2 * got_rc.sum(axis=1)
        if self._imm is None:
            self._keep_range_unknown(prior, track_dets, masks, views, projections)
        return nis, dof, masks

    def _keep_range_unknown(
        self, prior: TrackTable, track_dets: np.ndarray, masks: np.ndarray, views, projections
    ) -> None:
        """Redo the update of confirmed tracks that exactly one camera updated this frame, with
        their range along that camera's ray held as a consider parameter.

        Bearings of a drone from one static camera leave its range and range rate unobservable
        (the trajectory may be scaled along the rays). An EKF linearised at its own moving
        estimate nevertheless corrects and shrinks them a little every frame, and ends up sure
        of a range it never measured while its mean runs away (the classic bearings-only
        failure). Here the gain along the line of sight ``u`` (position and velocity) is zeroed
        (``kalman.schmidt_update``): the bearings move the track across the ray only, and the
        range uncertainty grows as the prediction says (``tracker.prediction``), so the
        second camera's detection, when it comes back, falls in the track's gate."""
        single = (masks != 0) & ((masks & (masks - 1)) == 0) & (prior.status != TENTATIVE)
        if not any_true(single):
            return
        rows = true_indices(single)
        # (an isolated one-view frame teaches the EKF next to nothing false about the range: only
        # tracks one camera has held for ``consider_after_s`` are redone)
        assert self._st.time is not None  # set by the frame's clock before any role runs
        rows = rows[seen_span(prior.view_seen_s[rows], self._st.time) >= self.config.consider_after_s]
        if rows.size == 0:
            return
        cam = self._view_of_bit(masks[rows])
        ideal_by_view = {v: ideal for v, _, ideal in views}
        n = rows.size
        y, H = np.empty((n, 2)), np.zeros((n, 2, 6))
        var = self._camnoise.sigma2[cam]
        if self._st.assigned_m2 is not None:
            var = var * huber_inflation(self._st.assigned_m2[rows, cam])
        for v in np.unique(cam).tolist():
            sel = cam == v
            r = rows[sel]
            uv, J = projections[v][0][r], projections[v][1][r]
            y[sel] = ideal_by_view[v][track_dets[r, v]] - uv
            H[sel, :, :3] = J
            if self._st.view_shift is not None:
                H[sel, :, 3:] = J * self._st.view_shift[v]
        u = prior.x[rows, :3] - self._camera_centres[cam]
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), MIN_DEPTH_M)
        R = var[:, None, None] * EYE2
        x_new, P_new = kalman.schmidt_update(prior.x[rows], prior.P[rows], y, H, R, u)
        x, P = self._st.tracks.x.copy(), self._st.tracks.P.copy()
        x[rows], P[rows] = x_new, P_new
        self._st.tracks = self._st.tracks.with_(x=x, P=P)
