"""The hypothesiser and associator: which detection of each camera goes to which track.

All images of a frame at once: every track is projected into every camera that delivered
(at that camera's exposure time), gated by the χ²₂ Mahalanobis distance of its innovation
(covariance ``J P J' + σ² I``), and one Hungarian assignment over (view, track) rows and all
the frame's detections picks the pairs, confirmed tracks outbidding tentative ones. The
association's by-products for later roles (each pair's Mahalanobis², its innovation for
the noise estimate, the extra variance of blobs two tracks want) go on the shared state.
"""

from __future__ import annotations

import numpy as np

from tracker.association import assign, gate_pairs_mahalanobis
from tracker.context import Role, TrackerContext
from tracker.measurement import MIN_DEPTH_M, gating_inverse_2x2
from tracker.small_arrays import any_true, filled
from tracker.state import TrackerState
from tracker.track_table import TENTATIVE

# state variance (px²) of a track's predicted pixel, in units of the camera's noise variance,
# beyond which a camera that had lost the track must see it twice before it updates it again
_WIDE_GATE = 1.0


class Associator(Role):
    """``associate(views)``: ``(N, V)`` detection index per track and view (-1: none) and the
    predicted projections."""

    def __init__(self, ctx: TrackerContext, state: TrackerState, camera_noise) -> None:
        super().__init__(ctx, state)
        self._camnoise = camera_noise

    def associate(self, views) -> tuple[np.ndarray, dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]]:
        """(N, V) index of the detection each track got from each view (-1: none), and the
        predicted ideal pixels, Jacobians, in-image flags and depths (m)
        ``{view: ((N, 2), (N, 2, 3), (N,), (N,))}``."""
        tr = self._st.tracks
        N = len(tr)
        track_dets = filled((N, len(self._cameras)), -1, dtype=np.int64)
        projections: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._st.merged_var = None
        self._st.assigned_m2 = None
        self._st.noise_obs = None
        if N == 0:
            return track_dets, projections
        seen = [(v, ideal) for v, dets, ideal in views if len(dets)]
        if not seen:
            return track_dets, projections
        # All images at once: rows are (view, track) pairs, columns all detections of the frame.
        P_pos = tr.P[:, :3, :3]
        seen_views = [v for v, _ in seen]
        if self._st.view_shift is None:
            uv_v, J_v, depth_v = self._projector.project(seen_views, tr.x[:, :3])  # (V', N, ...)
            A_v = (J_v @ P_pos[None]) @ np.ascontiguousarray(J_v.swapaxes(-1, -2))
        else:  # each image predicted at its exposure time: p + δ v, covariance of that point
            d = self._st.view_shift[seen_views][:, None, None]  # (V', 1, 1)
            uv_v, J_v, depth_v = self._projector.project(seen_views, tr.x[None, :, :3] + d * tr.x[None, :, 3:])
            P_pv = tr.P[:, :3, 3:]
            P_eff = (
                P_pos[None]
                + d[..., None] * (P_pv + P_pv.swapaxes(-1, -2))[None]
                + (d * d)[..., None] * tr.P[None, :, 3:, 3:]
            )
            A_v = (J_v @ P_eff) @ np.ascontiguousarray(J_v.swapaxes(-1, -2))
        uv = uv_v.reshape(-1, 2)
        A_all = A_v.reshape(-1, 2, 2)  # (V' N, 2, 2) the state's part of each innovation covariance
        if self._camnoise.uniform is not None:
            S_all = A_all + self._camnoise.R_px
        else:
            S_all = A_all.copy()
            r = np.repeat(self._camnoise.sigma2[seen_views], N)
            S_all[:, 0, 0] += r
            S_all[:, 1, 1] += r
        S_inv, logdet, extent = gating_inverse_2x2(S_all)
        *_, centre, reach = self._projector.subset(seen_views)
        off_centre = np.abs(uv_v - centre)
        in_front = depth_v > MIN_DEPTH_M
        inside_v = in_front & (off_centre <= reach).all(axis=-1)
        uv_rows, J_rows, inside_rows, depth_rows = list(uv_v), list(J_v), list(inside_v), list(depth_v)
        for k, (v, _) in enumerate(seen):
            projections[v] = (uv_rows[k], J_rows[k], inside_rows[k], depth_rows[k])
        half_box = np.sqrt(self._gate2 * extent)  # the gate ellipse's box (px)
        # A confirmed track that one camera alone follows is gated in the other images its
        # gate box reaches, not only those its prediction falls in: its range, dead-reckoned,
        # may project outside a second camera's image while the drone, inside it, lies well
        # within the gate. (The followed view pins the bearing; a coasting or tentative
        # track has no such anchor, and a wide gate would only feed it clutter.)
        lv = tr.last_views
        t_now = self._st.time if self._st.time is not None else -np.inf
        followed = (
            (lv != 0)
            & ((lv & (lv - 1)) == 0)
            & (tr.status != TENTATIVE)
            & (t_now - tr.last_update_s <= self.config.restore_repeat_s)
        )
        if any_true(followed):
            reaches = (off_centre <= reach + half_box.reshape(depth_v.shape)[..., None]).all(axis=-1)
            elsewhere = (lv[None, :] & (1 << np.asarray(seen_views))[:, None]) == 0  # (V', N)
            gated = inside_v | (in_front & reaches & followed[None, :] & elsewhere)
        else:
            gated = inside_v
        radius = np.where(gated.reshape(-1), half_box, np.nan)
        dets_px = np.concatenate([ideal for _, ideal in seen])
        det_view = np.arange(len(seen)).repeat([len(ideal) for _, ideal in seen])
        det_offset = [0]
        for _, ideal in seen:
            det_offset.append(det_offset[-1] + len(ideal))
        row_view = np.arange(len(seen)).repeat(N)
        ri, di, d2 = gate_pairs_mahalanobis(
            uv, S_inv, radius, dets_px, gate_chi2=self._gate2, row_group=row_view, col_group=det_view
        )
        # Confirmed tracks outbid tentative ones: a penalty of one gate width.
        cost = d2 + logdet[ri] + self._gate2 * (tr.status[ri % N] == TENTATIVE)
        # any constant above every admissible cost; rows outside the image have no pairs anyway
        top = logdet.max()  # finite unless a prediction is undefined (then take the finite ones)
        if not np.isfinite(top):
            top = np.max(logdet, initial=0.0, where=np.isfinite(logdet))
        miss = 2.0 * self._gate2 + max(float(top), 0.0) + 1.0
        mr, md = assign(ri, di, cost, miss_cost=miss, shape=(uv.shape[0], dets_px.shape[0]))
        view_local = mr // N
        track_rows, det_views = mr - view_local * N, np.asarray(seen_views)[view_local]
        keep = self._confirm_new_views(
            track_rows, det_views, dets_px[md] - uv[mr], A_all[mr], J_v.reshape(-1, 2, 3)[mr]
        )
        if keep is not None:
            mr, md, track_rows, det_views, view_local = (
                mr[keep],
                md[keep],
                track_rows[keep],
                det_views[keep],
                view_local[keep],
            )
        track_dets[track_rows, det_views] = md - np.asarray(det_offset)[view_local]
        # Each assigned detection's Mahalanobis² (its update's robust weight) and, for the noise
        # estimate, its innovation and the state's part of its covariance.
        y = dets_px[md] - uv[mr]
        Si = S_inv[mr].reshape(-1, 4)
        y0, y1 = y[:, 0], y[:, 1]
        m2 = Si[:, 0] * y0 * y0 + (Si[:, 1] + Si[:, 2]) * y0 * y1 + Si[:, 3] * y1 * y1
        self._st.assigned_m2 = filled((N, len(self._cameras)), np.nan)
        self._st.assigned_m2[track_rows, det_views] = m2
        self._st.noise_obs = (track_rows, det_views, y, A_all[mr]) if self._camnoise.estimating else None
        self._st.merged_var = self._merged_blob_variance(ri, di, mr, md, uv, N, dets_px.shape[0], [v for v, _ in seen])
        return track_dets, projections

    def _confirm_new_views(self, rows, views, y, A, J) -> np.ndarray | None:
        """Which assigned pairs to keep (None: all): a camera that had lost a confirmed track
        whose gate there is wide (its range dead-reckoned in one view) gives it back only on
        a second detection consistent with the first.

        A wide gate is a long stretch of the camera's epipolar line, where one clutter point
        or a neighbour's blob lands now and then; taken at once, it collapses the track's
        range onto the wrong point. So the first detection is held (the track coasts in that
        view), and the next one assigned within ``restore_repeat_s`` is taken when the two
        innovations agree: their difference cancels the shared range error and leaves pixel
        noise (2σ²) plus the velocity's spread over the interval, a gate of a few pixels.
        """
        tr, st = self._st.tracks, self._st
        t = st.time if st.time is not None else 0.0
        window = self.config.restore_repeat_s
        if st.view_holds:
            st.view_holds = {k: v for k, v in st.view_holds.items() if t - v[0] <= window}
        if rows.size == 0:
            return None
        sig2 = self._camnoise.sigma2[views]
        lost = (t - tr.view_seen_s[rows, views] > window) & (tr.status[rows] != TENTATIVE)
        if not any_true(lost):
            return None  # the usual frame: every view of a confirmed track is current
        wide = lost.copy()
        wide[lost] = np.linalg.eigvalsh(A[lost])[:, -1] > _WIDE_GATE * sig2[lost]
        if not any_true(wide):
            return None
        keep = np.ones(rows.size, bool)
        for k in np.flatnonzero(wide):
            key = (int(tr.ids[rows[k]]), int(views[k]))
            held = st.view_holds.get(key)
            if held is not None:
                dt = t - held[0]
                Pvv = tr.P[rows[k], 3:, 3:]
                S = 2.0 * sig2[k] * np.eye(2) + dt * dt * (J[k] @ Pvv @ J[k].T)
                d = y[k] - held[1]
                if float(d @ np.linalg.solve(S, d)) < self._gate2:
                    del st.view_holds[key]
                    continue  # confirmed: the view is back
            st.view_holds[key] = (t, y[k].copy())
            keep[k] = False
        return keep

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
        owner = filled(n_dets, -1, dtype=np.int64)
        owner[md] = mr
        got = np.zeros(uv.shape[0], bool)
        got[mr] = True
        contested = (~got[ri]) & (owner[di] >= 0)
        if not any_true(contested):
            return None
        wanting, own = ri[contested], owner[di[contested]]
        gap = uv[wanting] - uv[own]
        extra = np.zeros((N, len(self._cameras)))
        np.maximum.at(extra, (own % N, np.asarray(views)[own // N]), 0.25 * (gap * gap).sum(axis=1))
        return extra


def free_detections(col: np.ndarray, n_dets: int) -> np.ndarray:
    """Indices of one view's detections that no track holds (``col``: a column of ``assigned``)."""
    taken = np.zeros(n_dets, bool)
    taken[col[col >= 0]] = True
    return (~taken).nonzero()[0]
