"""Data passed between the tracker and its callers: one frame in, one frame out.

State order everywhere: ``[x, y, z, vx, vy, vz]`` in the world frame (m, m/s, z up).
Pixels are raw image pixels as recorded (before undistortion) unless a name says
``ideal`` (undistorted pinhole pixels).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from geometry.errors import InputError

POS = slice(0, 3)
VEL = slice(3, 6)
STATE_DIM = 6


@dataclass(frozen=True)
class CameraDetections:
    """All detections of one camera in one frame.

    Attributes
    ----------
    centers_px : (N, 2) float, raw image pixels (box centres).
    sizes_px : (N, 2) float, box width and height in pixels (0 for points).
    scores : (N,) float in [0, 1].
    obs_time_s : (N,) float64 exposure time of each detection (s) as the camera recorded
        it (detections.csv ``t_obs``), or None when not known (then the frame's time is
        the exposure time). The camera's ``time_offset_s`` is not applied here: the
        tracker adds it to put these times on the rig's common clock.
    """

    centers_px: np.ndarray
    sizes_px: np.ndarray
    scores: np.ndarray
    obs_time_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Validate as the CLI validates a detections.csv: ``InputError`` naming the field
        (and the row) for a wrong shape, a NaN or infinity, a negative size or a score
        outside [0, 1]. Sequences are taken as float64 arrays."""
        centers = _float_array(self.centers_px, "centers_px")
        n = centers.shape[0] if centers.ndim == 2 else -1
        if centers.ndim != 2 or centers.shape[1] != 2:
            raise InputError(f"CameraDetections.centers_px: must have shape (N, 2), got {centers.shape}")
        sizes = _float_array(self.sizes_px, "sizes_px")
        if sizes.shape != (n, 2):
            raise InputError(f"CameraDetections.sizes_px: must have shape ({n}, 2) like centers_px, got {sizes.shape}")
        scores = _float_array(self.scores, "scores")
        if scores.shape != (n,):
            raise InputError(f"CameraDetections.scores: must have shape ({n},) like centers_px, got {scores.shape}")
        checks = [
            ("centers_px", centers, -np.inf, np.inf),
            ("sizes_px", sizes, 0.0, np.inf),
            ("scores", scores, 0.0, 1.0),
        ]
        if self.obs_time_s is not None:
            obs = _float_array(self.obs_time_s, "obs_time_s")
            if obs.shape != (n,):
                raise InputError(
                    f"CameraDetections.obs_time_s: must have shape ({n},) like centers_px, got {obs.shape}"
                )
            checks.append(("obs_time_s", obs, -np.inf, np.inf))
            object.__setattr__(self, "obs_time_s", obs)
        for name, values, low, high in checks:
            _check_values(name, values, low, high)
        object.__setattr__(self, "centers_px", centers)
        object.__setattr__(self, "sizes_px", sizes)
        object.__setattr__(self, "scores", scores)

    @staticmethod
    def empty() -> CameraDetections:
        return CameraDetections(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))

    def __len__(self) -> int:
        return int(self.centers_px.shape[0])


@dataclass(frozen=True)
class FrameDetections:
    """Detections of one frame; ``views`` holds only the cameras that delivered this frame.

    A camera absent from ``views`` produced no image at this time (different frame
    rates, dropped frames); a camera present with zero rows saw nothing.
    """

    frame: int
    time_s: float
    views: Mapping[str, CameraDetections]

    def __post_init__(self) -> None:
        """``InputError`` naming the field for a non-integer frame, a time that is not a finite
        number, or views that are not camera name -> ``CameraDetections``."""
        if isinstance(self.frame, bool) or not isinstance(self.frame, (int, np.integer)):
            raise InputError(f"FrameDetections.frame: must be an integer, got {self.frame!r}")
        if isinstance(self.time_s, bool) or not isinstance(self.time_s, (int, float, np.integer, np.floating)):
            raise InputError(f"FrameDetections.time_s: must be a number of seconds, got {self.time_s!r}")
        if not math.isfinite(float(self.time_s)):
            raise InputError(f"FrameDetections.time_s: must be finite, got {self.time_s!r}")
        if not isinstance(self.views, Mapping):
            raise InputError(
                f"FrameDetections.views: must map camera names to CameraDetections, got {type(self.views).__name__}"
            )
        for name, view in self.views.items():
            if not isinstance(name, str) or not isinstance(view, CameraDetections):
                raise InputError(
                    f"FrameDetections.views[{name!r}]: must map a camera name (str) to CameraDetections, "
                    f"got {type(view).__name__}"
                )


def _float_array(value: object, name: str) -> np.ndarray:
    """``value`` as a float array (float arrays pass unchanged)."""
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":
        return value
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"CameraDetections.{name}: expected an array of numbers, got {type(value).__name__}") from None


