"""Manoeuvre estimation: each track's running acceleration and turn-rate estimates, and its
adaptive white-acceleration level, refreshed after every update.

The estimates feed the next prediction as a known input (``tracker.prediction``); the level
rises when a track's NIS says it manoeuvres and decays back when calm (Bar-Shalom, Li &
Kirubarajan 2001, §11.2). Accelerations in m/s² (world frame), turn rates in rad/s about +z.
"""

from __future__ import annotations

import math

import numpy as np

from tracker.context import Role
from tracker.motion import shrunk_acceleration, shrunk_turn_rate, turn_rate_evidence
from tracker.small_arrays import all_true, any_true
from tracker.track_table import TENTATIVE, TrackTable

#: Flat indices into a (6, 6) covariance: velocity (x, x), (x, y), (y, y), (z, z).
_VV_ENTRIES = np.array([21, 22, 28, 35])


class ManoeuvreEstimator(Role):
    """``after_update(prior, nis, dof, masks)``: refresh the motion estimates and levels of
    the tracks this frame's update touched (``prior``: the tracks before it)."""

    def after_update(self, prior: TrackTable, nis: np.ndarray, dof: np.ndarray, masks: np.ndarray) -> None:
        if not self._adaptive:
            return
        rows = masks.nonzero()[0]
        if rows.size == 0:
            return
        q_floor = None
        if self._accel_input:
            q_floor = self.update_acceleration(prior, dof >= 4)
        if rows.size == masks.size:  # every track was updated (the usual frame)
            self.adapt_process_noise(rows, nis, dof, missed=None, q_floor=q_floor)
        else:
            self.adapt_process_noise(
                rows, nis[rows], dof[rows], missed=masks == 0, q_floor=None if q_floor is None else q_floor[rows]
            )

    def update_acceleration(self, prior: TrackTable, stereo: np.ndarray) -> np.ndarray:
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
        cfg, tr, dt = self.config, self._st.tracks, self._st.dt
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
            fed = 1.0 if all_true(stereo) else stereo.astype(np.float64)  # 1: the usual frame, every track a sample
            v_prior = np.ascontiguousarray(prior.x[:, 3:].T)
            sample = (v - v_prior) * (1.0 / dt) + prior.accel_in_mps2.T  # (3, N) this frame's a, m/s²
            pre = prior.P.reshape(-1, 36).T[_VV_ENTRIES]  # (4, N) P⁻ entries
            dP = pre - post
            noise = np.maximum(dP[0] + dP[2] + dP[3], 0.0) * ((((1.0 - lam) / dt) ** 2) * fed)
            if turn:
                fade: float | np.ndarray = math.exp(-dt / cfg.turn_tau_s)
                # h from the predicted velocity (the updated one holds this very correction); its
                # error makes ω h err by ω (ẑ × δv): that covariance, ω² R₉₀ P⁻_vv R₉₀', adds to
                # the sample's (errors in variables), or a poorly known range velocity would
                # feed a spurious turn through the well-measured cross-range direction
                w_in = tr.turn_rate
                wv = (w_in * w_in) * (dt * dt)
                d_info, d_moment = turn_rate_evidence(
                    v_prior.T, sample.T, dP[0] + wv * pre[2], dP[2] + wv * pre[0], dP[1] - wv * pre[1], scale=dt * dt
                )
                if not isinstance(fed, float):  # rows without a stereo update keep their turn longer
                    fade = np.where(stereo, fade, math.exp(-dt / max(cfg.turn_tau_s, self.config.one_view_turn_tau_s)))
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
            self._st.tracks = tr.with_(
                accel_mps2=m.T,
                accel_var=var,
                accel_in_mps2=a_in,
                accel_in_var=a_var,
                turn_info=info,
                turn_moment=moment,
                turn_rate=w,
            )
        else:
            self._st.tracks = tr.with_(accel_mps2=m.T, accel_var=var, accel_in_mps2=a_in, accel_in_var=a_var)
        # (a track without a stereo update this frame keeps its level: see adapt_process_noise)
        assert cfg.accel_std_mps2 is not None  # TrackerConfig.__post_init__ sets the motion model's default
        return np.sqrt(1.0 + (cfg.accel_level_gain / cfg.accel_std_mps2**2) * power)

    def adapt_process_noise(
        self,
        rows: np.ndarray,
        nis: np.ndarray,
        dof: np.ndarray,
        *,
        missed: np.ndarray | None,
        q_floor: np.ndarray | None = None,
    ) -> None:
        """Adjustable process noise (Bar-Shalom, Li & Kirubarajan 2001, §11.2): a track whose
        normalised innovation is well above its expectation is manoeuvring, so its white
        acceleration level goes up (up to ``adaptive_max_scale`` × the base); calm frames let
        it decay back to the base, but not below ``q_floor`` (len(rows),), the level its
        acceleration estimate implies. One scalar per track keeps the filter a plain CV
        filter (the prediction uses the calm level while a single camera updates the track)."""
        cfg = self.config
        hot = nis > cfg.adaptive_nis_factor * dof
        # (only after a stereo hit: a track kept alive by one camera has no range to lose)
        confirmed_miss = (
            None
            if missed is None
            else missed & (self._st.tracks.status != TENTATIVE) & ((self._st.tracks.hits & 1) == 1)
        )
        missing = confirmed_miss is not None and any_true(confirmed_miss)
        raised = q_floor is not None and any_true(q_floor > 1.0)
        if not any_true(hot) and not missing and not raised and self._st.tracks.q_scale.max(initial=1.0) <= 1.0:
            return  # all calm: nothing to raise or decay
        every = rows.size == len(self._st.tracks)  # (then ``missed`` is None: every track was updated)
        q = self._st.tracks.q_scale if every else self._st.tracks.q_scale[rows]
        q = np.where(hot, np.minimum(q * 1.5, cfg.adaptive_max_scale), np.maximum(q * 0.95, 1.0))
        if raised and q_floor is not None:
            q = np.minimum(np.maximum(q, q_floor), cfg.adaptive_max_scale)
        if not every:
            q_rows, q = q, self._st.tracks.q_scale.copy()
            q[rows] = q_rows
        if missing:
            # A confirmed track that found nothing in its gate may have started a manoeuvre the
            # gate was too tight for: open it fully for the next frame (it decays back if calm).
            q[confirmed_miss] = cfg.adaptive_max_scale
        self._st.tracks = self._st.tracks.with_(q_scale=q)
