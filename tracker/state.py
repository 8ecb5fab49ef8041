"""``TrackerState``: what the tracker's roles share and hand on, frame to frame.

Between frames: the live tracks, the dormant (retired, re-acquirable) ones, the clock and
the bookkeeping of ghost heirs, lost views and recent births. Within a frame: by-products
of one role that a later one reads (the association's Mahalanobis distances, the
exposure-time offsets, the streaks before the lifecycle). Plus the small queries of the
track table several roles ask (how long one camera alone has seen a track; whether a point
lies in a track's gate).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tracker.small_arrays import filled
from tracker.track_table import TrackTable


@dataclass(eq=False)
class TrackerState:
    """Mutable state of one tracker (rows of ``tracks`` are the live tracks)."""

    tracks: TrackTable
    dormant: TrackTable  # retired confirmed tracks, re-acquirable
    dormant_state_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # time each dormant state refers to
    next_id: int = 1
    time: float | None = None  # the latest frame's time (s)
    frame: int | None = None
    dt: float = 0.0  # the latest frame interval (s)
    heir_of: dict[int, int] = field(default_factory=dict)  # new track ID -> ID of the ghost it replaced
    restore_seen: dict[int, tuple] = field(
        default_factory=dict
    )  # track ID -> (time, point, cov) of a lost view's candidate
    # (track ID, view) -> (time, innovation (2,) px) of a lost view's first detection, held
    view_holds: dict[tuple[int, int], tuple] = field(default_factory=dict)
    # births of the last ``TWO_POINT_WINDOW_S``: positions (m), covariances (m²), times (s)
    recent_births: tuple = field(default_factory=lambda: (np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0)))
    alive_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # pre-lifecycle rows kept
    # --- this frame's, set by one role for the next ones
    delivered: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (V,) cameras with an image
    view_shift: np.ndarray | None = None  # (V,) median exposure time minus frame time (s), None: none
    det_shift: dict[int, np.ndarray] = field(default_factory=dict)  # view -> (n,) per-detection offsets (s)
    assigned_m2: np.ndarray | None = None  # (N, V) Mahalanobis² of each assigned detection
    noise_obs: tuple | None = None  # (rows, views, innovations, A) for the pixel-noise estimate
    merged_var: np.ndarray | None = None  # (N, V) extra pixel variance of possibly merged blobs
    # columns of the tracks as they were before the lifecycle
    pre_streak: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pre_status: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pre_swap: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pre_born_s: np.ndarray = field(default_factory=lambda: np.zeros(0))


def one_view_span(tracks: TrackTable, t: float) -> np.ndarray:
    """(N,) seconds since a second camera last updated each track (how long its range has been
    dead-reckoned); inf for one that never had two."""
    return seen_span(tracks.view_seen_s, t)


def seen_span(seen: np.ndarray, t: float) -> np.ndarray:
    """:func:`one_view_span` of per-camera last-update times ``seen (n, V)``."""
    if seen.shape[1] < 2:
        return filled(seen.shape[0], np.inf)
    second = -np.partition(-seen, 1, axis=1)[:, 1]  # the second most recent camera's last update
    return t - second


def point_fits(
    tracks: TrackTable,
    gate_chi2: float,
    row: int,
    position: np.ndarray,
    covariance: np.ndarray,
    *,
    slack_m: float = 0.0,
) -> bool:
    """Whether a triangulated point ``position (3,)`` (m, covariance (3, 3)) lies inside the 3D
    χ² gate of track ``row``'s state, widened isotropically by ``slack_m`` (std, m) for motion
    the model did not expect."""
    diff = tracks.x[row, :3] - position
    S = tracks.P[row, :3, :3] + covariance
    if slack_m > 0:
        S = S + np.eye(3) * slack_m * slack_m
    return float(diff @ np.linalg.solve(S, diff)) < gate_chi2