def _check_values(name: str, values: np.ndarray, low: float, high: float) -> None:
    """``InputError`` naming the first row of ``values`` that is not finite or is out of [low, high]."""
    if values.size == 0:
        return
    flat = values.reshape(values.shape[0], -1) if values.ndim > 1 else values[:, None]
    finite = np.isfinite(flat).all(axis=1)
    with np.errstate(invalid="ignore"):
        inside = ((flat >= low) & (flat <= high)).all(axis=1)
    bad = np.flatnonzero(~(finite & inside))
    if bad.size:
        row = int(bad[0])
        allowed = (
            "finite" if np.isinf(low) and np.isinf(high) else f"finite and >= {low:g}" if np.isinf(high)
            else f"finite and in [{low:g}, {high:g}]"
        )  # fmt: skip
        raise InputError(f"CameraDetections.{name}[{row}]: must be {allowed}, got {values[row].tolist()}")


class TrackStatus(IntEnum):
    TENTATIVE = 0
    CONFIRMED = 1  # confirmed and updated by at least one camera this frame
    COASTING = 2  # confirmed, predicted only this frame


STATUS_NAMES = {
    TrackStatus.TENTATIVE: "tentative",
    TrackStatus.CONFIRMED: "confirmed",
    TrackStatus.COASTING: "coasting",
}


@dataclass(frozen=True)
class TrackEvent:
    """A lifecycle event: ``kind`` is one of born, confirmed, coasting, lost (retired, still
    re-acquirable), reacquired, deleted."""

    time_s: float
    frame: int
    track_id: int
    kind: str
    reason: str = ""


@dataclass(frozen=True)
class FrameResult:
    """What the tracker knows after one frame, for all live tracks (tentative included).

    Attributes
    ----------
    track_ids : (M,) int64, stable, never reused within one tracker.
    status : (M,) int8, values of ``TrackStatus``.
    states : (M, 6) posterior (or predicted, when coasting) state, world frame.
    covariances : (M, 6, 6) state covariance, symmetric positive definite.
    age_s : (M,) seconds since the track was born.
    time_since_update_s : (M,) seconds since the last camera update.
    nis : (M,) normalised innovation squared of this frame's update (NaN when not updated).
    nis_dof : (M,) degrees of freedom of that innovation (2 per camera used; 0 when not updated).
    camera_masks : (M,) int64 bit mask of the rig cameras (by rig order) that updated the track now.
    assignments : camera name -> (N_c,) int64 track id per detection of that camera (-1: unassigned).
    measurements_world : (K, 3) points triangulated this frame (from the views assigned to each
        track plus leftover stereo pairs), for display only.
    events : lifecycle events of this frame.
    mode_probs : (M, r) motion-model probabilities with ``motion="imm"`` (columns: CV, CA),
        else None.
    accel_level_mps2 : (M,) white-acceleration std (m/s²) each track's next prediction will
        use (the calm level times its current manoeuvre factor): the honest level for
        forecasting a track ahead (threat assessment, predicted locations); None when the
        tracker has a single level (fixed process noise, or the IMM).
    restarted : (M,) bool, True where this frame broke the track's state continuity while
        keeping its ID: its position was restarted at a fresh triangulation (a split-view merge
        or a restored second view) or a re-acquisition handed an old ID a new track's state.
        A smoother or any consumer that assumes one continuous filter must cut the span there.
    accel_input_mps2 : (M, 3) the acceleration (m/s², world) each track's next prediction
        takes as a known input (its shrunk acceleration and turn estimate), for a smoother
        that follows the filter's own model; None when the tracker feeds no input.
    predicted_states, predicted_covariances : (M, 6), (M, 6, 6) each track's prior of this
        frame: the prediction to this frame's time its update started from (``F x + G a`` and
        ``F P F' + Q`` with every process noise the predictor added, the line-of-sight noise of
        a one-camera track included); NaN rows for tracks born this frame. With ``states`` and
        ``covariances`` of the frame before, the moments a Rauch–Tung–Striebel smoother needs to
        follow the filter's own model exactly. None in results built by hand.
    """

    frame: int
    time_s: float
    track_ids: np.ndarray
    status: np.ndarray
    states: np.ndarray
    covariances: np.ndarray
    age_s: np.ndarray
    time_since_update_s: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    camera_masks: np.ndarray
    assignments: Mapping[str, np.ndarray] = field(default_factory=dict)
    measurements_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    events: tuple[TrackEvent, ...] = ()
    mode_probs: np.ndarray | None = None
    accel_level_mps2: np.ndarray | None = None
    restarted: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    accel_input_mps2: np.ndarray | None = None
    predicted_states: np.ndarray | None = None
    predicted_covariances: np.ndarray | None = None

    def reported(self) -> np.ndarray:
        """Boolean mask of the tracks that go into tracks.csv (confirmed or coasting)."""
        return self.status != int(TrackStatus.TENTATIVE)
