"""Tracker configuration: one frozen, validated value with units in the field names."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from geometry.errors import InputError
from tracker.chi_square import chi2_quantile
from tracker.imm import ImmConfig

_INT_FIELDS = ("confirm_hits", "confirm_window", "iekf_iterations")
# Infinity is a meaningful setting for limits (never retire, no range limit), not for noises.
_FINITE_FIELDS = (
    "pixel_sigma_px",
    "accel_std_mps2",
    "init_speed_std_mps",
    "epipolar_gate_sigmas",
    "size_ratio_sigma",
    "accel_tau_s",
    "accel_level_gain",
    "turn_tau_s",
    "max_turn_rate_radps",
    "one_view_accel_mps2",
    "manoeuvre_accel_mps2",
    "multiview_window_s",
    "consider_after_s",
    "pixel_noise_memory_s",
    "pixel_noise_refresh_s",
    "restore_max_one_view_s",
    "restore_repeat_s",
    "ghost_heir_max_dist_m",
    "two_point_window_s",
    "unseen_turn_rate_radps",
    "one_view_turn_tau_s",
    "swap_probe_age_s",
    "one_view_hold_s",
    "reacquire_decouple_s",
)


#: Where the online pixel-noise estimate starts without a prior (px): high on purpose.
AUTO_START_PIXEL_SIGMA_PX = 2.0


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of ``MultiDroneTracker``.

    Attributes
    ----------
    pixel_noise : ``"auto"`` (default): each camera's detection noise is estimated online from
        the innovations of the tracks (``tracker.pixel_noise``), ``pixel_sigma_px`` its prior;
        ``"fixed"``: ``pixel_sigma_px`` is taken as the truth for every camera. With ``"auto"``
        the box-size noise of the stereo size cue is estimated too (``tracker.box_size_noise``),
        ``size_ratio_sigma`` its prior; with ``"fixed"`` that is taken as the truth.
    pixel_sigma_px : std of a detection centre per image axis (px): the prior / starting value
        of the estimate with ``pixel_noise="auto"`` (None: 2 px, a deliberately high start,
        since an estimate below the truth truncates innovations at the gates), the value
        with ``"fixed"`` (None: 1 px).
    accel_std_mps2 : white-noise acceleration std per axis of the constant-velocity model
        when calm (m/s², default 0.6 with CV, 1.0 with the IMM); manoeuvres are taken by the adaptive level and the
        acceleration estimate below (CV) or by the IMM's constant-acceleration model.
    gate_prob : probability mass inside the association gates (chi-square quantile).
    init_speed_std_mps : prior std of each velocity component of a new track (m/s).
    confirm_hits, confirm_window : a tentative track is confirmed after ``confirm_hits``
        stereo hits (frames updated by ≥ 2 cameras) within its first ``confirm_window`` frames.
    max_coast_secs : a confirmed track with no update for longer is retired.
    tentative_max_coast_secs : same for tentative tracks.
    reacquire_secs : retired tracks stay re-acquirable (their ID handed to a new track that
        starts where they are predicted) for this long (s; real flights leave every view for
        several seconds).
    reacquire_decouple_s : after this long unseen (s), a retired track's position and velocity
        are gated separately (the constant-velocity link between their errors no longer holds
        once the drone has turned or stopped out of view).
    min_range_m, max_range_m : admissible range of new tracks from the rig centre.
    iekf_iterations : relinearisations of the image-space update (1 = plain EKF).
    epipolar_gate_sigmas : leftover stereo pairs must lie within this many pixel sigmas
        of each other's epipolar line.
    size_ratio_sigma : relative std of detection box sizes, for the stereo size cue
        (0 turns the cue off); with ``pixel_noise="auto"`` the prior of its online estimate.
    min_drone_size_m, max_drone_size_m : size range of the objects tracked (m); a new
        stereo pair whose boxes imply an object far outside it (beyond the box-noise
        allowance) is a wrong pairing and starts no track. The default fits small UAS.
    adaptive_max_scale, adaptive_nis_factor : with ``motion="cv"``, a track whose NIS
        exceeds ``adaptive_nis_factor`` × its degrees of freedom raises its acceleration level
        by 1.5× a frame, up to ``adaptive_max_scale`` × ``accel_std_mps2``, and lets it decay
        back by 5 % a frame (1 turns this off, and the acceleration estimate with it). While only
        one camera updates a track, the raised level applies across that camera's line of
        sight only: one view says nothing about motion in range, and a raised level there
        would just let the unobserved range run away.
    accel_tau_s, accel_level_gain : with ``motion="cv"`` and adaptation on, each track keeps a
        running estimate of its acceleration (an exponential average, time constant
        ``accel_tau_s`` s, of the velocity changes its stereo updates settle on; 0 turns it
        off). Its significant part (shrunk by its noise, James–Stein) is fed into the
        prediction as a known input, its error variance added to the covariance, so a
        sustained manoeuvre (a turn, a long acceleration) does not lag; and it keeps the
        adaptive level at least ``sqrt(1 + accel_level_gain · |a|² / accel_std_mps2²)``.
    turn_tau_s, max_turn_rate_radps : with the acceleration estimate on, each track also
        estimates its horizontal turn rate (weighted least squares over its stereo updates,
        faded with time constant ``turn_tau_s`` s; 0 turns it off), and the turning part of
        its acceleration input turns with its velocity, at most ``max_turn_rate_radps``
        rad/s: a coordinated turn is then predicted without lag and without raising the
        adaptive level, and a far drone's turn is read off its cross-range motion.
    one_view_accel_mps2 : white-acceleration std (m/s²) along the line of sight of a confirmed
        track that one camera alone updates (its range is unobserved and grows at this level),
        and of a retired track's prediction while it waits to be re-acquired (nobody sees it).
    reacquire_max_dist_m : an absolute cap (m) on how far a new track may be from a retired or
        coasting track's prediction to take its ID; the gate itself is the 6-D χ² gate of
        the prediction's covariance (grown at ``one_view_accel_mps2``, or 2 g for a coasting
        track). Infinite by default: the covariance decides.
    max_speed_mps : a track faster than this is implausible for a drone and is deleted
        (a range runaway when only one camera sees it, or a bad initialisation).
    manoeuvre_accel_mps2 : the acceleration (m/s², default 2 g) a drone may show beyond its
        motion model: the slack of the re-acquisition, lost-view and two-point-velocity gates
        (held over the time a track went unseen or unpaired).
    multiview_window_s : detections of one drone by two cameras this close in time (s) make
        a stereo hit, on rigs whose cameras do not deliver together.
    consider_after_s : after this long (s) with one camera alone, that camera's updates hold
        the track's range as a consider parameter (``tracker.update``).
    pixel_noise_memory_s, pixel_noise_refresh_s : the pixel-noise estimate's memory (s; it
        follows a camera whose noise changes) and the data time between its refreshes (s).
    restore_max_one_view_s, restore_repeat_s : a confirmed track's lost view is sought while it
        has had one view for at most ``restore_max_one_view_s`` (s), from a candidate that
        repeats within ``restore_repeat_s`` (s); a one-view track's ID passes to a new
        multi-view track only after ``restore_repeat_s`` of one view.
    ghost_heir_max_dist_m : a ghost's heir (the new track that takes its ID) lies within this
        distance of it (m).
    two_point_window_s : births this recent (s) may give a new birth its velocity (two-point
        differencing).
    unseen_turn_rate_radps, one_view_turn_tau_s : a drone that one camera alone follows may be
        turning at this rate along its ray (rad/s: range noise of a one-view track), and its
        turn-rate estimate fades with this time constant (s) while no second camera sees it.
    one_view_hold_s : how long (s) an unseen manoeuvre of a one-view track is taken to hold
        (about a turn's span): its range and range-rate uncertainty grow as a held
        acceleration's (velocity ∝ T) up to this span, then as white noise's (velocity ∝ √T).
    swap_probe_age_s : two-camera tracks this young (s since birth) are probed for a crossed
        or exchanged pairing (``tracker.swap``); older ones only while their detections lie
        off each other's epipolar lines. 0.48 s: 15 frames at 30 fps.
    motion : ``"cv"`` (constant velocity, white-noise acceleration) or ``"imm"`` (an
        interacting multiple model of CV and constant acceleration; its CV model uses
        ``accel_std_mps2``, the rest comes from ``imm``).
    imm : settings of the IMM (used when ``motion == "imm"``).
    """

    pixel_sigma_px: float | None = None
    pixel_noise: str = "auto"
    accel_std_mps2: float | None = None
    gate_prob: float = 0.9999
    init_speed_std_mps: float = 4.0
    confirm_hits: int = 3
    confirm_window: int = 5
    max_coast_secs: float = 1.0
    tentative_max_coast_secs: float = 0.15
    reacquire_secs: float = 15.0
    reacquire_decouple_s: float = 2.0
    reacquire_max_dist_m: float = math.inf
    min_range_m: float = 0.3
    max_range_m: float = 1000.0
    iekf_iterations: int = 2
    epipolar_gate_sigmas: float = 4.0
    size_ratio_sigma: float = 0.3
    min_drone_size_m: float = 0.1
    max_drone_size_m: float = 1.0
    max_speed_mps: float = 60.0
    one_view_accel_mps2: float = 3.0
    adaptive_max_scale: float = 10.0
    adaptive_nis_factor: float = 2.0
    accel_tau_s: float = 0.3
    accel_level_gain: float = 8.0
    turn_tau_s: float = 1.0
    max_turn_rate_radps: float = 2.0
    manoeuvre_accel_mps2: float = 19.6
    multiview_window_s: float = 0.1
    consider_after_s: float = 0.1
    pixel_noise_memory_s: float = 10.0
    pixel_noise_refresh_s: float = 0.25
    restore_max_one_view_s: float = 1.0
    restore_repeat_s: float = 0.2
    ghost_heir_max_dist_m: float = 3.0
    two_point_window_s: float = 0.25
    unseen_turn_rate_radps: float = 0.3
    one_view_turn_tau_s: float = 4.0
    one_view_hold_s: float = 3.0
    swap_probe_age_s: float = 0.48
    motion: str = "cv"
    imm: ImmConfig = field(default_factory=lambda: ImmConfig(ca_jerk_psd_m2s5=50.0))

    def __post_init__(self) -> None:
        positive = (
            "pixel_sigma_px",
            "accel_std_mps2",
            "init_speed_std_mps",
            "max_coast_secs",
            "max_speed_mps",
            "adaptive_nis_factor",
            "max_range_m",
            "epipolar_gate_sigmas",
            "reacquire_max_dist_m",
            "max_turn_rate_radps",
            "manoeuvre_accel_mps2",
            "pixel_noise_memory_s",
            "pixel_noise_refresh_s",
            "restore_max_one_view_s",
            "restore_repeat_s",
            "ghost_heir_max_dist_m",
            "one_view_turn_tau_s",
            "one_view_hold_s",
        )
        if self.pixel_noise not in ("auto", "fixed"):
            raise InputError(f"tracker config pixel_noise: must be 'auto' or 'fixed', got {self.pixel_noise!r}")
        if self.motion not in ("cv", "imm"):
            raise InputError(f"tracker config motion: must be 'cv' or 'imm', got {self.motion!r}")
        if self.accel_std_mps2 is None:
            object.__setattr__(self, "accel_std_mps2", 0.6 if self.motion == "cv" else 1.0)
        if not isinstance(self.imm, ImmConfig):
            raise InputError(f"tracker config imm: must be an ImmConfig, got {type(self.imm).__name__}")
        for f in fields(self):
            if f.name in ("motion", "imm", "pixel_noise") or (
                f.name == "pixel_sigma_px" and self.pixel_sigma_px is None
            ):
                continue
            value = getattr(self, f.name)
            integral = f.name in _INT_FIELDS
            allowed = (int, np.integer) if integral else (int, float, np.integer, np.floating)
            if isinstance(value, bool) or not isinstance(value, allowed):
                kind = "an integer" if integral else "a number"
                raise InputError(f"tracker config {f.name}: must be {kind}, got {value!r}")
            if value != value:
                raise InputError(f"tracker config {f.name}: must be a number, got nan")
        for name in _FINITE_FIELDS:
            if getattr(self, name) is None:
                continue
            if not np.isfinite(getattr(self, name)):
                raise InputError(f"tracker config {name}: must be finite, got {getattr(self, name)}")
        for name in positive:
            if getattr(self, name) is None:
                continue
            if not getattr(self, name) > 0:
                raise InputError(f"tracker config {name}: must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.gate_prob < 1.0:
            raise InputError(f"tracker config gate_prob: must be in (0, 1), got {self.gate_prob}")
        if not 1 <= self.confirm_hits <= self.confirm_window <= 32:
            raise InputError(
                f"tracker config confirm_hits/confirm_window: need 1 <= hits <= window <= 32, "
                f"got {self.confirm_hits}/{self.confirm_window}"
            )
        if self.iekf_iterations < 1:
            raise InputError(f"tracker config iekf_iterations: must be >= 1, got {self.iekf_iterations}")
        for name in (
            "tentative_max_coast_secs",
            "reacquire_secs",
            "reacquire_decouple_s",
            "min_range_m",
            "size_ratio_sigma",
            "accel_tau_s",
            "one_view_accel_mps2",
            "multiview_window_s",
            "consider_after_s",
            "two_point_window_s",
            "unseen_turn_rate_radps",
            "swap_probe_age_s",
            "accel_level_gain",
            "turn_tau_s",
        ):
            if getattr(self, name) < 0:
                raise InputError(f"tracker config {name}: must be >= 0, got {getattr(self, name)}")
        if not self.adaptive_max_scale >= 1.0:
            raise InputError(f"tracker config adaptive_max_scale: must be >= 1, got {self.adaptive_max_scale}")
        if not 0 <= self.min_drone_size_m < self.max_drone_size_m:
            raise InputError(
                f"tracker config min_drone_size_m/max_drone_size_m: need 0 <= min < max, got "
                f"{self.min_drone_size_m}/{self.max_drone_size_m}"
            )
        if self.min_range_m >= self.max_range_m:
            raise InputError(
                f"tracker config min_range_m: must be < max_range_m ({self.max_range_m}), got {self.min_range_m}"
            )

    @property
    def initial_pixel_sigma_px(self) -> float:
        """The pixel noise (px) the tracker starts from: ``pixel_sigma_px``, or its default."""
        if self.pixel_sigma_px is not None:
            return float(self.pixel_sigma_px)
        return AUTO_START_PIXEL_SIGMA_PX if self.pixel_noise == "auto" else 1.0

    @property
    def n_models(self) -> int:
        """Motion models per track: 0 for the plain CV filter, 2 for the IMM."""
        return 2 if self.motion == "imm" else 0

    def gate_chi2(self, dof: int) -> float:
        """Chi-square gate for a ``dof``-dimensional innovation at ``gate_prob``."""
        return chi2_quantile(self.gate_prob, dof)
