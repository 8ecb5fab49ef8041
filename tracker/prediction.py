"""The predictor: every track's state and covariance at the next frame time.

Constant velocity with white-noise acceleration at each track's adaptive level, plus its
acceleration estimate as a known input (``tracker.motion``); the IMM's interaction and
per-model prediction when ``motion="imm"``; and for a track that one camera alone updates,
extra acceleration noise along that camera's line of sight, so its unobserved range grows
honestly. States ``[x, y, z, vx, vy, vz]`` in the world frame (m, m/s), time steps in s.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from tracker import imm, kalman
from tracker.context import Role, TrackerContext
from tracker.measurement import MIN_DEPTH_M
from tracker.motion import acceleration_input, cv_process_noise, cv_transition
from tracker.small_arrays import any_true, filled, true_indices
from tracker.state import TrackerState, seen_span
from tracker.track_table import TENTATIVE, TrackTable

_XYZXYZ = np.array([0, 1, 2, 0, 1, 2])  # an acceleration's axis for each state entry


class Predictor(Role):
    """Predicts the shared state's tracks (``predict``) and tells the white-acceleration level
    each will predict with next (``level_variance``)."""

    def __init__(self, ctx: TrackerContext, state: TrackerState) -> None:
        super().__init__(ctx, state)
        self._level_cache: tuple[TrackTable | None, np.ndarray] = (None, np.zeros(0))

    def predict(self, dt: float) -> None:
        """Move every live track ``dt`` seconds ahead."""
        if not (dt > 0 and len(self._st.tracks)):
            return
        if self._imm is not None:
            self._st.tracks = self._predict_imm(self._st.tracks, dt)
            return
        tr = self._st.tracks
        F, Q = cv_models(dt, self.config.accel_std_mps2)
        if self._accel_input:  # the acceleration estimate as a known input, its error as noise
            # Q = σ² G G' = σ² · spread: the input's error variance adds to each track's level
            gain, spread = acceleration_input(dt)
            x, P = kalman.predict(tr.x, tr.P, F, self.level_variance(tr)[:, None, None] * spread)
            x += tr.accel_in_mps2[:, _XYZXYZ] * gain
        else:
            if self._adaptive and tr.q_scale.max() > 1.0:  # per-track manoeuvre level
                Q = Q * (prediction_scale(tr) ** 2)[:, None, None]
            x, P = kalman.predict(tr.x, tr.P, F, Q)
        self._add_line_of_sight_noise(tr, P, dt)
        self._st.tracks = tr.with_(x=x, P=P)

    def forecast_levels(self, tracks: TrackTable) -> np.ndarray:
        """(N,) the white-acceleration std (m/s²) the next prediction uses per track (see
        ``predict``: the calm level while one camera updates the track), plus the
        uncertainty of its acceleration input."""
        return np.sqrt(self.level_variance(tracks))

    def level_variance(self, tracks: TrackTable) -> np.ndarray:
        """(N,) white-acceleration variance (m²/s⁴) of each track's next prediction (kept for
        the next frame's prediction while the table is unchanged; read-only)."""
        cached_for, sigma2 = self._level_cache
        if cached_for is tracks:
            return sigma2
        sigma2 = np.square(prediction_scale(tracks) * self.config.accel_std_mps2)
        if self._accel_input:
            sigma2 += tracks.accel_in_var
        sigma2.setflags(write=False)
        self._level_cache = (tracks, sigma2)
        return sigma2

    def _add_line_of_sight_noise(self, tr: TrackTable, P: np.ndarray, dt: float) -> None:
        """Let the range of tracks that one camera alone updates grow honestly (in place on the
        predicted ``P``).

        One view measures bearing, not range: along that camera's line of sight ``u`` a drone
        may accelerate unseen, by ``σ_u² = min(one_view_accel_mps2² - σ², max(4 |a|², |v|² ω²))``
        (``a`` the track's running acceleration estimate, ``ω = unseen_turn_rate_radps``). An
        unseen manoeuvre is held, not white: after ``T`` s of one view its velocity has drifted
        by ``σ_u T`` and its range by about ``σ_u T² / 2``. A white-noise level per frame would
        grow them as ``σ_u sqrt(T dt)``, ten times too slowly at 60 fps and differently at every
        frame rate. So the noise along ``u`` is continuous white acceleration whose density
        rises with the one-view span, ``q(T) = 2 σ_u² min(T, one_view_hold_s)`` (m²/s³): its
        integral gives the velocity variance ``σ_u² T²`` of a held acceleration up to
        ``one_view_hold_s`` (the span of a turn), and linear growth after; ``Q += q ·
        [[dt³/3, dt²/2], [dt²/2, dt]] ⊗ u u'``, the same total at any frame rate. The
        prediction keeps the track's own level across the line of sight (where the bearings
        keep it honest). When a second camera sees the drone again, its detection falls in
        the track's gate, stretched along that camera's epipolar line, and resolves the range
        on the same track."""
        views = tr.last_views
        single = (views != 0) & ((views & (views - 1)) == 0) & (tr.status != TENTATIVE)
        if not any_true(single):
            return
        rows = true_indices(single)
        # the track's own evidence of acceleration (twice its running estimate, before the
        # view was lost) on top of its level, capped at the one-view level: a hovering drone's
        # range stays tight, a manoeuvring one's opens up
        a2 = np.square(tr.accel_mps2[rows]).sum(axis=1)
        # ... and a moving drone may turn unseen: |v| times a modest turn rate (its running
        # acceleration estimate fades while no second camera feeds it)
        v2 = np.square(tr.x[rows, 3:]).sum(axis=1) * self.config.unseen_turn_rate_radps**2
        extra = np.minimum(
            np.maximum(self.config.one_view_accel_mps2**2 - self.level_variance(tr)[rows], 0.0),
            np.maximum(4.0 * a2, v2),
        )
        if not any_true(extra > 0):
            return
        # the density of the held-acceleration equivalent, from the span at the step's midpoint
        span = (
            seen_span(tr.view_seen_s[rows], self._st.time) + 0.5 * dt
            if self._st.time is not None
            else filled(rows.size, 0.5 * dt)
        )
        psd = 2.0 * extra * np.clip(span, 0.5 * dt, self.config.one_view_hold_s)  # m²/s³
        los = tr.x[rows, :3] - self._camera_centres[self._view_of_bit(views[rows])]
        los *= (np.sqrt(psd) / np.maximum(np.linalg.norm(los, axis=1), MIN_DEPTH_M))[:, None]
        uu = los[:, :, None] * los[:, None, :]  # q · u u' (n, 3, 3)
        Q = np.empty((rows.size, 6, 6))  # continuous white acceleration over dt, ⊗ u u'
        Q[:, :3, :3] = (dt**3 / 3.0) * uu
        Q[:, :3, 3:] = Q[:, 3:, :3] = (0.5 * dt * dt) * uu
        Q[:, 3:, 3:] = dt * uu
        P[rows] += Q

    def _predict_imm(self, tracks: TrackTable, dt: float) -> TrackTable:
        """IMM interaction + per-model prediction; ``x``/``P`` become the combined prediction
        weighted by the predicted mode probabilities, which ``mode_probs`` now holds."""
        assert self._imm is not None  # motion="imm"
        M = imm.mode_transition_matrix(dt, self._imm.mean_sojourn_secs)
        x0, P0, cbar = imm.mix(tracks.model_x, tracks.model_P, tracks.mode_probs, M)
        mx, mP = imm.predict(x0, P0, *imm.imm_models(dt, self._imm))
        xc, Pc = imm.combine(mx, mP, cbar)
        return tracks.with_(x=xc[:, :6], P=Pc[:, :6, :6], model_x=mx, model_P=mP, mode_probs=cbar)

    def new_models(self, x: np.ndarray, P: np.ndarray) -> dict[str, np.ndarray]:
        """Model columns for tracks (re)started at ``x (n, 6)``, ``P (n, 6, 6)``."""
        n = x.shape[0]
        if self._imm is None:
            return {"model_x": np.zeros((n, 0, 9)), "model_P": np.zeros((n, 0, 9, 9)), "mode_probs": np.zeros((n, 0))}
        mx, mP, mu = imm.initial_models(x, P, self._imm)
        return {"model_x": mx, "model_P": mP, "mode_probs": mu}


