"""Each camera's pixel noise as the tracker uses it: the variances the gates, the update and
the stereo matcher take, estimated online from the tracks' innovations
(``tracker.pixel_noise.PixelNoiseEstimator``, ``pixel_noise="auto"``) or fixed
(``"fixed"``); and the update's stacked noise matrix ``R`` with its robust (Huber) and
merged-blob inflations. Variances in px² per image axis.
"""

from __future__ import annotations

import math

import numpy as np

from tracker.context import Role, TrackerContext
from tracker.measurement import isotropic_noise
from tracker.pixel_noise import HUBER_K2, PixelNoiseEstimator, huber_inflation
from tracker.small_arrays import any_true
from tracker.state import TrackerState
from tracker.track_table import TENTATIVE

_DEFAULT_PRIOR_WEIGHT = 20.0  # detections the default start of the pixel-noise estimate counts for
_DEFAULT_CAMERA_WEIGHT = 10.0  # detections a camera needs before its estimate leaves the rig's pooled one
_GIVEN_PRIOR_WEIGHT = 500.0  # both, when the user gives the noise (``pixel_sigma_px``)


class CameraNoise(Role):
    """``sigma2 (V,)``: each camera's σ² in use (px²); ``uniform``: their common value while
    all cameras share it (else None), ``R_px = uniform · I₂``."""

    def __init__(self, ctx: TrackerContext, state: TrackerState) -> None:
        super().__init__(ctx, state)
        cfg = self.config
        V = len(self._cameras)
        # A value the user gives counts as a firm prior (the data still move it over hundreds
        # of detections); the default start is a weak one, which the first tracks overrule.
        given = cfg.pixel_sigma_px is not None
        self._estimator = (
            PixelNoiseEstimator(
                V,
                prior_sigma_px=cfg.initial_pixel_sigma_px,
                tau_s=self.config.pixel_noise_memory_s,
                prior_weight=_GIVEN_PRIOR_WEIGHT if given else _DEFAULT_PRIOR_WEIGHT,
                camera_weight=_GIVEN_PRIOR_WEIGHT if given else _DEFAULT_CAMERA_WEIGHT,
            )
            if cfg.pixel_noise == "auto"
            else None
        )
        self.sigma2 = np.full(V, cfg.initial_pixel_sigma_px**2)
        self.uniform: float | None = float(self.sigma2[0])
        self.R_px = np.eye(2) * self.uniform
        self._refreshed_s: float | None = None  # data time of the last refresh
        self._buffer: list[tuple] = []  # (views, innovations, A) kept since the last refresh

    def measurement_noise(self, cams: list[int], rows: np.ndarray, whole: bool) -> tuple[np.ndarray, bool]:
        """The stacked pixel noise ``R`` of the update over cameras ``cams`` ((m, m) shared, or
        (N', m, m) per track) and whether it is ``σ² I``.

        Each camera's variance is its current estimate; a detection whose innovation lies
        beyond the χ²₂ 99 % point has its variance inflated by ``sqrt(m² / k²)`` (Huber's
        weight: a heavy-tailed detector error moves the track by a bounded amount); a
        detection that may be two drones merged gets half their separation more
        (``tracker.data_association``)."""
        m = 2 * len(cams)
        uniform = self.uniform
        var = None  # (N', C) per-track variances, when they differ from the cameras'
        m2 = self._st.assigned_m2
        if m2 is not None:
            m2 = m2[:, cams] if whole else m2[np.ix_(rows, np.asarray(cams))]
            if any_true(m2 > HUBER_K2):
                var = huber_inflation(m2) * self.sigma2[cams]
        extra = (
            None
            if self._st.merged_var is None
            else self._st.merged_var[:, cams]
            if whole
            else self._st.merged_var[np.ix_(rows, np.asarray(cams))]
        )
        if extra is not None and any_true(extra > 0):
            var = (self.sigma2[cams] if var is None else var) + extra
        if var is not None:
            return np.repeat(var, 2, axis=1)[:, :, None] * np.eye(m), False
        if uniform is not None:
            return isotropic_noise(m, math.sqrt(uniform)), True
        return np.diag(np.repeat(self.sigma2[cams], 2)), False

    def refresh(self, t: float) -> None:
        """Keep this frame's innovations of confirmed tracks for the pixel-noise estimate and,
        every ``pixel_noise_refresh_s`` of data time, feed what was kept to it and put the new
        per-camera σ² to use in the gates, updates and matcher."""
        if self._estimator is None:
            return
        if self._st.noise_obs is not None:
            rows, views, y, A = self._st.noise_obs
            # Confirmed tracks only (a tentative one may be clutter). Manoeuvring ones stay in:
            # their larger state part A is in the model, and leaving them out would bias the
            # estimate low (an estimate below the truth raises the NIS, which raises the level).
            keep = self._st.tracks.status[rows] != TENTATIVE
            if self._st.merged_var is not None:
                keep &= self._st.merged_var[rows, views] <= 0
            if any_true(keep):
                self._buffer.append((views[keep], y[keep], A[keep]))
        # (a millisecond of slack: times read back from a file at microsecond precision must
        # refresh on the same frames as the exact ones)
        if self._refreshed_s is not None and t - self._refreshed_s < self.config.pixel_noise_refresh_s - 1e-3:
            return
        if self._buffer:
            views, y, A = (np.concatenate(parts) for parts in zip(*self._buffer))
            self._buffer = []
            self._estimator.observe(t, views, y, A)
            self._set_variance(self._estimator.variance_px2)
        self._refreshed_s = t

    def _set_variance(self, var: np.ndarray) -> None:
        self.sigma2 = np.array(var, np.float64)
        self.uniform = float(var[0]) if np.all(var == var[0]) else None
        if self.uniform is not None:
            self.R_px = np.eye(2) * self.uniform
        self._matcher.set_pixel_sigma(float(np.sqrt(self.sigma2.max())))

    @property
    def estimating(self) -> bool:
        """Whether the noise is estimated from the data (``pixel_noise="auto"``)."""
        return self._estimator is not None

    @property
    def sigma_px(self) -> dict[str, float]:
        """Camera name -> the detection noise (px per axis) the tracker uses now (estimated
        with ``pixel_noise="auto"``)."""
        return {name: float(math.sqrt(v)) for name, v in zip(self._names, self.sigma2)}
