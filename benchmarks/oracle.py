"""An oracle bound for the tracker: the same filter, fed the true association.

For each true drone, a constant-velocity extended Kalman filter updated in image space
(the tracker's own pieces: ``tracker.motion.cv_transition`` / ``cv_process_noise`` for F
and Q, ``tracker.kalman.predict`` / ``iterated_update`` for the steps) is given exactly
that drone's detections (the simulator's ``truth_id``; clutter, ``truth_id == -1``, never
reaches it) and nothing else. What it knows that the tracker does not:

- the association (no missed pairings, no ghosts, no ID switches);
- the true pixel noise of every camera (from the scenario's meta), where the tracker runs
  at default settings and has to estimate it. Where the meta describes heavy-tailed noise
  (a Gaussian core of std ``pixel_sigma_px`` and a share ``outlier_fraction`` of detections
  ``outlier_scale`` times wider, as ``scenarios.random_suite`` draws it), each detection's
  noise is taken as the component more probable given its innovation (the maximum a
  posteriori choice between the two Gaussians, from the predicted innovation covariance):
  a core detection gets the core std, an outlier the wide one. The errors' cap
  (``max_error_px``) is ignored.

Timing. Each detection is used at its own exposure time: ``DetectionTable.t_obs_s`` when
the table has that column (the true exposure time), else the frame time ``time_s``. Within
a frame the detections are taken in time order; a filter is predicted to each observation
time and updated there, a drone's detections with equal times (a synchronised rig) in one
stacked multi-view update, as the tracker does. A detection older than its filter's time
(out of sequence) is applied at the filter's time. A filter's own time is the time of its
last observation; the row reported at each frame is a prediction of it to the frame time
(a copy: the filter is not moved), backwards when the exposure came after the frame time.

Initialisation. A drone's filter starts at the first moment two cameras have seen it within
``pair_window_s`` (50 ms): the latest detection of each camera within the window is
triangulated (DLT + Gauss-Newton, ``geometry.triangulation``), and the filter is started
at the earliest of those times with that position, a broad position prior (``prior_scale``
= 5 times the first-order triangulation std, plus the distance an ``init_speed_std_mps``
drone covers over the window) and zero velocity with std ``init_speed_std_mps`` (the
tracker's default, 4 m/s); then the window's detections are applied in time order. The
prior mean comes from the same detections, but with 5x the triangulation std it carries
1/25 of their information, so the double use is negligible.

Lifecycle, as the tracker's (its defaults): a filter without an update for more than
``max_coast_secs`` (1 s) is dropped; an update whose NIS is outside the tracker's gate
(the chi-square quantile ``gate_prob``, 0.9999, of its dof) is not applied, and after
``max_gate_misses`` (3) such detections of one camera in a row the filter is dropped (it
has diverged: over a long one-camera stretch the range drifts, and when a second camera
sees the drone again its detections no longer fit while the first camera's still do); a
filter faster than ``max_speed_mps`` (60 m/s) is dropped.
A dropped drone is restarted as above when two cameras see it again; its track id stays
the drone id (an oracle never switches).

Process noise (this is the choice the issue leaves open): the tracker's default calm level
(``TrackerConfig().accel_std_mps2``, 0.6 m/s^2 per axis) with the tracker's adaptive rule:
an update whose NIS exceeds ``adaptive_nis_factor`` (2) times its degrees of freedom raises
the level 1.5x, up to ``adaptive_max_scale`` (10) times calm, and the level decays back by
5 % per 1/30 s; while fewer than two cameras have updated the filter within
``pair_window_s``, the calm level applies and nothing raises it (the tracker's rule: one
view does not observe range, and a raised level would let the range run away). No
acceleration or turn-rate input is fed into the prediction (the tracker's CV filter has
those), so on sustained turns the tracker can beat this bound; nor is the range along a lone
camera's ray held fixed (the tracker treats it as a consider parameter), so over a long
one-camera stretch this filter's range drifts further than the tracker's.

Rows are emitted at every frame time at which a drone's filter is live, in the columns of
``swarmtrack.pipeline.collect_tracks`` (frame, time_s, track_id, position, velocity,
status, covariance), so ``scenarios.metrics.evaluate`` scores them like tracker output.
Status is ``confirmed`` in frames that updated the drone and ``coasting`` otherwise.

All drones are filtered together, batched over the drones each image shows (one camera
image is one exposure time for every drone in it). Pure numpy (plus the project's geometry
and tracker functions).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from geometry.errors import InputError
from geometry.rig import Rig
from geometry.triangulation import triangulate, triangulation_covariance
from tracker import kalman
from tracker.config import TrackerConfig
from tracker.motion import cv_process_noise, cv_transition

_SAME_TIME_S = 1e-9  # detections this close in time form one (stacked) update
_DECAY_PER_FRAME = 0.95  # the tracker's adaptive level decays 5 % a frame (at 30 fps)
_DECAY_FRAME_S = 1.0 / 30.0
_COLUMNS = ("frame", "time_s", "track_id", "position", "velocity", "status", "covariance")


@dataclass(frozen=True)
class OracleConfig:
    """Settings of the oracle filter (defaults: the tracker's, see the module docstring).

    Attributes
    ----------
    accel_std_mps2 : calm white-noise acceleration std per axis (m/s^2).
    adaptive_max_scale : the adaptive level's ceiling, times calm (1 = fixed level).
    adaptive_nis_factor : an update with NIS above this times its dof raises the level.
    init_speed_std_mps : prior std of each velocity component at initialisation (m/s).
    pair_window_s : two cameras' detections this close in time start a filter (s).
    prior_scale : the initial position std is this times the triangulation std.
    max_coast_secs : a filter with no update for longer is dropped (s).
    gate_prob : an update with NIS beyond this chi-square quantile of its dof is not applied.
    max_gate_misses : this many such detections of one camera in a row drop the filter.
    max_speed_mps : a filter faster than this is dropped.
    iekf_iterations : linearisations of the image-space update (as the tracker's).
    """

    accel_std_mps2: float = TrackerConfig().accel_std_mps2
    adaptive_max_scale: float = TrackerConfig().adaptive_max_scale
    adaptive_nis_factor: float = TrackerConfig().adaptive_nis_factor
    init_speed_std_mps: float = TrackerConfig().init_speed_std_mps
    pair_window_s: float = 0.05
    prior_scale: float = 5.0
    max_coast_secs: float = TrackerConfig().max_coast_secs
    gate_prob: float = TrackerConfig().gate_prob
    max_gate_misses: int = 3
    max_speed_mps: float = TrackerConfig().max_speed_mps
    iekf_iterations: int = TrackerConfig().iekf_iterations

    def __post_init__(self) -> None:
        for name in (
            "accel_std_mps2",
            "init_speed_std_mps",
            "pair_window_s",
            "prior_scale",
            "max_coast_secs",
            "adaptive_nis_factor",
            "max_speed_mps",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"oracle config {name}: must be a finite number > 0, got {value!r}")
        if not self.adaptive_max_scale >= 1.0:
            raise InputError(f"oracle config adaptive_max_scale: must be >= 1, got {self.adaptive_max_scale!r}")
        if not 0.0 < self.gate_prob < 1.0:
            raise InputError(f"oracle config gate_prob: must be in (0, 1), got {self.gate_prob!r}")
        for name in ("iekf_iterations", "max_gate_misses"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"oracle config {name}: must be an integer >= 1, got {value!r}")

    def gate_chi2(self, max_dof: int) -> np.ndarray:
        """(max_dof + 1,) gate thresholds by degrees of freedom (the tracker's ``gate_chi2``; inf at 0)."""
        tracker = TrackerConfig(gate_prob=self.gate_prob)
        return np.array([math.inf] + [tracker.gate_chi2(d) for d in range(1, max_dof + 1)])


# ----------------------------------------------------------------------------- scenario glue


@dataclass(frozen=True)
class PixelNoise:
    """Per-camera pixel noise, in rig order: a Gaussian core of std ``sigma_px`` (V,) per
    image axis (px) and, with probability ``outlier_fraction`` (V,), a Gaussian
    ``outlier_scale`` (V,) times wider (0 and 1: plain Gaussian noise)."""

    sigma_px: np.ndarray
    outlier_fraction: np.ndarray = field(default=None)  # type: ignore[assignment]
    outlier_scale: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        sigma = np.atleast_1d(np.asarray(self.sigma_px, dtype=float))
        frac = np.zeros_like(sigma) if self.outlier_fraction is None else self.outlier_fraction
        scale = np.ones_like(sigma) if self.outlier_scale is None else self.outlier_scale
        frac = np.broadcast_to(np.asarray(frac, dtype=float), sigma.shape).copy()
        scale = np.broadcast_to(np.asarray(scale, dtype=float), sigma.shape).copy()
        if not np.all(np.isfinite(sigma) & (sigma > 0)):
            raise InputError(f"pixel noise sigma_px must be finite and > 0 for every camera, got {sigma.tolist()}")
        if not np.all((frac >= 0) & (frac < 1) & np.isfinite(scale) & (scale >= 1)):
            raise InputError(
                f"pixel noise outliers need 0 <= fraction < 1 and scale >= 1, got {frac.tolist()}, {scale.tolist()}"
            )
        object.__setattr__(self, "sigma_px", sigma)
        object.__setattr__(self, "outlier_fraction", frac)
        object.__setattr__(self, "outlier_scale", scale)

    @property
    def heavy_tailed(self) -> bool:
        return bool(np.any((self.outlier_fraction > 0) & (self.outlier_scale > 1)))


def scenario_pixel_noise(scenario: Any) -> PixelNoise:
    """The true pixel noise of each rig camera, from the scenario's meta.

    Looks, in this order, at ``meta["cameras"]`` (camera name -> dict with ``pixel_sigma_px``
    and optionally ``outlier_fraction`` / ``outlier_scale``, as ``scenarios.random_suite``
    writes it; or a list of such dicts with ``name``), ``meta["pixel_sigma_px_by_camera"]``
    or ``meta["params"]["pixel_sigma_px_by_camera"]`` (camera name -> px, or (V,) in rig
    order), ``meta["params"]["pixel_sigma_px"]`` (one number for all cameras: the catalog
    scenarios' Gaussian noise).

    Raises
    ------
    InputError
        When none of these is present or one lacks a camera.
    """
    meta = scenario.meta
    names = list(scenario.rig.names)
    params = meta.get("params", {})
    cams = meta.get("cameras")
    if isinstance(cams, Sequence) and not isinstance(cams, str) and all(isinstance(c, Mapping) for c in cams):
        cams = {c.get("name"): c for c in cams}
    if isinstance(cams, Mapping) and all(
        isinstance(cams.get(n), Mapping) and cams[n].get("pixel_sigma_px") is not None for n in names
    ):
        return PixelNoise(
            np.array([float(cams[n]["pixel_sigma_px"]) for n in names]),
            np.array([float(cams[n].get("outlier_fraction") or 0.0) for n in names]),
            np.array([float(cams[n].get("outlier_scale") or 1.0) for n in names]),
        )
    for c in (
        meta.get("pixel_sigma_px_by_camera"),
        params.get("pixel_sigma_px_by_camera"),
        params.get("pixel_sigma_px"),
    ):
        sig = _sigmas_from(c, names)
        if sig is not None:
            return PixelNoise(sig)
    raise InputError(
        f"scenario {meta.get('scenario')!r}: no pixel noise in meta (looked for cameras[].pixel_sigma_px,"
        " pixel_sigma_px_by_camera, params.pixel_sigma_px)"
    )


def scenario_pixel_sigmas(scenario: Any) -> np.ndarray:
    """(V,) the Gaussian core std (px) of each camera's pixel noise (:func:`scenario_pixel_noise`)."""
    return scenario_pixel_noise(scenario).sigma_px


def _sigmas_from(value: Any, names: list[str]) -> np.ndarray | None:
    if value is None:
        return None
    if isinstance(value, Mapping):
        if not all(n in value and value[n] is not None for n in names):
            return None
        out = np.array([float(value[n]) for n in names])
    elif np.ndim(value) == 0:
        out = np.full(len(names), float(value))
    else:
        out = np.asarray(value, dtype=float).reshape(-1)
        if out.size != len(names):
            return None
    return out


def scenario_frame_times(scenario: Any) -> np.ndarray:
    """(n_frames,) time of each frame of the common frame clock (s): ``frame / fps``,
    replaced by the truth table's ``time_s`` where it has the frame."""
    n = int(scenario.meta["n_frames"])
    times = np.arange(n) / float(scenario.meta["params"]["fps"])
    f = np.asarray(scenario.truth.frame)
    inside = (f >= 0) & (f < n)
    times[f[inside]] = np.asarray(scenario.truth.time_s)[inside]
    return times


def observation_times(detections: Any) -> np.ndarray:
    """(D,) exposure time of every detection: ``t_obs_s`` when the table has it, else ``time_s``."""
    t_obs = getattr(detections, "t_obs_s", None)
    return np.asarray(detections.time_s if t_obs is None else t_obs, dtype=float)


def scenario_oracle(scenario: Any, *, config: OracleConfig | None = None) -> dict[str, np.ndarray]:
    """:func:`oracle_tracks` of a ``scenarios.catalog.Scenario``, with its true noise and clock."""
    return oracle_tracks(
        scenario.rig,
        scenario.detections,
        frame_times_s=scenario_frame_times(scenario),
        pixel_sigma_px=scenario_pixel_noise(scenario),
        config=config,
    )


# ----------------------------------------------------------------------------- the filter


def oracle_tracks(
    rig: Rig,
    detections: Any,
    *,
    frame_times_s: np.ndarray,
    pixel_sigma_px: float | np.ndarray | PixelNoise,
    config: OracleConfig | None = None,
) -> dict[str, np.ndarray]:
    """Run the oracle filter of every true drone (see the module docstring).

    Parameters
    ----------
    rig : the cameras.
    detections : a ``DetectionTable`` (or columns ``frame, time_s, camera, centers_px,
        truth_id`` and optionally ``t_obs_s``); raw pixels.
    frame_times_s : (n_frames,) time of each frame (s); rows are reported at these times.
    pixel_sigma_px : the true noise std per image axis (px), one number or (V,) in rig order;
        or a :class:`PixelNoise` (heavy-tailed noise, per camera).
    config : :class:`OracleConfig` (default: the tracker's defaults).

    Returns
    -------
    The ``collect_tracks`` columns: ``frame (M,)``, ``time_s (M,)``, ``track_id (M,)`` (the
    drone id), ``position (M, 3)``, ``velocity (M, 3)``, ``status (M,)`` str,
    ``covariance (M, 3, 3)`` (position, m^2); sorted by frame, then track id.
    """
    cfg = config or OracleConfig()
    frame_times = np.asarray(frame_times_s, dtype=float).reshape(-1)
    names = list(rig.names)
    if isinstance(pixel_sigma_px, PixelNoise):
        noise = pixel_sigma_px
    else:
        noise = PixelNoise(np.broadcast_to(np.asarray(pixel_sigma_px, dtype=float), (len(names),)))
    if noise.sigma_px.shape != (len(names),):
        raise InputError(f"pixel noise must give {len(names)} cameras, got {noise.sigma_px.shape[0]}")
    truth_id = np.asarray(detections.truth_id)
    keep = np.flatnonzero((truth_id >= 0) & (np.asarray(detections.frame) < frame_times.size))
    lookup = {n: i for i, n in enumerate(names)}
    cam = np.array([lookup[str(c)] for c in np.asarray(detections.camera)[keep].tolist()], dtype=np.int64)
    frame = np.asarray(detections.frame)[keep]
    t_obs = observation_times(detections)[keep]
    centers = np.asarray(detections.centers_px, dtype=float)[keep]
    ideal = np.empty_like(centers)
    for v, c in enumerate(rig.cameras):
        sel = cam == v
        if sel.any():
            ideal[sel] = c.undistort(centers[sel])
    drone_ids, drone = np.unique(truth_id[keep], return_inverse=True)
    order = np.lexsort((cam, drone, t_obs, frame))  # frame, then time, then drone, then camera
    frame, t_obs, cam, drone, ideal = frame[order], t_obs[order], cam[order], drone[order], ideal[order]
    # one event = the detections of one frame at one time (one image; all views of a synchronised rig)
    new = np.r_[True, (np.diff(frame) != 0) | (np.diff(t_obs) > _SAME_TIME_S)] if frame.size else np.zeros(0, bool)
    starts = np.flatnonzero(new)
    bounds = np.r_[starts, frame.size]
    frame_cuts = np.searchsorted(frame[starts], np.arange(frame_times.size + 1))
    bank = _FilterBank(rig, noise, cfg, drone_ids.size)
    for f in range(frame_times.size):
        bank.updated[:] = False
        for e in range(frame_cuts[f], frame_cuts[f + 1]):
            lo, hi = bounds[e], bounds[e + 1]
            bank.observe(float(t_obs[lo]), drone[lo:hi], cam[lo:hi], ideal[lo:hi])
        bank.report(f, float(frame_times[f]))
    return bank.columns(drone_ids)


class _FilterBank:
    """The filters of all drones: state arrays over drones, stepped one event at a time."""

    _G_POWER = np.array([2.0, 2.0, 2.0, 1.0, 1.0, 1.0])

    def __init__(self, rig: Rig, noise: PixelNoise, cfg: OracleConfig, n_drones: int) -> None:
        self.rig, self.noise, self.cfg = rig, noise, cfg
        self.heavy_tailed = noise.heavy_tailed
        self.cameras = list(rig.cameras)
        self.core_var = noise.sigma_px**2
        self.projections = np.stack([c.projection for c in rig.cameras])
        self._F1_minus_I = cv_transition(1.0) - np.eye(6)
        self._Q1 = cv_process_noise(1.0, 1.0)
        D, V = n_drones, len(rig)
        self.gate = cfg.gate_chi2(2 * V)
        self.x = np.zeros((D, 6))
        self.P = np.tile(np.eye(6), (D, 1, 1))
        self.t = np.full(D, -math.inf)  # filter time: its last observation (s)
        self.t_upd = np.full(D, -math.inf)  # last applied update (s)
        self.live = np.zeros(D, bool)
        self.scale = np.ones(D)  # adaptive process-noise level, times calm
        self.misses = np.zeros((D, V), np.int64)  # per camera: its detections in a row outside the gate
        self.last_seen = np.full((D, V), -math.inf)  # per camera: its last applied update (s)
        self.pend_t = np.full((D, V), -math.inf)  # while not live: each camera's latest detection time
        self.pend_px = np.zeros((D, V, 2))
        self.updated = np.zeros(D, bool)  # updated in the current frame
        self.out: list[tuple] = []

    # -- events
    def observe(self, t: float, drone: np.ndarray, cam: np.ndarray, px: np.ndarray) -> None:
        """One event: detections ``px (K, 2)`` of drones ``drone (K,)`` by cameras ``cam (K,)``, all at ``t``."""
        stale = self.live & (t - self.t_upd > self.cfg.max_coast_secs)
        if stale.any():
            self._drop(np.flatnonzero(stale))
        if drone.size == 1:  # the usual event of an unsynchronised rig: one drone in one image
            rows, cams, z, valid = drone, cam, px[:, None, :], np.ones((1, 1), bool)
        else:
            rows, cams = np.unique(drone), np.unique(cam)
            z = np.zeros((rows.size, cams.size, 2))
            valid = np.zeros((rows.size, cams.size), bool)
            which, slot = np.searchsorted(rows, drone), np.searchsorted(cams, cam)
            z[which, slot] = px
            valid[which, slot] = True
        live = self.live[rows]
        if live.any():
            self._update(t, rows[live], cams, z[live], valid[live])
        waiting = ~self.live[rows]  # (also the filters this update just dropped)
        if waiting.any():
            r = rows[waiting]
            for j, c in enumerate(cams.tolist()):
                v = valid[waiting, j]
                self.pend_t[r[v], c] = t
                self.pend_px[r[v], c] = z[waiting, j][v]
            ready = np.sum(t - self.pend_t[r] <= self.cfg.pair_window_s, axis=1) >= 2
            for d in r[ready].tolist():
                self._start(d, t)

    def _start(self, d: int, t: float) -> None:
        """Start drone ``d``'s filter from its cameras' latest detections within the window of ``t``."""
        cfg = self.cfg
        views = np.flatnonzero(t - self.pend_t[d] <= cfg.pair_window_s)
        pix = np.full((1, len(self.rig), 2), np.nan)
        pix[0, views] = self.pend_px[d, views]
        X = triangulate(self.projections, pix, refine_iters=5)
        if not np.all(np.isfinite(X)):
            return
        valid = np.isfinite(pix[..., 0])
        C = triangulation_covariance(self.projections, X, pixel_sigma_px=self.noise.sigma_px[None, :], valid=valid)[0]
        if not np.all(np.isfinite(C)):
            return
        cam_time = {int(c): float(self.pend_t[d, c]) for c in views}
        span = max(cam_time.values()) - min(cam_time.values())
        self.x[d] = np.r_[X[0], 0.0, 0.0, 0.0]
        self.P[d] = 0.0
        self.P[d, :3, :3] = cfg.prior_scale**2 * C + (cfg.init_speed_std_mps * span) ** 2 * np.eye(3)
        self.P[d, 3:, 3:] = cfg.init_speed_std_mps**2 * np.eye(3)
        self.t[d] = self.t_upd[d] = min(cam_time.values())
        self.live[d], self.scale[d] = True, 1.0
        self.misses[d] = 0
        self.last_seen[d] = -math.inf
        pend_px = self.pend_px[d].copy()
        self.pend_t[d] = -math.inf
        groups: list[list[int]] = []  # the window's detections in time order, equal times together
        for c in sorted(cam_time, key=cam_time.__getitem__):
            if groups and cam_time[c] - cam_time[groups[-1][0]] <= _SAME_TIME_S:
                groups[-1].append(c)
            else:
                groups.append([c])
        for group in groups:
            if not self.live[d]:
                break
            g = np.array(sorted(group))
            self._update(cam_time[group[0]], np.array([d]), g, pend_px[g][None], np.ones((1, g.size), bool))

    def _drop(self, rows: np.ndarray) -> None:
        self.live[rows] = False
        self.t[rows] = self.t_upd[rows] = -math.inf
        self.scale[rows], self.misses[rows] = 1.0, 0
        self.last_seen[rows] = -math.inf
        self.pend_t[rows] = -math.inf

    # -- the filter steps
    def _levels(self, rows: np.ndarray, t: np.ndarray, last_seen: np.ndarray) -> np.ndarray:
        """(n,) white-acceleration std of each row: calm unless two cameras updated it within the window."""
        stereo = np.sum(t[:, None] - last_seen <= self.cfg.pair_window_s, axis=1) >= 2
        return self.cfg.accel_std_mps2 * np.where(stereo, self.scale[rows], 1.0)

    def _predicted(self, rows: np.ndarray, dt: np.ndarray, level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows' states predicted over ``dt (n,)`` s each (negative: backwards, with ``Q`` of ``|dt|``)."""
        x, P = self.x[rows], self.P[rows]  # (copies: fancy indexing)
        if dt.size == 1 or np.all(dt == dt[0]):  # one step for all: the tracker's own predict
            if dt[0] == 0.0:
                return x, P
            Q = cv_process_noise(abs(float(dt[0])), 1.0)[None] * np.square(level)[:, None, None]  # Q(σ) = σ² Q(1)
            return kalman.predict(x, P, cv_transition(float(dt[0])), Q)  # P = F P F' + Q
        # one step per row, from the same matrices: F(dt) = I + dt (F(1) - I), and
        # Q(dt) = G Q(1) G with G = diag(dt², dt², dt², dt, dt, dt) (Q's entries go as dt⁴, dt³, dt²)
        F = np.eye(6) + dt[:, None, None] * self._F1_minus_I
        g = np.abs(dt)[:, None] ** self._G_POWER
        Q = self._Q1 * (g[:, :, None] * g[:, None, :]) * np.square(level)[:, None, None]
        x = np.einsum("nij,nj->ni", F, x)
        P = kalman.symmetrize(F @ P @ F.swapaxes(-1, -2) + Q)  # P = F P F' + Q
        return x, P

    def _update(self, t: float, rows: np.ndarray, cams: np.ndarray, z: np.ndarray, valid: np.ndarray) -> None:
        """Predict ``rows`` to ``t`` and update them with ``z (n, k, 2)`` of cameras ``cams (k,)``."""
        cfg = self.cfg
        n, k = valid.shape
        everything = bool(valid.all())
        seen = self.last_seen[rows]  # (a copy: fancy indexing)
        seen[:, cams] = t if everything else np.where(valid, t, seen[:, cams])
        t_prev = self.t[rows]
        t_rows = np.maximum(t_prev, t)  # out of sequence: applied at the filter's time
        stereo = ((t_rows[:, None] - seen) <= cfg.pair_window_s).sum(axis=1) >= 2
        scale = self.scale[rows]
        dt = t_rows - t_prev
        x_pred, P_pred = self._predicted(rows, dt, cfg.accel_std_mps2 * np.where(stereo, scale, 1.0))
        scale = np.maximum(1.0, scale * _DECAY_PER_FRAME ** (dt / _DECAY_FRAME_S))
        self.t[rows] = t_rows
        cameras = [self.cameras[c] for c in cams.tolist()]

        def measure(positions: np.ndarray, _rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            if len(cameras) == 1:
                uv, J, _ = cameras[0].project_ideal_jacobian(positions)
                return uv, J
            hs, Js = zip(*(c.project_ideal_jacobian(positions)[:2] for c in cameras))
            return np.concatenate(hs, axis=1), np.concatenate(Js, axis=1)

        h0, J0 = measure(x_pred[:, :3], rows)
        var = np.broadcast_to(self.core_var[cams], (n, k))
        if self.heavy_tailed:
            var = var * self._noise_component(cams, z, valid, h0, J0, P_pred)
        if not everything:
            var = np.where(valid, var, 1.0)  # (missing views carry no information either way)
        R = np.zeros((n, 2 * k, 2 * k))
        R.reshape(n, -1)[:, :: 2 * k + 1] = np.repeat(var, 2, axis=1)  # the diagonal
        x_post, P_post, nis = kalman.iterated_update(
            x_pred,
            P_pred,
            z.reshape(n, 2 * k),
            measure,
            R,
            valid=None if everything else np.repeat(valid, 2, axis=1),
            first=(h0, J0),
            iterations=cfg.iekf_iterations,
        )
        dof = 2 * valid.sum(axis=1)
        inside = nis <= self.gate[dof]
        if inside.all():
            self.x[rows], self.P[rows] = x_post, P_post
        else:  # an update outside the gate is not applied (the tracker would not have made it)
            self.x[rows] = np.where(inside[:, None], x_post, x_pred)
            self.P[rows] = np.where(inside[:, None, None], P_post, P_pred)
        ok = rows[inside]
        self.last_seen[ok] = seen[inside]
        self.t_upd[ok] = t_rows[inside]
        self.updated[ok] = True
        # per camera: a camera whose detections keep failing the gate while another camera's
        # pass (one view followed the drone and the range drifted) drops the filter too
        misses = self.misses[rows]
        misses[:, cams] = np.where(valid, np.where(inside[:, None], 0, misses[:, cams] + 1), misses[:, cams])
        self.misses[rows] = misses
        hot = inside & stereo & (nis > cfg.adaptive_nis_factor * dof)
        self.scale[rows] = np.where(hot, np.minimum(scale * 1.5, cfg.adaptive_max_scale), scale)
        v = self.x[rows, 3:]
        lost = (misses.max(axis=1) >= cfg.max_gate_misses) | ((v * v).sum(axis=1) > cfg.max_speed_mps**2)
        if lost.any():
            self._drop(rows[lost])

    def _noise_component(
        self, cams: np.ndarray, z: np.ndarray, valid: np.ndarray, h: np.ndarray, J: np.ndarray, P: np.ndarray
    ) -> np.ndarray:
        """(n, k) variance factor of each detection: 1 (core) or ``outlier_scale²`` (wide), the
        component with the larger posterior probability given the detection's innovation."""
        n, k = valid.shape
        if n == 1 and k == 1:  # the usual event (one drone in one image), in scalars
            return np.array([[self._one_component(int(cams[0]), z[0, 0] - h[0], J[0], P[0, :3, :3])]])
        frac, scale = self.noise.outlier_fraction[cams], self.noise.outlier_scale[cams]
        y = z - h.reshape(n, k, 2)  # (n, k, 2)
        Jc = J.reshape(n, k, 2, 3)
        HPH = Jc @ P[:, None, :3, :3] @ Jc.swapaxes(-1, -2)  # (n, k, 2, 2)
        log_odds = np.log(np.maximum(frac, 1e-300)) - np.log1p(-frac)  # log p(wide) - log p(core), a priori
        for sign, factor in ((1.0, scale**2), (-1.0, 1.0)):
            r = self.noise.sigma_px[cams] ** 2 * factor  # S = H P H' + r I, 2x2 in closed form
            a, b, d = HPH[..., 0, 0] + r, HPH[..., 0, 1], HPH[..., 1, 1] + r
            det = a * d - b * b
            maha = (d * y[..., 0] ** 2 - 2.0 * b * y[..., 0] * y[..., 1] + a * y[..., 1] ** 2) / det
            log_odds = log_odds - sign * 0.5 * (maha + np.log(det))  # + log N(y; 0, S) of that component
        wide = valid & (frac > 0) & (log_odds > 0)
        return np.where(wide, scale**2, 1.0)

    def _one_component(self, cam: int, y: np.ndarray, J: np.ndarray, P_pos: np.ndarray) -> float:
        """:meth:`_noise_component` of one detection: innovation ``y (2,)``, Jacobian ``J (2, 3)``."""
        frac, scale = float(self.noise.outlier_fraction[cam]), float(self.noise.outlier_scale[cam])
        if frac <= 0.0:
            return 1.0
        (hp00, hp01), (_, hp11) = (J @ P_pos @ J.T).tolist()
        y0, y1 = float(y[0]), float(y[1])
        log_odds = math.log(frac) - math.log1p(-frac)
        for sign, factor in ((1.0, scale * scale), (-1.0, 1.0)):
            r = float(self.core_var[cam]) * factor
            a, b, d = hp00 + r, hp01, hp11 + r
            det = a * d - b * b
            log_odds -= sign * 0.5 * ((d * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det + math.log(det))
        return scale * scale if log_odds > 0.0 else 1.0

    # -- output
    def report(self, f: int, t: float) -> None:
        """Rows of the live filters at frame ``f``, predicted to its time ``t`` (copies)."""
        stale = self.live & (t - self.t_upd > self.cfg.max_coast_secs)
        if stale.any():
            self._drop(np.flatnonzero(stale))
        rows = np.flatnonzero(self.live)
        if rows.size == 0:
            return
        level = self._levels(rows, self.t[rows], self.last_seen[rows])
        x, P = self._predicted(rows, t - self.t[rows], level)
        self.out.append((np.full(rows.size, f), np.full(rows.size, t), rows, x, P[:, :3, :3], self.updated[rows]))

    def columns(self, drone_ids: np.ndarray) -> dict[str, np.ndarray]:
        if not self.out:
            return {
                "frame": np.zeros(0, np.int64),
                "time_s": np.zeros(0),
                "track_id": np.zeros(0, np.int64),
                "position": np.zeros((0, 3)),
                "velocity": np.zeros((0, 3)),
                "status": np.zeros(0, dtype="<U9"),
                "covariance": np.zeros((0, 3, 3)),
            }
        f, t, rows, x, P, upd = (np.concatenate(c) for c in zip(*self.out))
        return {
            "frame": f.astype(np.int64),
            "time_s": t.astype(float),
            "track_id": drone_ids[rows].astype(np.int64),
            "position": x[:, :3],
            "velocity": x[:, 3:],
            "status": np.where(upd, "confirmed", "coasting"),
            "covariance": P,
        }