@lru_cache(maxsize=64)
def cv_models(dt_secs: float, accel_std_mps2: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of one step, cached: frame intervals repeat (a fixed-rate camera)."""
    F, Q = cv_transition(dt_secs), cv_process_noise(dt_secs, accel_std_mps2)
    F.setflags(write=False)
    Q.setflags(write=False)
    return F, Q


def prediction_scale(tracks: TrackTable) -> np.ndarray:
    """(N,) factor on the calm acceleration level each track predicts with: its manoeuvre
    level. (While one camera alone updates a track, its range is a consider parameter of the
    update, ``tracker.update``, so a raised level cannot run it away.)"""
    return tracks.q_scale


def turning_means(x: np.ndarray, turn_rate_radps: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """States ``[p, v]`` (n, 6) predicted ``dt_s`` (n,) ahead by coordinated turns at
    ``turn_rate_radps`` (n,) about +z (the horizontal velocity turns, the vertical one holds);
    constant velocity where the turn over the step is below 1e-9 rad."""
    out = x.copy()
    out[:, :3] += x[:, 3:] * dt_s[:, None]
    w = np.asarray(turn_rate_radps, np.float64)
    turning = np.abs(w * dt_s) >= 1e-9
    if not np.any(turning):
        return out
    w, dt, xs = w[turning], dt_s[turning], x[turning]
    s, c = np.sin(w * dt), np.cos(w * dt)
    vx, vy = xs[:, 3], xs[:, 4]
    rows = np.flatnonzero(turning)
    out[rows, 0] = xs[:, 0] + (s * vx - (1.0 - c) * vy) / w
    out[rows, 1] = xs[:, 1] + ((1.0 - c) * vx + s * vy) / w
    out[rows, 3], out[rows, 4] = c * vx - s * vy, s * vx + c * vy
    return out
