"""Re-acquisition: which old ID a newly confirmed track continues.

In order: the heir of a ghost removed for it; a dormant (retired) track whose prediction —
grown at the unseen-drone level, and turning as it turned — gates the new one; a coasting
track it continues after a manoeuvre (2 g slack over the coast); a confirmed track that one
camera alone has followed, on whose ray the new multi-view track lies. Gates are χ² gates
of the covariances, with slacks in metres from accelerations and seconds.
"""

from __future__ import annotations

import numpy as np

from tracker import kalman
from tracker.association import assign
from tracker.context import Role, TrackerContext
from tracker.motion import cv_process_noise
from tracker.prediction import turning_means
from tracker.small_arrays import any_true, true_indices
from tracker.state import TrackerState, seen_span
from tracker.track_table import COASTING, TENTATIVE


def likeliest_pairs(
    rows: np.ndarray, cols: np.ndarray, d2: np.ndarray, logdet: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matching of gated candidate pairs by likelihood, not by distance alone.

    ``d2`` is each pair's squared Mahalanobis distance (every one inside the χ² gate) and
    ``logdet`` the log-determinant of its innovation covariance. The cost is the Gaussian
    negative log-likelihood ``d2 + logdet``: an old track unseen for ten seconds has a
    prediction so wide that any drone lies inside its gate at a small ``d2``, and only the
    determinant says that a track lost a moment ago, whose tight gate the new one also
    passes, explains it far better. Every gated pair still beats leaving both unmatched, so
    as many pairs are matched as before.
    """
    if rows.size == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty.copy()
    cost = d2 + logdet
    cost = cost - cost.min()
    return assign(rows, cols, cost, miss_cost=float(cost.max()) + gate + 1.0)


class Reacquirer(Role):
    """Each test takes newly confirmed ``rows`` and returns {row: old ID} for those that
    continue an old track (the coasting and one-view ones also return the old tracks' rows,
    which the lifecycle removes)."""

    def __init__(self, ctx: TrackerContext, state: TrackerState, camera_noise) -> None:
        super().__init__(ctx, state)
        self._camnoise = camera_noise
        self._unseen_accel_mps2 = ctx.unseen_accel_mps2

    def reclaim_heirs(self, rows: np.ndarray) -> dict[int, int]:
        """{row: old ID} for newly confirmed tracks born as heirs of a removed ghost (see
        ``tracker.initiation``) whose ID is still dormant; those dormant entries are used up."""
        if not self._st.heir_of or rows.size == 0:
            return {}
        dm_ids = self._st.dormant.ids
        out: dict[int, int] = {}
        for r in rows:
            old = self._st.heir_of.pop(int(self._st.tracks.ids[r]), None)
            if old is not None and any_true(dm_ids == old) and old not in out.values():
                out[int(r)] = old
        if out:
            keep = ~np.isin(dm_ids, list(out.values()))
            self._st.dormant = self._st.dormant.select(keep)
            self._st.dormant_state_s = self._st.dormant_state_s[keep]
        return out

    def reacquire(self, rows: np.ndarray, t: float) -> dict[int, int]:
        dm = self._st.dormant
        if len(dm) == 0 or rows.size == 0:
            return {}
        # each dormant track has its own gap: one constant-velocity prediction per row, its
        # mean turning as the drone was turning
        dt = t - self._st.dormant_state_s
        F = np.broadcast_to(np.eye(6), (len(dm), 6, 6)).copy()
        F[:, [0, 1, 2], [3, 4, 5]] = dt[:, None]
        # retirements fall on frame times: one process-noise matrix per distinct gap
        gaps, at = np.unique(dt, return_inverse=True)
        Q = np.stack([cv_process_noise(float(d), self._unseen_accel_mps2) for d in gaps])[at]
        P_d = kalman.symmetrize(F @ dm.P @ F.swapaxes(1, 2) + Q)
        x_d = turning_means(dm.x, dm.turn_rate, dt)
        new = self._st.tracks.select(rows)
        diff_pos = new.x[:, None, :3] - x_d[None, :, :3]  # (n_new, n_dormant, 3)
        dist = np.linalg.norm(diff_pos, axis=2)
        # the 6-D gate implies the position one, which implies |Δp|² <= gate · tr(S_pos): only
        # those pairs need the full test
        spread = (
            np.trace(new.P[:, :3, :3], axis1=1, axis2=2)[:, None] + np.trace(P_d[:, :3, :3], axis1=1, axis2=2)[None]
        )
        near = (dist * dist <= self._gate6 * spread) & (dist < self.config.reacquire_max_dist_m)
        d2 = np.full(dist.shape, np.inf)
        logdet = np.zeros(dist.shape)
        a, b = np.nonzero(near)
        if a.size:
            diff = new.x[a] - x_d[b]
            S = new.P[a] + P_d[b]
            # long unseen, a drone's turns and stops break the link between its position and
            # velocity errors that the constant-velocity prediction assumes: two blocks gated apart
            loose = dt[b] > self.config.reacquire_decouple_s
            S[loose, :3, 3:] = 0.0
            S[loose, 3:, :3] = 0.0
            d2[a, b] = np.einsum("ki,ki->k", diff, np.linalg.solve(S, diff[..., None])[..., 0])
            logdet[a, b] = np.linalg.slogdet(S)[1]
        r, c = np.nonzero((d2 < self._gate6) & (dist < self.config.reacquire_max_dist_m))
        mr, mc = likeliest_pairs(r, c, d2[r, c], logdet[r, c], self._gate6)
        result = {int(rows[a]): int(dm.ids[b]) for a, b in zip(mr, mc)}
        rest = np.setdiff1d(np.arange(len(dm)), mc)
        self._st.dormant = dm.select(rest)
        self._st.dormant_state_s = self._st.dormant_state_s[rest]
        return result

    def take_over_coasting(self, rows: np.ndarray, t: float) -> tuple[dict[int, int], np.ndarray]:
        """Hand the ID of a coasting track to a newly confirmed track that continues it.

        A manoeuvre sharper than the motion model lets the drone leave its track's gate; a
        new track then starts on its detections while the old one coasts. If the new track
        sits where the old one could have gone — its gate widened by an unmodelled 2 g over
        the coasting time — it is the same drone and keeps the old ID.
        """
        tr = self._st.tracks
        coasting = true_indices(tr.status == COASTING)
        if rows.size == 0 or coasting.size == 0:
            return {}, np.zeros(0, np.int64)
        gap = t - tr.last_update_s[coasting]
        pos_slack, vel_slack = 0.5 * self.config.manoeuvre_accel_mps2 * gap**2, self.config.manoeuvre_accel_mps2 * gap
        slack = np.zeros((coasting.size, 6, 6))
        slack[:, [0, 1, 2], [0, 1, 2]] = (pos_slack**2)[:, None]
        slack[:, [3, 4, 5], [3, 4, 5]] = (vel_slack**2)[:, None]
        diff = tr.x[rows][:, None, :] - tr.x[coasting][None, :, :]
        S = tr.P[rows][:, None] + (tr.P[coasting] + slack)[None, :]
        d2 = np.einsum("abi,abi->ab", diff, np.linalg.solve(S, diff[..., None])[..., 0])
        dist = np.linalg.norm(diff[..., :3], axis=2)
        r, c = np.nonzero((d2 < self._gate6) & (dist < self.config.reacquire_max_dist_m))
        mr, mc = likeliest_pairs(r, c, d2[r, c], np.linalg.slogdet(S[r, c])[1], self._gate6)
        return {int(rows[a]): int(tr.ids[coasting[b]]) for a, b in zip(mr, mc)}, coasting[mc]

    def take_over_one_view(
        self, rows: np.ndarray, taken: np.ndarray, seen_before: np.ndarray
    ) -> tuple[dict[int, int], np.ndarray]:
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
        the old one is removed.

        The one-view span is counted up to this frame (``seen_before``, (N, V) each camera's
        last update before it): the returning camera's first detection, taken by
        the old track through its wide gate as a bearing alone, leaves its range as stale as
        before, yet it would make the track look seen by two cameras."""
        tr = self._st.tracks
        if rows.size == 0:
            return {}, np.zeros(0, np.int64)
        views = tr.last_views
        assert self._st.time is not None  # set by the frame's clock before any role runs
        assert seen_before.shape[0] == len(tr)  # the rows of the table as it stands
        span = seen_span(seen_before, self._st.time)
        old = (
            (tr.status != TENTATIVE)
            & (views != 0)
            & ((views & (views - 1)) == 0)
            & (span >= self.config.restore_repeat_s)
        )
        old[rows] = False
        old[taken] = False
        cand = true_indices(old)
        if cand.size == 0:
            return {}, np.zeros(0, np.int64)
        # every (candidate, new row) pair at once, one camera at a time; pairs in candidate
        # order, then row order, as the matcher expects them
        d2 = np.empty((cand.size, rows.size))
        ok = np.zeros((cand.size, rows.size), bool)
        cam_of = np.log2(views[cand]).astype(np.int64)  # one bit set: exact
        pos_new, P_new = tr.x[rows, :3], tr.P[rows, :3, :3]
        for v in np.unique(cam_of).tolist():
            sel = true_indices(cam_of == v)
            cs = cand[sel]
            cam = self._cameras[v]
            uv_old, _, _ = cam.project_ideal_jacobian(tr.x[cs, :3])
            uv_new, J_new, _ = cam.project_ideal_jacobian(pos_new)
            S = J_new[None] @ (P_new[None] + tr.P[cs, None, :3, :3]) @ J_new.swapaxes(1, 2)[None] + np.eye(2) * (
                2.0 * self._camnoise.sigma2[v]
            )  # (C_v, R, 2, 2)
            d = uv_new[None] - uv_old[:, None]
            d2[sel] = np.einsum("cki,ckij,ckj->ck", d, np.linalg.inv(S), d)
            centre = self._camera_centres[v]
            along = (
                np.linalg.norm(pos_new - centre, axis=1)[None] - np.linalg.norm(tr.x[cs, :3] - centre, axis=1)[:, None]
            )
            reach = 0.5 * self.config.manoeuvre_accel_mps2 * span[cs] ** 2 + 3.0 * np.sqrt(
                np.trace(tr.P[cs, :3, :3], axis1=1, axis2=2)
            )
            # a new track without a view in the old track's camera cannot be another drone that
            # camera sees on the same ray (it would hold its own detection there): the stale
            # range may then be off by any amount
            elsewhere = (tr.last_views[rows] & (1 << v)) == 0
            ok[sel] = (d2[sel] < self._gate2) & ((np.abs(along) <= reach[:, None]) | elsewhere[None])
        pc, ri = ok.nonzero()
        if ri.size == 0:
            return {}, np.zeros(0, np.int64)
        mr, mc = assign(ri, cand[pc], d2[pc, ri], miss_cost=self._gate2)
        return {int(rows[a]): int(tr.ids[b]) for a, b in zip(mr, mc)}, np.asarray(mc, np.int64)
