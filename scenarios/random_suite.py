"""Scenarios that do not look like our own simulator: ``random`` and ``consumer-network``.

The other scenarios (:mod:`scenarios.catalog`) have synchronised cameras, one known
Gaussian pixel noise and ideal lenses. The two here have what recorded data has:

``random``
    Everything drawn from the seed: 2-6 cameras (mostly 2-3) with baselines 0.1-50 m
    toed in on the flight volume, f 600-2500 px, 1280x720 / 1920x1080 / 1440x1080
    images, fx != fy by a few percent on some cameras, small OpenCV lens distortion,
    per-camera frame rates from {25, 29.97, 30, 50, 59.94, 60} and clock offsets up to
    +-20 ms; point (w = h = 0) or box detections; per-camera heavy-tailed pixel noise
    (a Gaussian core of 0.3-4 px per axis, 3-10 % of detections 3-6x wider), p_detect
    0.7-0.99, 0-3 clutter per image, merged blobs; 1-30 drones hovering, cruising,
    turning (up to 2 g) and manoeuvring at 0-20 m/s, leaving and entering the view,
    some hidden from all cameras but one for 1-15 s; ranges where the rig triangulates
    (at the far end of the band the widest pair's disparity is >= 8 px and one frame's
    stereo range std at the rig's worst noise is <= 0.3 m).

``consumer-network``
    Modelled on the description of a set of real flights (four consumer cameras around a
    field): an action-camera-like 1920x1080 camera at 59.94 fps (f ~ 900 px, strong barrel
    distortion), two 1920x1080 cameras at 50 and 29.97 fps (f ~ 1400 and 1550 px) and a
    1440x1080 one at 25 fps with non-square pixels (fx = 0.75 fy, fy ~ 1500 px); tens of metres apart,
    clocks unsynchronised; one drone (``n_drones`` overlays more) for 4 minutes at
    28-110 m from every camera, 6-15 m/s, 6-45 m altitude, on smooth chains of turns,
    climbs and speed changes; point detections with per-camera median errors
    1.2-3.7 px and tails to 13 px; two or more cameras see the drone within 50 ms on
    ~82-86 % of frames, the rest being 1-15 s stretches where it leaves frusta or the
    detections of all cameras but one (or all) drop out.

Timing model. Camera ``c`` exposes at ``offset_c + k / fps_c`` (true time). Frames are
ticks of a common clock at the highest camera rate ``F``: tick ``j`` is at ``j / F``
and each exposure goes to the nearest tick (at most one image per camera and tick,
since ``fps_c <= F``). A detection's ``time_s`` is its tick time, ``t_obs_s`` its exact
exposure time; projections use the drone's true position at the exposure time
(the analytic trajectories are evaluated there directly). Truth rows are at the tick
times. A camera with no image at a tick (no exposure there, or a dropped frame) is
listed in ``meta["dropped_frames"]``. The rig's ``time_offset_s`` stays 0: the clock
offsets are what ``t_obs_s`` records.

``visible_views`` of a truth row counts the cameras that see the drone (in the
image, not hidden, image delivered) in an exposure within 25 ms of the tick, i.e. two
counted views are at most 50 ms apart; ``meta["multiview_fraction"]`` is the fraction
of truth rows with ``visible_views >= 2``.

Randomness: ``np.random.default_rng(seed)`` is spawned into independent streams for
the rig, the scenario settings, the flights (one child per drone), the one-camera
stretches and the detections, so a sensor override never changes a trajectory and
drone ``i``'s flight does not depend on ``n_drones`` (for the drones before it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from geometry.builders import look_at_camera
from geometry.camera import Camera
from geometry.errors import InputError
from geometry.rig import Rig
from scenarios import trajectories as tr
from scenarios.sensors import Occlusion, merge_groups
from scenarios.tables import DetectionTable, TruthTable

G_MPS2 = 9.80665
NTSC_30 = 30000.0 / 1001.0  # "29.97"
NTSC_60 = 60000.0 / 1001.0  # "59.94"
#: Frame rates a camera of the ``random`` rig is drawn from (Hz).
FPS_CHOICES = (25.0, NTSC_30, 30.0, 50.0, NTSC_60, 60.0)
IMAGE_SIZES = ((1280, 720), (1920, 1080), (1440, 1080))
#: Two views count as simultaneous when both exposures lie within this window (s).
MULTIVIEW_WINDOW_S = 0.05
#: The ``random`` rig's far range: the widest pair's disparity there is at least this (px).
MIN_DISPARITY_PX = 8.0
#: ... and a single frame's stereo range std there is at most this (m), at the rig's worst noise.
FAR_RANGE_STD_M = 0.3
_CHECK_DT_S = 0.05

#: Overrides of ``random`` and their defaults (None: drawn from the seed).
RANDOM_OVERRIDES: dict[str, object] = {
    "duration_s": 20.0,
    "n_drones": None,
    "n_cameras": None,
    "fps": None,
    "range_m": None,
    "pixel_sigma_px": None,
    "p_detect": None,
    "clutter_per_image": None,
    "merge_px": None,
    "drone_size_m": None,
    "drop_prob": None,
    "points": None,
}
#: Overrides of ``consumer-network`` and their defaults (None: drawn from the seed).
CONSUMER_OVERRIDES: dict[str, object] = {
    "duration_s": 240.0,
    "n_drones": 1,
    "pixel_sigma_px": None,
    "p_detect": None,
    "clutter_per_image": None,
    "merge_px": 4.0,
    "drone_size_m": 0.8,
    "drop_prob": None,
    "multiview_target": None,
}

RANDOM_DESCRIPTION = (
    "everything drawn from the seed: 2-6 unsynchronised cameras (25-60 fps, +-20 ms clocks, "
    "0.1-50 m baselines, f 600-2500 px, lens distortion), points or boxes with heavy-tailed "
    "per-camera noise, 1-30 drones hovering to 20 m/s manoeuvres, one-camera stretches"
)
CONSUMER_DESCRIPTION = (
    "4 consumer cameras around a field (25, 29.97, 50, 59.94 fps; 1920x1080 and anamorphic "
    "1440x1080; distortion; unsynchronised), 1 drone for 4 min at 28-110 m, 6-15 m/s, point "
    "detections 1.2-3.7 px median, >= 2 views within 50 ms on ~84 % of frames"
)


# ============================================================================ settings
@dataclass(frozen=True)
class CameraSensor:
    """Detector behaviour of one camera.

    Attributes
    ----------
    pixel_sigma_px : std per axis of the Gaussian core of the centre noise (px).
    outlier_fraction : share of detections whose noise std is ``outlier_scale`` times wider.
    outlier_scale : width ratio of the outlier component.
    max_error_px : errors are shortened to at most this length (px; inf: no limit).
    p_detect : probability that a visible drone (or blob) is detected in an image.
    clutter_per_image : Poisson mean of false alarms per delivered image.
    drop_prob : probability that an image is not delivered at all.
    """

    pixel_sigma_px: float
    outlier_fraction: float
    outlier_scale: float
    max_error_px: float
    p_detect: float
    clutter_per_image: float
    drop_prob: float

    @property
    def median_error_px(self) -> float:
        """Median length of the 2-D centre error (px)."""
        return self.pixel_sigma_px * mixture_median(self.outlier_fraction, self.outlier_scale)


def mixture_median(outlier_fraction: float, outlier_scale: float) -> float:
    """Median of ``|e|`` for 2-D noise ``e`` that is N(0, I) with probability
    ``1 - outlier_fraction`` and N(0, outlier_scale^2 I) otherwise (a mixture of two
    Rayleigh laws; 1.1774 without outliers)."""
    eps, k = float(outlier_fraction), float(outlier_scale)
    lo, hi = 0.0, 10.0 * max(k, 1.0)
    for _ in range(80):  # bisection on the CDF
        r = 0.5 * (lo + hi)
        cdf = 1.0 - (1.0 - eps) * math.exp(-0.5 * r * r) - eps * math.exp(-0.5 * r * r / (k * k))
        lo, hi = (r, hi) if cdf < 0.5 else (lo, r)
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class _Clock:
    """Exposures of one camera placed on the common tick clock."""

    tick: np.ndarray  # (E,) int64 tick of each exposure
    t_exp: np.ndarray  # (E,) float64 exposure time (s)


def exposure_schedule(fps: float, offset_s: float, tick_hz: float, n_ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """Exposures ``offset_s + k / fps`` of one camera that fall on ticks ``0..n_ticks-1``
    of a clock at ``tick_hz >= fps`` (nearest tick).

    Returns
    -------
    tick : (E,) int64 increasing, no repeats. t_exp : (E,) float64 exposure times (s).
    """
    if not (0 < fps <= tick_hz * (1 + 1e-12)):
        raise InputError(f"camera fps must be in (0, tick rate {tick_hz}], got {fps}")
    k0 = math.floor((-0.5 / tick_hz - offset_s) * fps) - 1
    k1 = math.ceil(((n_ticks - 0.5) / tick_hz - offset_s) * fps) + 1
    k = np.arange(k0, k1 + 1, dtype=np.float64)
    t = offset_s + k / fps
    tick = np.rint(t * tick_hz).astype(np.int64)
    keep = (tick >= 0) & (tick < n_ticks)
    tick, t = tick[keep], t[keep]
    first = np.r_[True, np.diff(tick) > 0]  # a camera delivers at most one image per tick
    return tick[first], t[first]


# ============================================================================ cameras
def _monotonic_radius(dist: np.ndarray) -> float:
    """Largest ideal normalised radius up to which the radial distortion ``r (1 + k1 r^2
    + k2 r^4 + k3 r^6)`` still increases (5 m/m of margin: derivative >= 0.05); 4 if it does so throughout."""
    k1, k2 = float(dist[0]), float(dist[1])
    k3 = float(dist[4]) if dist.size > 4 else 0.0
    r = np.linspace(1e-3, 4.0, 4000)
    d = 1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6
    bad = np.flatnonzero(d < 0.05)
    return float(r[bad[0] - 1]) if bad.size else 4.0


def _lens_ok(cam: Camera, r_max: float) -> bool:
    """The image corners and edge midpoints undistort inside the monotonic zone and round-trip."""
    w, h = cam.width, cam.height
    edge = np.array([[0, 0], [w, 0], [0, h], [w, h], [w / 2, 0], [0, h / 2], [w, h / 2], [w / 2, h]], float)
    ideal = cam.undistort(edge)
    n = (ideal - cam.K[:2, 2]) / np.diag(cam.K)[:2]
    if not np.all(np.isfinite(n)) or np.max(np.hypot(n[:, 0], n[:, 1])) > 0.9 * r_max:
        return False
    rays_cam = np.column_stack([n, np.ones(len(n))])
    back = cam.project((rays_cam - cam.t) @ cam.R)  # points on the rays at depth 1, back to pixels
    return bool(np.max(np.abs(back - edge)) < 0.05)


def _camera(
    name: str,
    size: tuple[int, int],
    fx: float,
    fy: float,
    pp: tuple[float, float],
    dist: Sequence[float] | np.ndarray,
    position: np.ndarray,
    target: np.ndarray,
    up: np.ndarray,
    fps: float,
) -> Camera:
    w, h = size
    R = look_at_camera(name, position, target, focal_px=1000.0, width=w, height=h, up=up).R
    K = np.array([[fx, 0.0, pp[0]], [0.0, fy, pp[1]], [0.0, 0.0, 1.0]])
    return Camera(name=name, width=w, height=h, K=K, dist=np.asarray(dist, float), R=R, t=-R @ position, fps=fps)


def _lensed_camera(rng: np.random.Generator, draw_dist: Callable[[], np.ndarray], **kw) -> tuple[Camera, float]:
    """A camera whose distortion (``draw_dist()``) is redrawn until it is well behaved
    over the whole image (no fold-over, undistortion converges); zero after 50 tries."""
    for _ in range(50):
        dist = draw_dist()
        cam = _camera(dist=dist, **kw)
        r_max = _monotonic_radius(cam.dist)
        if _lens_ok(cam, r_max):
            return cam, r_max
    cam = _camera(dist=np.zeros(5), **kw)
    return cam, 4.0


@dataclass(frozen=True)
class _RigInfo:
    rig: Rig
    r_max: tuple[float, ...]  # per camera: monotonic radius of its lens
    clock: tuple[float, ...]  # per camera: offset (s)


def _pairwise_max(points: np.ndarray) -> float:
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return float(d.max())


# ============================================================================ visibility
def _in_view(cam: Camera, r_max: float, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M,) bool in the image, (M, 2) raw pixels (NaN where not projected), (M,) depth.

    Unlike ``Camera.is_visible`` this also rejects points beyond the lens model's
    monotonic radius, whose polynomial distortion folds them back into the image."""
    xc = pts @ cam.R.T + cam.t
    z = xc[:, 2]
    front = z > 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = (xc[:, 0] ** 2 + xc[:, 1] ** 2) / (z * z)
    cand = front & (r2 <= r_max * r_max)
    px = np.full((pts.shape[0], 2), np.nan)
    if cand.any():
        px[cand] = cam.project(pts[cand])
    with np.errstate(invalid="ignore"):
        inside = cand & (px[:, 0] >= 0) & (px[:, 0] <= cam.width) & (px[:, 1] >= 0) & (px[:, 1] <= cam.height)
    return inside, px, z


def _hidden(occlusions: Sequence[Occlusion], cam: str, n_drones: int, t_exp: np.ndarray) -> np.ndarray:
    """(N, E) bool: drone hidden from ``cam`` at each exposure."""
    out = np.zeros((n_drones, t_exp.size), bool)
    for occ in occlusions:
        if occ.camera == cam and occ.drone_id < n_drones:
            out[occ.drone_id] |= (t_exp >= occ.t0_s) & (t_exp <= occ.t1_s)
    return out


def windowed_views(
    tick_times: np.ndarray,
    exposures: Sequence[np.ndarray],
    seen: Sequence[np.ndarray],
    half_window_s: float = 0.5 * MULTIVIEW_WINDOW_S,
) -> np.ndarray:
    """(N, T) int: cameras with an exposure within ``half_window_s`` of each tick that sees the drone.

    Parameters
    ----------
    exposures : per camera (E_c,) increasing exposure times. seen : per camera (N, E_c) bool.
    """
    n = seen[0].shape[0] if seen else 0
    count = np.zeros((n, tick_times.size), np.int64)
    for t_exp, s in zip(exposures, seen):
        lo = np.searchsorted(t_exp, tick_times - half_window_s - 1e-9, side="left")
        hi = np.searchsorted(t_exp, tick_times + half_window_s + 1e-9, side="right")
        csum = np.concatenate([np.zeros((n, 1), np.int64), np.cumsum(s, axis=1)], axis=1)
        count += (csum[:, hi] - csum[:, lo]) > 0
    return count


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index runs where the 1-D bool ``mask`` is true."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


# ============================================================================ flights
Motion = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def _heading_error(p: np.ndarray, v: np.ndarray, home: np.ndarray) -> float:
    d = home - p
    err = math.atan2(d[1], d[0]) - math.atan2(v[1], v[0])
    return (err + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class _ChainStyle:
    """How a steered segment chain flies."""

    speed_mps: tuple[float, float]  # horizontal speed targets
    climb_mps: float  # |vertical speed| bound of the targets
    accel_max_mps2: float
    yaw_rate_max_radps: float
    turn_prob: float
    segment_s: tuple[float, float]
    home: np.ndarray  # (3,) steer back towards this (horizontally) and its height; or (K, 3) visited in turn
    home_radius_m: float
    home_period_s: float = math.inf  # with (K, 3) homes: time spent on each
    cruise_share: float = 0.0  # share of free speed changes aimed at the upper half of the speed band


def steered_chain(
    rng: np.random.Generator,
    p0: np.ndarray,
    v0: np.ndarray,
    t0: float,
    t1: float,
    style: _ChainStyle,
    ok: Callable[[np.ndarray, np.ndarray], bool],
    tries: int = 20,
) -> list[tr.Segment] | None:
    """A chain of coordinated turns (with the current climb rate) and constant-acceleration
    segments (speed and climb changes) from ``t0`` to at least ``t1``.

    Each segment is redrawn until ``ok(pos, vel)`` holds on its samples (every 0.2 s) and
    on a way out after it (the hardest level turn towards home, for up to half a circle),
    so the chain does not fly into a corner it cannot turn out of; later tries steer home,
    are shorter and the last ones are that hardest turn. None when a segment fails
    ``tries`` times. Turn rates obey ``|v_h w| <= accel_max``, accelerations ``|a| <= accel_max``."""
    segs: list[tr.Segment] = []
    p, v, t = np.asarray(p0, float), np.asarray(v0, float), float(t0)
    homes = np.atleast_2d(np.asarray(style.home, float))

    def home_at(t: float) -> np.ndarray:
        k = 0 if not math.isfinite(style.home_period_s) else int((t - t0) // style.home_period_s)
        return homes[k % len(homes)]

    def hardest_turn(p: np.ndarray, v: np.ndarray) -> float:
        sh = max(math.hypot(v[0], v[1]), 1e-9)
        w_max = min(style.yaw_rate_max_radps, style.accel_max_mps2 / sh)
        return math.copysign(w_max, _heading_error(p, v, home))

    def way_out(p: np.ndarray, v: np.ndarray) -> bool:
        w = hardest_turn(p, v)
        level = np.array([v[0], v[1], 0.0])
        span = min(math.pi / abs(w), 10.0)
        pos, vel = tr.Segment(0.0, tr.TURN, p, level, yaw_rate_radps=w).state(np.linspace(0.0, span, 12))
        return ok(pos, vel)

    while t < t1 or not segs:
        seg, dur, good = None, 1.0, False
        home = home_at(t)
        for attempt in range(tries):
            dur = float(rng.uniform(*style.segment_s)) * (0.6 if attempt >= tries // 2 else 1.0)
            homing = attempt >= 3 or math.hypot(*(p - home)[:2]) > style.home_radius_m
            sh = math.hypot(v[0], v[1])
            if attempt >= tries - 3 and sh > 0.1:
                seg = tr.Segment(t, tr.TURN, p, v, yaw_rate_radps=hardest_turn(p, v))
            elif sh > 0.1 and rng.random() < (style.turn_prob if attempt < 3 else 0.5):
                w_max = min(style.yaw_rate_max_radps, style.accel_max_mps2 / sh)
                w = (
                    float(np.clip(_heading_error(p, v, home) / dur, -w_max, w_max))
                    if homing
                    else float(rng.uniform(-w_max, w_max))
                )
                seg = tr.Segment(t, tr.TURN, p, v, yaw_rate_radps=w)
            else:
                head = v[:2] / sh if sh > 0.1 else np.array([1.0, 0.0])
                lo, hi = style.speed_mps
                if homing:
                    to_home = (home - p)[:2]
                    to_home = to_home / max(float(np.linalg.norm(to_home)), 1e-9)
                    head = head + 0.8 * to_home
                    head = head / max(float(np.linalg.norm(head)), 1e-9)
                    hi = lo + 0.5 * (hi - lo)  # slower while homing: tighter turns
                elif rng.random() < style.cruise_share:
                    lo = 0.5 * (lo + hi)
                speed = float(rng.uniform(lo, hi))
                if homing:
                    vz = float(np.clip((home[2] - p[2]) / (2 * dur), -style.climb_mps, style.climb_mps))
                else:
                    vz = float(rng.uniform(-style.climb_mps, style.climb_mps))
                target = np.array([speed * head[0], speed * head[1], vz])
                a = (target - v) / dur
                na = float(np.linalg.norm(a))
                if na > style.accel_max_mps2:
                    a *= style.accel_max_mps2 / na
                seg = tr.Segment(t, tr.ACCEL, p, v, accel_mps2=a)
            tau = np.linspace(0.0, dur, max(2, math.ceil(dur / 0.2) + 1))
            pos, vel = seg.state(tau)
            if ok(pos, vel) and (math.hypot(vel[-1, 0], vel[-1, 1]) < 0.1 or way_out(pos[-1], vel[-1])):
                good = True
                break
        if not good or seg is None:
            return None
        segs.append(seg)
        end_p, end_v = seg.state(np.array([dur]))
        p, v, t = end_p[0], end_v[0], t + dur
    return segs


def _chain_motion(segs: list[tr.Segment] | None) -> Motion | None:
    return None if segs is None else (lambda t: tr.evaluate_segments(t, segs))


def _orbit_motion(anchor: np.ndarray, vel: np.ndarray, yaw_rate: float) -> Motion:
    return lambda t: tr.coordinated_turn(t, position_world=anchor, velocity_mps=vel, yaw_rate_radps=yaw_rate)


def _line_motion(anchor: np.ndarray, vel: np.ndarray, t_ref: float) -> Motion:
    return lambda t: tr.constant_velocity(t, position_world=anchor, velocity_mps=vel, t_ref_s=t_ref)


def _hover_motion(anchor: np.ndarray, amplitude_m: float, seed: int) -> Motion:
    return lambda t: tr.hover_jitter(t, anchor_world=anchor, rng=np.random.default_rng(seed), amplitude_m=amplitude_m)


@dataclass(frozen=True)
class _Space:
    """Where drones may fly: every sample must satisfy :meth:`ok`."""

    centre: np.ndarray  # (3,) range is measured from here
    range_m: tuple[float, float]
    z_m: tuple[float, float]
    depth_rows: np.ndarray  # (C, 3) camera R[2] rows
    depth_offsets: np.ndarray  # (C,) camera t[2]
    min_depth_m: float
    speed_mps: tuple[float, float] = (0.0, math.inf)
    per_camera_range: bool = False  # range_m from every camera centre instead of ``centre``
    cam_centres: np.ndarray | None = None

    def ok(self, pos: np.ndarray, vel: np.ndarray | None = None) -> bool:
        if self.per_camera_range:
            assert self.cam_centres is not None
            r = np.linalg.norm(pos[:, None, :] - self.cam_centres[None], axis=2)
        else:
            r = np.linalg.norm(pos - self.centre, axis=1)
        if r.min() < self.range_m[0] or r.max() > self.range_m[1]:
            return False
        if pos[:, 2].min() < self.z_m[0] or pos[:, 2].max() > self.z_m[1]:
            return False
        if (pos @ self.depth_rows.T + self.depth_offsets).min() < self.min_depth_m:
            return False
        if vel is not None:
            s = np.linalg.norm(vel, axis=1)
            if s.min() < self.speed_mps[0] - 1e-9 or s.max() > self.speed_mps[1] + 1e-9:
                return False
        return True


def _space_for(rig: Rig, **kw) -> _Space:
    rows = np.stack([c.R[2] for c in rig.cameras])
    offs = np.array([c.t[2] for c in rig.cameras])
    centres = np.stack([c.center_world for c in rig.cameras])
    return _Space(depth_rows=rows, depth_offsets=offs, cam_centres=centres, **kw)


def _apart(pos: np.ndarray, placed: Sequence[np.ndarray], sep_m: float) -> bool:
    return all(float(np.min(np.linalg.norm(pos - q, axis=1))) >= sep_m for q in placed)


def _anchor(rng: np.random.Generator, rig: Rig, info: _RigInfo, space: _Space, min_views: int = 1) -> np.ndarray | None:
    """A point seen by at least ``min_views`` cameras that satisfies the space (random
    pixel of a random camera, random range)."""
    for _ in range(200):
        c = int(rng.integers(len(rig)))
        cam = rig.cameras[c]
        pix = rng.uniform((0.1 * cam.width, 0.1 * cam.height), (0.9 * cam.width, 0.9 * cam.height))[None]
        origin, d = cam.rays(pix)
        oc = origin - space.centre
        r = rng.uniform(*space.range_m)
        b = float(d[0] @ oc)
        disc = b * b - (float(oc @ oc) - r * r)
        if disc < 0:
            continue
        p = origin + (-b + math.sqrt(disc)) * d[0]
        if space.ok(p[None]) and _in_view(cam, info.r_max[c], p[None])[0][0]:
            if (
                min_views <= 1
                or sum(bool(_in_view(k, info.r_max[j], p[None])[0][0]) for j, k in enumerate(rig.cameras)) >= min_views
            ):
                return p
    return None


# ============================================================================ detections
@dataclass(frozen=True)
class _CamDetections:
    tick: np.ndarray
    t_obs: np.ndarray
    centers: np.ndarray
    sizes: np.ndarray
    scores: np.ndarray
    truth_id: np.ndarray
    merged: np.ndarray


def heavy_tailed_noise(rng: np.random.Generator, n: int, sensor: CameraSensor) -> np.ndarray:
    """(n, 2) centre errors: the sensor's Gaussian core / wide mixture, lengths capped at
    ``max_error_px``."""
    wide = rng.random(n) < sensor.outlier_fraction
    sigma = sensor.pixel_sigma_px * np.where(wide, sensor.outlier_scale, 1.0)
    e = rng.normal(size=(n, 2)) * sigma[:, None]
    if math.isfinite(sensor.max_error_px):
        length = np.hypot(e[:, 0], e[:, 1])
        e *= np.minimum(1.0, sensor.max_error_px / np.maximum(length, 1e-12))[:, None]
    return e


def _camera_detections(
    cam: Camera,
    clock: _Clock,
    delivered: np.ndarray,
    seen: np.ndarray,
    px: np.ndarray,
    depth: np.ndarray,
    sensor: CameraSensor,
    *,
    points: bool,
    drone_size_m: float,
    merge_px: float,
    rngs: Sequence[np.random.Generator],
) -> _CamDetections:
    """Detections of one camera. ``seen`` (N, E) visible; ``px`` (N, E, 2); ``depth`` (N, E)."""
    score_rng, miss_rng, noise_rng, clutter_rng, order_rng = rngs
    n_idx, e_idx = np.nonzero(seen)
    order = np.lexsort((n_idx, e_idx))
    n_idx, e_idx = n_idx[order], e_idx[order]
    p, z = px[n_idx, e_idx], depth[n_idx, e_idx]
    if points:
        size = np.zeros((n_idx.size, 2))
    else:
        size = np.column_stack(
            [np.maximum(cam.K[0, 0] * drone_size_m / z, 1.0), np.maximum(cam.K[1, 1] * drone_size_m / z, 1.0)]
        )
    score = 0.5 + 0.5 * score_rng.beta(5.0, 2.0, size=n_idx.size)
    labels = merge_groups(e_idx, p, merge_px) if n_idx.size else np.zeros(0, np.int64)
    # one blob per label: nearest drone's id, score-weighted centre (x area for boxes), union box
    o = np.lexsort((z, labels))
    lab = labels[o]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]]) if lab.size else np.zeros(0, np.int64)
    p, size, score, e_b, drone = p[o], size[o], score[o], e_idx[o], n_idx[o]
    w = score if points else score * size[:, 0] * size[:, 1]
    if lab.size:
        centre = np.add.reduceat(p * w[:, None], starts) / np.add.reduceat(w, starts)[:, None]
        box = (
            (np.maximum.reduceat(p + size / 2, starts) - np.minimum.reduceat(p - size / 2, starts))
            if not points
            else np.zeros((starts.size, 2))
        )
        count = np.diff(np.r_[starts, lab.size])
        b_e, b_id, b_score = e_b[starts], drone[starts], np.maximum.reduceat(score, starts)
    else:
        centre, box, count = np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, np.int64)
        b_e, b_id, b_score = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    hit = miss_rng.random(b_e.size) < sensor.p_detect
    noisy = centre[hit] + heavy_tailed_noise(noise_rng, int(hit.sum()), sensor)
    noisy = np.clip(noisy, 0.0, (cam.width, cam.height))
    # clutter: Poisson per delivered image, uniform over the image
    img = np.flatnonzero(delivered)
    k = clutter_rng.poisson(sensor.clutter_per_image, size=img.size)
    m = int(k.sum())
    c_e = np.repeat(img, k)
    c_centre = clutter_rng.uniform(0.0, 1.0, size=(m, 2)) * (cam.width, cam.height)
    c_size = np.zeros((m, 2)) if points else clutter_rng.uniform(3.0, 20.0, size=(m, 2))
    c_score = 0.05 + 0.6 * clutter_rng.beta(2.0, 4.0, size=m)
    e_all = np.concatenate([b_e[hit], c_e])
    cols = (
        np.concatenate([noisy, c_centre]),
        np.concatenate([box[hit], c_size]),
        np.concatenate([b_score[hit], c_score]),
        np.concatenate([b_id[hit], np.full(m, -1)]),
        np.concatenate([count[hit], np.zeros(m, np.int64)]),
    )
    order = np.lexsort((order_rng.random(e_all.size), e_all))  # random order within an image
    e_all = e_all[order]
    return _CamDetections(clock.tick[e_all], clock.t_exp[e_all], *(c[order] for c in cols))


# ============================================================================ assembly
@dataclass(frozen=True)
class _World:
    """Everything drawn, before the detections."""

    info: _RigInfo
    tick_hz: float
    n_ticks: int
    clocks: tuple[_Clock, ...]
    delivered: tuple[np.ndarray, ...]
    motions: tuple[Motion, ...]
    motion_names: tuple[str, ...]


@dataclass(frozen=True)
class _Observed:
    """Trajectories sampled at the ticks and exposures, and what each camera can see."""

    tick_pos: np.ndarray  # (N, T, 3)
    tick_vel: np.ndarray
    frusta: tuple[np.ndarray, ...]  # per camera (N, E) in the image and delivered
    px: tuple[np.ndarray, ...]  # per camera (N, E, 2)
    depth: tuple[np.ndarray, ...]  # per camera (N, E)


def _observe(world: _World) -> _Observed:
    ticks = np.arange(world.n_ticks) / world.tick_hz
    all_t = np.concatenate([ticks, *(c.t_exp for c in world.clocks)])
    t_u, inv = np.unique(all_t, return_inverse=True)
    n = len(world.motions)
    pos = np.empty((n, t_u.size, 3))
    vel = np.empty((n, t_u.size, 3))
    for i, motion in enumerate(world.motions):
        pos[i], vel[i] = motion(t_u)
    cuts = np.cumsum([ticks.size, *(c.t_exp.size for c in world.clocks)])
    tick_idx = inv[: cuts[0]]
    frusta, pxs, depths = [], [], []
    for c, cam in enumerate(world.info.rig.cameras):
        idx = inv[cuts[c] : cuts[c + 1]]
        pts = pos[:, idx].reshape(-1, 3)
        inside, px, z = _in_view(cam, world.info.r_max[c], pts)
        e = idx.size
        frusta.append(inside.reshape(n, e) & world.delivered[c][None, :])
        pxs.append(px.reshape(n, e, 2))
        depths.append(z.reshape(n, e))
    return _Observed(pos[:, tick_idx], vel[:, tick_idx], tuple(frusta), tuple(pxs), tuple(depths))


def _seen(world: _World, obs: _Observed, occlusions: Sequence[Occlusion]) -> list[np.ndarray]:
    n = obs.tick_pos.shape[0]
    return [
        f & ~_hidden(occlusions, cam.name, n, clock.t_exp)
        for f, cam, clock in zip(obs.frusta, world.info.rig.cameras, world.clocks)
    ]


def _assemble(
    world: _World,
    obs: _Observed,
    occlusions: Sequence[Occlusion],
    sensors: Sequence[CameraSensor],
    *,
    points: bool,
    drone_size_m: float,
    merge_px: float,
    rng: np.random.Generator,
) -> tuple[TruthTable, DetectionTable, np.ndarray, dict[str, list[int]]]:
    rig = world.info.rig
    n, t_count = obs.tick_pos.shape[:2]
    ticks = np.arange(world.n_ticks) / world.tick_hz
    seen = _seen(world, obs, occlusions)
    views = windowed_views(ticks, [c.t_exp for c in world.clocks], seen)  # (N, T)
    frame = np.repeat(np.arange(t_count, dtype=np.int64), n)
    drone = np.tile(np.arange(n, dtype=np.int64), t_count)
    truth = TruthTable(
        frame=frame,
        time_s=ticks[frame],
        drone_id=drone,
        position=obs.tick_pos.transpose(1, 0, 2).reshape(-1, 3),
        velocity=obs.tick_vel.transpose(1, 0, 2).reshape(-1, 3),
        visible_views=views.T.reshape(-1),
    )
    streams = rng.spawn(len(rig))
    parts = [
        _camera_detections(
            cam,
            world.clocks[c],
            world.delivered[c],
            seen[c],
            obs.px[c],
            obs.depth[c],
            sensors[c],
            points=points,
            drone_size_m=drone_size_m,
            merge_px=merge_px,
            rngs=streams[c].spawn(5),
        )
        for c, cam in enumerate(rig.cameras)
    ]
    cam_idx = np.concatenate([np.full(p.tick.size, c) for c, p in enumerate(parts)])
    tick = np.concatenate([p.tick for p in parts])
    order = np.lexsort((cam_idx, tick))  # stable: keeps each camera's (random) order within an image
    cat = {f: np.concatenate([getattr(p, f) for p in parts])[order] for f in _CamDetections.__dataclass_fields__}
    det = DetectionTable(
        frame=cat["tick"],
        time_s=ticks[cat["tick"]],
        camera=np.array(rig.names)[cam_idx[order]],
        centers_px=cat["centers"],
        sizes_px=cat["sizes"],
        scores=cat["scores"],
        truth_id=cat["truth_id"],
        merged_count=cat["merged"],
        t_obs_s=cat["t_obs"],
    )
    dropped = {}
    for c, name in enumerate(rig.names):
        present = np.zeros(world.n_ticks, bool)
        present[world.clocks[c].tick[world.delivered[c]]] = True
        dropped[name] = np.flatnonzero(~present).tolist()
    return truth, det, views, dropped


def _stretches(views: np.ndarray, tick_hz: float) -> list[dict[str, object]]:
    """Runs of < 2 views per drone: drone, first and last tick time of the run (t0_s,
    t1_s), duration_s (ticks x tick period) and views (the most in the run: 0 or 1)."""
    out: list[dict[str, object]] = []
    for i in range(views.shape[0]):
        for a, b in _runs(views[i] < 2):
            out.append(
                {
                    "drone_id": i,
                    "t0_s": a / tick_hz,
                    "t1_s": (b - 1) / tick_hz,
                    "duration_s": (b - a) / tick_hz,
                    "views": int(views[i, a:b].max()),
                }
            )
    return out


def _meta(
    world: _World,
    sensors: Sequence[CameraSensor],
    views: np.ndarray,
    occlusions: Sequence[Occlusion],
    dropped: dict[str, list[int]],
    *,
    duration_s: float,
    points: bool,
    drone_size_m: float,
    merge_px: float,
    range_m: tuple[float, float],
    extra: Mapping[str, object],
) -> dict[str, object]:
    rig = world.info.rig
    cams = {}
    for c, cam in enumerate(rig.cameras):
        s = sensors[c]
        cams[cam.name] = {
            "fps": float(cam.fps or 0.0),
            "offset_s": float(world.info.clock[c]),
            "width": cam.width,
            "height": cam.height,
            "fx": float(cam.K[0, 0]),
            "fy": float(cam.K[1, 1]),
            "dist": cam.dist.tolist(),
            "pixel_sigma_px": s.pixel_sigma_px,
            "pixel_median_px": s.median_error_px,
            "outlier_fraction": s.outlier_fraction,
            "outlier_scale": s.outlier_scale,
            "max_error_px": s.max_error_px if math.isfinite(s.max_error_px) else None,
            "p_detect": s.p_detect,
            "clutter_per_image": s.clutter_per_image,
            "drop_prob": s.drop_prob,
            "n_images": int(world.delivered[c].sum()),
        }
    centres = np.stack([c.center_world for c in rig.cameras])
    n = len(world.motions)
    params = {
        "duration_s": duration_s,
        "fps": world.tick_hz,
        "n_drones": n,
        "range_m": list(range_m),
        # one figure for a tracker that takes a single noise level: the median camera's core std
        "pixel_sigma_px": float(np.median([s.pixel_sigma_px for s in sensors])),
        "p_detect": float(np.median([s.p_detect for s in sensors])),
        "clutter_per_image": float(np.mean([s.clutter_per_image for s in sensors])),
        "merge_px": merge_px,
        "drone_size_m": drone_size_m,
        "drop_prob": float(np.mean([s.drop_prob for s in sensors])),
        "points": points,
        "n_cameras": len(rig),
    }
    return {
        "params": params,
        "n_frames": world.n_ticks,
        "synchronised": False,
        "frame_rate_hz": world.tick_hz,
        "detection_kind": "point" if points else "box",
        "n_drones": n,
        "cameras": cams,
        "baseline_m": _pairwise_max(centres),
        "motions": list(world.motion_names),
        "occlusions": [
            {"drone_id": int(o.drone_id), "camera": o.camera, "t0_s": float(o.t0_s), "t1_s": float(o.t1_s)}
            for o in occlusions
        ],
        "dropped_frames": dropped,
        "multiview_window_s": MULTIVIEW_WINDOW_S,
        "multiview_fraction": float(np.mean(views >= 2)) if views.size else 0.0,
        "multiview_fraction_per_drone": np.mean(views >= 2, axis=1).tolist() if views.size else [],
        "stretches": _stretches(views, world.tick_hz),
        **extra,
    }


# ============================================================================ overrides
def _number(name: str, value: object, lo: float = 0.0, hi: float = math.inf, *, open_lo: bool = False) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not np.isfinite(value)
    ):
        raise InputError(f"override {name} must be a finite number, got {value!r}")
    v = float(value)
    if v < lo or v > hi or (open_lo and v <= lo):
        raise InputError(f"override {name} must be in {'(' if open_lo else '['}{lo:g}, {hi:g}], got {value!r}")
    return v


def _integer(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise InputError(f"override {name} must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


def _resolve(name: str, defaults: Mapping[str, object], overrides: Mapping[str, object]) -> dict[str, object]:
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise InputError(f"unknown override(s) {unknown} for scenario {name!r}; valid: {sorted(defaults)}")
    v = {**defaults, **{k: x for k, x in overrides.items() if x is not None}}
    checks: dict[str, Callable[[object], object]] = {
        "duration_s": lambda x: _number("duration_s", x, 0.0, 3600.0, open_lo=True),
        "n_drones": lambda x: _integer("n_drones", x, 1, 200),
        "n_cameras": lambda x: _integer("n_cameras", x, 2, 6),
        "fps": lambda x: _number("fps", x, 1.0, 240.0),
        "pixel_sigma_px": lambda x: _number("pixel_sigma_px", x, 0.0, 50.0),
        "p_detect": lambda x: _number("p_detect", x, 0.0, 1.0),
        "clutter_per_image": lambda x: _number("clutter_per_image", x, 0.0, 100.0),
        "merge_px": lambda x: _number("merge_px", x, 0.0, 100.0),
        "drone_size_m": lambda x: _number("drone_size_m", x, 0.0, 20.0, open_lo=True),
        "drop_prob": lambda x: _number("drop_prob", x, 0.0, 1.0),
        "multiview_target": lambda x: _number("multiview_target", x, 0.0, 1.0),
        "points": _points_flag,
        "range_m": _band,
    }
    return {k: (None if x is None else checks[k](x)) for k, x in v.items()}


def _points_flag(value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"override points must be True (points) or False (boxes), got {value!r}")
    return bool(value)


def _band(value: object) -> tuple[float, float]:
    if not isinstance(value, (tuple, list, np.ndarray)) or len(value) != 2:
        raise InputError(f"override range_m must be (min, max) in metres, got {value!r}")
    lo, hi = (_number("range_m", x, 0.0, 1e5, open_lo=True) for x in value)
    if lo >= hi:
        raise InputError(f"override range_m must have min < max, got {value!r}")
    return lo, hi


def _pick(value: object, drawn: float) -> float:
    return drawn if value is None else _resolved_number(value)


def _resolved_number(value: object) -> float:
    """A numeric setting of :func:`_resolve` (which checked it), as a float."""
    if not isinstance(value, (int, float)):
        raise TypeError(f"a resolved override must be a number, got {value!r}")
    return float(value)


def _resolved_int(value: object) -> int:
    """An integer setting of :func:`_resolve` (which checked it)."""
    if not isinstance(value, int):
        raise TypeError(f"a resolved override must be an integer, got {value!r}")
    return int(value)


def _resolved_band(value: object) -> tuple[float, float]:
    """A (min, max) setting of :func:`_resolve` (which checked it)."""
    if not (isinstance(value, tuple) and len(value) == 2):
        raise TypeError(f"a resolved band must be a pair, got {value!r}")
    return _resolved_number(value[0]), _resolved_number(value[1])


def _fps(camera: Camera) -> float:
    """The frame rate (Hz) of one of this module's cameras (each is built with one)."""
    if camera.fps is None:
        raise ValueError(f"camera {camera.name!r} has no fps")
    return float(camera.fps)


# ============================================================================ random
def _far_range_m(focal_px: float, baseline_m: float, sigma_px: float) -> float:
    """The ``random`` rig's far range (m): where the widest pair still has ``MIN_DISPARITY_PX``
    of disparity and a single frame's stereo range std ``Z² √2 σ / (f B)`` is at most
    ``FAR_RANGE_STD_M`` (a flight a stereo tracker can follow to a metre, at the drawn noise)."""
    by_disparity = focal_px * baseline_m / MIN_DISPARITY_PX
    by_noise = math.sqrt(FAR_RANGE_STD_M * focal_px * baseline_m / (math.sqrt(2.0) * sigma_px))
    return min(by_disparity, by_noise)


def _random_rig(
    rng: np.random.Generator, n_cameras: int, fps_override: float | None, drone_size_m: float, sigma_px: float = 1.0
) -> tuple[_RigInfo, float, np.ndarray, float, np.ndarray]:
    """The ``random`` rig; also the baseline scale, the volume centre, its distance and the forward axis."""
    baseline = math.exp(rng.uniform(math.log(0.1), math.log(50.0)))
    focal = math.exp(rng.uniform(math.log(600.0), math.log(2500.0)))
    elevation = math.radians(rng.uniform(0.0, 30.0))
    size_same = rng.random() < 0.7
    rig_size = IMAGE_SIZES[int(rng.integers(len(IMAGE_SIZES)))]
    u = np.sort(np.r_[0.0, 1.0, rng.uniform(0, 1, n_cameras - 2)])
    pos = np.column_stack(
        [
            baseline * (u - 0.5),
            rng.uniform(-0.15, 0.15, n_cameras) * baseline * (n_cameras > 2),
            1.5 + rng.uniform(0.0, min(0.1 * baseline, 4.0), n_cameras),
        ]
    )
    b_max = _pairwise_max(pos)
    focals = np.clip(focal * rng.uniform(0.85, 1.18, n_cameras), 600.0, 2500.0)
    z_far = _far_range_m(float(focals.min()), b_max, sigma_px)
    near = max(3.0, 1.2 * b_max)
    far = max(near, min(300.0, float(focals.min()) * drone_size_m / 4.0))  # the drone >= 4 px wide there
    distance = float(np.clip(z_far * math.exp(rng.uniform(math.log(0.2), math.log(0.55))), near, far))
    distance = min(distance, 0.8 * z_far) if 0.8 * z_far > near else distance
    fwd = np.array([0.0, math.cos(elevation), math.sin(elevation)])
    volume = pos.mean(axis=0) + distance * fwd  # from the rig centre
    cams, r_max, clock = [], [], []
    for c in range(n_cameras):
        size = rig_size if size_same else IMAGE_SIZES[int(rng.integers(len(IMAGE_SIZES)))]
        f = float(focals[c])
        aspect = 1.0 + (rng.uniform(-0.04, 0.04) if rng.random() < 0.4 else 0.0)  # non-square pixels
        fx, fy = f * math.sqrt(aspect), f / math.sqrt(aspect)
        pp = (size[0] / 2 + rng.normal(0, 0.01 * size[0]), size[1] / 2 + rng.normal(0, 0.01 * size[1]))
        aim = volume + rng.normal(0, 0.04 * distance, 3)
        up = np.array([rng.normal(0, 0.02), rng.normal(0, 0.02), 1.0])
        fps = float(FPS_CHOICES[int(rng.integers(len(FPS_CHOICES)))])
        offset = float(rng.uniform(-0.02, 0.02))

        def draw(rng: np.random.Generator = rng) -> np.ndarray:
            return np.array(
                [
                    rng.uniform(-0.15, 0.15),
                    rng.uniform(-0.05, 0.05),
                    rng.uniform(-1e-3, 1e-3),
                    rng.uniform(-1e-3, 1e-3),
                    rng.uniform(-0.01, 0.01),
                ]
            )

        cam, rm = _lensed_camera(
            rng,
            draw,
            name=f"cam{c}",
            size=size,
            fx=fx,
            fy=fy,
            pp=pp,
            position=pos[c],
            target=aim,
            up=up,
            fps=fps if fps_override is None else fps_override,
        )
        cams.append(cam)
        r_max.append(rm)
        clock.append(offset)
    return _RigInfo(Rig(tuple(cams)), tuple(r_max), tuple(clock)), b_max, volume, distance, fwd


_RANDOM_KINDS = ("hover", "cruise", "turns", "maneuver", "orbit", "transit")
_RANDOM_KIND_P = (0.18, 0.27, 0.22, 0.13, 0.08, 0.12)


def _random_drone(
    rng: np.random.Generator,
    rig: Rig,
    info: _RigInfo,
    space: _Space,
    volume: np.ndarray,
    distance: float,
    half_width: float,
    v_max: float,
    t_check: np.ndarray,
    placed: list[np.ndarray],
    sep_m: float,
    t0: float,
    t1: float,
) -> tuple[str, Motion]:
    kind = str(rng.choice(_RANDOM_KINDS, p=_RANDOM_KIND_P))
    views = 2 if rng.random() < 0.85 else 1  # mostly start where two cameras see the drone
    motion: Motion | None
    for _ in range(30):
        anchor = _anchor(rng, rig, info, space, views)
        if anchor is None:
            break
        if kind == "hover":
            motion = _hover_motion(
                anchor, rng.uniform(0.03, 0.3) * min(3.0, max(0.3, distance / 20)), int(rng.integers(2**62))
            )
        elif kind == "orbit":
            v = rng.uniform(0.3, 1.0) * v_max
            radius = max(rng.uniform(0.03, 0.25) * distance, v * v / (2 * G_MPS2), 0.5)
            w = v / radius * float(rng.choice((-1.0, 1.0)))
            heading = rng.uniform(0, 2 * math.pi)
            vel = np.array([v * math.cos(heading), v * math.sin(heading), rng.uniform(-0.05, 0.05) * v])
            motion = _orbit_motion(anchor, vel, w)
        elif kind == "maneuver":
            vm = rng.uniform(0.4, 1.0) * v_max
            a = rng.uniform(0.3, 1.0) * 2 * G_MPS2
            heading = rng.uniform(0, 2 * math.pi)
            segs = tr.random_maneuver_segments(
                rng=rng,
                position_world=anchor,
                velocity_mps=0.5 * vm * np.array([math.cos(heading), math.sin(heading), 0]),
                t0_s=t0,
                t1_s=t1,
                accel_max_mps2=a,
                speed_max_mps=vm,
                yaw_rate_max_radps=1.5,
                turn_prob=rng.uniform(0.3, 0.7),
                home_world=anchor,
                home_radius_m=rng.uniform(0.05, 0.2) * distance + 0.5,
            )
            motion = _chain_motion(segs)
            assert motion is not None
        elif kind == "transit":  # straight across the view: enters and leaves it
            v = rng.uniform(0.5, 1.0) * v_max
            across = np.cross(volume - space.centre, (0.0, 0.0, 1.0))
            across /= max(float(np.linalg.norm(across)), 1e-9)
            tilt = rng.uniform(-0.3, 0.3)
            d = float(rng.choice((-1.0, 1.0))) * (math.cos(tilt) * across + math.sin(tilt) * np.array([0, 0, 1.0]))
            t_mid = rng.uniform(t0 + 0.3 * (t1 - t0), t0 + 0.7 * (t1 - t0))
            motion = _line_motion(anchor, v * d, t_mid)
        else:
            cruise = kind == "cruise"
            vm = rng.uniform(0.5, 1.0) * v_max
            style = _ChainStyle(
                speed_mps=(0.5 * vm, vm) if cruise else (0.2 * vm, vm),
                climb_mps=0.1 * vm,
                accel_max_mps2=rng.uniform(2.0, 6.0) if cruise else rng.uniform(0.5, 1.0) * 2 * G_MPS2,
                yaw_rate_max_radps=(0.6 if distance > 30 else 1.0) if cruise else 1.5,
                turn_prob=0.35 if cruise else 0.7,
                segment_s=(1.0, 4.0) if cruise else (0.5, 2.0),
                home=volume,
                home_radius_m=half_width * rng.uniform(0.5, 2.5),
            )
            heading = rng.uniform(0, 2 * math.pi)
            v0 = rng.uniform(*style.speed_mps) * np.array([math.cos(heading), math.sin(heading), 0.0])
            motion = _chain_motion(steered_chain(rng, anchor, v0, t0, t1, style, space.ok))
        if motion is None:
            continue
        pos, _ = motion(t_check)
        if space.ok(pos) and _apart(pos, placed, sep_m):
            placed.append(pos)
            return kind, motion
    for k in range(200):  # fallback: a near-still hover somewhere acceptable, closer to others if need be
        sep_m *= 0.5 if k and k % 50 == 0 else 1.0
        anchor = _anchor(rng, rig, info, space)
        if anchor is None:
            continue
        motion = _hover_motion(anchor, 0.02, int(rng.integers(2**62)))
        pos, _ = motion(t_check)
        if space.ok(pos) and _apart(pos, placed, sep_m):
            placed.append(pos)
            return "hover-fallback", motion
    raise InputError(f"could not place drone {len(placed)} in range_m={space.range_m}: no room left")


@dataclass(frozen=True)
class RandomSetup:
    """What a ``random`` seed draws before any flight: the rig and the scenario settings.

    Attributes
    ----------
    rig : the cameras (``fps`` set, ``time_offset_s`` 0). offsets_s : per camera clock offset (s).
    lens_radius : per camera, the ideal normalised radius up to which its lens model is monotonic.
    sensors : per camera :class:`CameraSensor`. n_drones, points, merge_px, drone_size_m, duration_s.
    range_m : band of ranges from the rig centre (m). volume_centre : (3,) point the cameras converge on.
    volume_distance_m : its distance from the rig centre. baseline_m : widest camera pair (m).
    """

    rig: Rig
    offsets_s: tuple[float, ...]
    lens_radius: tuple[float, ...]
    sensors: tuple[CameraSensor, ...]
    n_drones: int
    points: bool
    merge_px: float
    drone_size_m: float
    duration_s: float
    range_m: tuple[float, float]
    volume_centre: np.ndarray
    volume_distance_m: float
    baseline_m: float

    @property
    def min_disparity_px(self) -> float:
        """Widest pair's disparity ``f_min B / r`` at the far end of the band (px)."""
        return float(min(c.focal_px for c in self.rig.cameras)) * self.baseline_m / self.range_m[1]


def random_setup(seed: int, overrides: Mapping[str, object] | None = None) -> RandomSetup:
    """The rig and settings of ``random`` for ``seed`` (cheap: no flight, no detections);
    :func:`build_random` starts from exactly this."""
    v = _resolve("random", RANDOM_OVERRIDES, overrides or {})
    rig_rng, draw_rng = np.random.default_rng(seed).spawn(5)[:2]
    # scenario settings: always drawn in the same order, then overridden
    n_cam = int(draw_rng.choice([2, 3, 4, 5, 6], p=[0.4, 0.3, 0.12, 0.1, 0.08]))
    n_drones = int(round(math.exp(draw_rng.uniform(0.0, math.log(30.49)))))
    points = bool(draw_rng.random() < 0.5)
    merge = float(draw_rng.uniform(2.0, 8.0))
    size_m = float(draw_rng.uniform(0.2, 1.2))
    n_cam = _resolved_int(v["n_cameras"]) if v["n_cameras"] is not None else n_cam
    n_drones = _resolved_int(v["n_drones"]) if v["n_drones"] is not None else n_drones
    points = bool(v["points"]) if v["points"] is not None else points
    merge = _pick(v["merge_px"], merge)
    size_m = _pick(v["drone_size_m"], size_m)
    sensors, drawn_sigmas = [], []
    for _ in range(6):  # always six draws, so n_cameras does not shift the later ones
        sig = math.exp(draw_rng.uniform(math.log(0.3), math.log(4.0)))
        drawn_sigmas.append(sig)
        eps, scale = draw_rng.uniform(0.03, 0.10), draw_rng.uniform(3.0, 6.0)
        pd, clutter, drop = draw_rng.uniform(0.7, 0.99), draw_rng.uniform(0.0, 3.0), draw_rng.uniform(0.0, 0.02)
        sensors.append(
            CameraSensor(
                _pick(v["pixel_sigma_px"], sig),
                float(eps),
                float(scale),
                math.inf,
                _pick(v["p_detect"], pd),
                _pick(v["clutter_per_image"], clutter),
                _pick(v["drop_prob"], drop),
            )
        )
    # the geometry follows the drawn noise, not an override of it: overriding a sensor setting
    # keeps the flight (the same flight at another noise level)
    sigma_max = max(drawn_sigmas[:n_cam])
    fps = None if v["fps"] is None else _resolved_number(v["fps"])
    info, b_max, volume, distance, _ = _random_rig(rig_rng, n_cam, fps, size_m, sigma_max)
    rig = info.rig
    z_far = min(_far_range_m(float(min(c.focal_px for c in rig.cameras)), b_max, sigma_max), 1.6 * distance)
    band = (
        _resolved_band(v["range_m"])
        if v["range_m"] is not None
        else (max(0.5 * distance, 1.0), max(z_far, 0.6 * distance + 1.0, 1.2 * distance))
    )
    if v["drone_size_m"] is None:
        size_m = min(size_m, max(0.15 * distance, 0.1))  # no 1 m drones 3 m from a 10 cm stereo pair
    return RandomSetup(
        rig,
        info.clock,
        info.r_max,
        tuple(sensors[:n_cam]),
        n_drones,
        points,
        merge,
        size_m,
        _resolved_number(v["duration_s"]),
        (float(band[0]), float(band[1])),
        volume,
        distance,
        b_max,
    )


def build_random(seed: int, overrides: Mapping[str, object]) -> tuple[Rig, TruthTable, DetectionTable, dict]:
    """Build the ``random`` scenario (see the module docstring).

    Overrides (None or absent: drawn from the seed): ``duration_s`` (20), ``n_drones``,
    ``n_cameras`` (2-6), ``fps`` (every camera at this rate), ``range_m`` (band from the
    rig centre), ``pixel_sigma_px`` (every camera's core std), ``p_detect``,
    ``clutter_per_image``, ``merge_px``, ``drone_size_m``, ``drop_prob`` (every camera),
    ``points`` (True: points, False: boxes).
    """
    setup = random_setup(seed, overrides)
    flight_rng, stretch_rng, sensor_rng = np.random.default_rng(seed).spawn(5)[2:]
    rig, sensors, band, distance, volume = (
        setup.rig,
        setup.sensors,
        setup.range_m,
        setup.volume_distance_m,
        setup.volume_centre,
    )
    info = _RigInfo(rig, setup.lens_radius, setup.offsets_s)
    n_cam, n_drones, points, merge, size_m, duration = (
        len(rig),
        setup.n_drones,
        setup.points,
        setup.merge_px,
        setup.drone_size_m,
        setup.duration_s,
    )
    b_max = setup.baseline_m
    centre = np.mean([c.center_world for c in rig.cameras], axis=0)
    space = _space_for(rig, centre=centre, range_m=band, z_m=(0.3, math.inf), min_depth_m=max(0.5, 0.25 * band[0]))
    view_half_width = distance * 0.5 * min(c.width / c.K[0, 0] for c in rig.cameras)  # (m) at the volume centre
    half_width = 0.4 * view_half_width  # drones steer back towards the centre beyond this
    v_max = float(np.clip(min(0.25 * distance, 0.25 * view_half_width), 0.5, 20.0))  # >= ~8 s to cross the view
    tick_hz = max(_fps(c) for c in rig.cameras)
    n_ticks = max(1, round(duration * tick_hz))
    t_end = (n_ticks - 1) / tick_hz
    clocks = tuple(
        _Clock(*exposure_schedule(_fps(c), info.clock[i], tick_hz, n_ticks)) for i, c in enumerate(rig.cameras)
    )
    drop_root, detect_rng = sensor_rng.spawn(2)
    drop_rngs = drop_root.spawn(n_cam)
    delivered = tuple(drop_rngs[c].random(clocks[c].tick.size) >= sensors[c].drop_prob for c in range(n_cam))

    t_check = np.arange(-0.05, t_end + 0.05 + 1e-9, _CHECK_DT_S)
    placed: list[np.ndarray] = []
    kinds, motions = [], []
    sep = min(2.0 * size_m, 0.1 * distance)
    for drone_rng in flight_rng.spawn(n_drones):
        kind, motion = _random_drone(
            drone_rng, rig, info, space, volume, distance, half_width, v_max, t_check, placed, sep, -0.05, t_end + 0.05
        )
        kinds.append(kind)
        motions.append(motion)
    world = _World(info, tick_hz, n_ticks, clocks, delivered, tuple(motions), tuple(kinds))
    obs = _observe(world)

    # one-camera stretches: every camera but one hides the drone for 1-15 s (drone 0 always, others 35 %)
    occlusions: list[Occlusion] = []
    seen0 = _seen(world, obs, ())
    for i in range(n_drones):
        r = stretch_rng.random()
        length = float(stretch_rng.uniform(1.0, 15.0))
        start_u = float(stretch_rng.random())
        if i > 0 and r >= 0.35:
            continue
        length = min(length, 0.3 * duration)
        t0 = start_u * max(duration - length, 0.0)
        share = [
            float(np.mean(s[i][(clk.t_exp >= t0) & (clk.t_exp <= t0 + length)]))
            if np.any((clk.t_exp >= t0) & (clk.t_exp <= t0 + length))
            else 0.0
            for s, clk in zip(seen0, clocks)
        ]
        if max(share) == 0.0:
            continue
        keep = int(np.argmax(share))
        occlusions += [Occlusion(i, name, t0, t0 + length) for c, name in enumerate(rig.names) if c != keep]

    truth, det, views, dropped = _assemble(
        world, obs, occlusions, sensors, points=points, drone_size_m=size_m, merge_px=merge, rng=detect_rng
    )
    meta = _meta(
        world,
        sensors,
        views,
        occlusions,
        dropped,
        duration_s=duration,
        points=points,
        drone_size_m=size_m,
        merge_px=merge,
        range_m=band,
        extra={
            "volume_centre_m": volume.tolist(),
            "volume_distance_m": distance,
            "min_disparity_px": float(min(c.focal_px for c in rig.cameras)) * b_max / band[1],
            "speed_max_mps": v_max,
        },
    )
    return rig, truth, det, meta


# ============================================================================ consumer network
#: Nominal consumer cameras: size, fx, fy, OpenCV [k1, k2, p1, p2, k3], fps. Chosen from the
#: issue's description of the real flights (f 880-1550 px, one 1440x1080 camera with non-square
#: pixels) and generic lens types (an action camera's strong barrel, mild camcorder lenses, an
#: HDV-style 1440x1080 sensor whose pixels are 4:3 wide); not fitted to any dataset.
CONSUMER_CAMERAS = (
    ("cam0", (1920, 1080), 900.0, 900.0, (-0.25, 0.07, 0.0, 0.0, -0.01), NTSC_60),  # action camera
    ("cam1", (1920, 1080), 1400.0, 1400.0, (-0.03, 0.05, 0.0, 0.0, -0.05), 50.0),
    ("cam2", (1920, 1080), 1550.0, 1550.0, (-0.02, 0.03, 0.0, 0.0, -0.08), NTSC_30),
    ("cam3", (1440, 1080), 1125.0, 1500.0, (-0.08, 0.10, 0.0, 0.0, -0.05), 25.0),  # non-square pixels
)
_CONSUMER_RANGE_M = (28.0, 110.0)
_CONSUMER_Z_M = (6.0, 45.0)
_CONSUMER_SPEED_MPS = (6.0, 15.0)


def _consumer_rig(rng: np.random.Generator) -> _RigInfo:
    """Four cameras on an arc of 110-200 deg around the field centre, 55-70 m from it,
    1.2-2 m high, aimed 14-24 m above the centre; focal lengths jittered by up to 1 %,
    distortion coefficients by up to 20 %."""
    arc = math.radians(rng.uniform(110.0, 200.0))
    a0 = rng.uniform(0, 2 * math.pi)
    az = a0 + np.sort(np.r_[0.0, 1.0, rng.uniform(0.2, 0.8, 2)]) * arc
    order = rng.permutation(4)  # which camera model stands where
    cams: list[tuple[int, Camera, float, float]] = []
    for slot, m in enumerate(order.tolist()):
        name, size, fx, fy, dist, fps = CONSUMER_CAMERAS[m]
        radius = rng.uniform(55.0, 70.0)
        a = az[slot]
        position = np.array([radius * math.cos(a), radius * math.sin(a), rng.uniform(1.2, 2.0)])
        aim = np.array([rng.normal(0, 5.0), rng.normal(0, 5.0), rng.uniform(14.0, 24.0)])
        scale = 1.0 + float(np.clip(rng.normal(0, 0.005), -0.01, 0.01))
        fxj, fyj = fx * scale * (1 + float(np.clip(rng.normal(0, 0.003), -0.005, 0.005))), fy * scale
        pp = (size[0] / 2 + rng.normal(0, 0.01 * size[0]), size[1] / 2 + rng.normal(0, 0.01 * size[1]))
        up = np.array([rng.normal(0, 0.015), rng.normal(0, 0.015), 1.0])
        offset = float(rng.uniform(-0.02, 0.02))

        def draw(rng: np.random.Generator = rng, dist: tuple = dist) -> np.ndarray:
            return np.asarray(dist) * rng.uniform(0.8, 1.2, 5)

        cam, rm = _lensed_camera(
            rng, draw, name=name, size=size, fx=fxj, fy=fyj, pp=pp, position=position, target=aim, up=up, fps=fps
        )
        cams.append((m, cam, rm, offset))
    cams.sort(key=lambda x: x[0])  # rig order cam0..cam3
    return _RigInfo(
        Rig(tuple(c for _, c, _, _ in cams)), tuple(r for _, _, r, _ in cams), tuple(o for _, _, _, o in cams)
    )


def _consumer_drone(
    rng: np.random.Generator,
    rig: Rig,
    info: _RigInfo,
    space: _Space,
    t_check: np.ndarray,
    placed: list[np.ndarray],
    t0: float,
    t1: float,
    clocks,
    delivered,
    ticks,
) -> Motion:
    """A smooth 6-15 m/s chain of turns, climbs and speed changes around the field; the
    try (of up to 12) with the best natural multi-view coverage above 0.9 wins early."""
    best, best_cov = None, -1.0
    for _ in range(12):
        # waypoints the pilot heads for in turn (30-60 s each): varied heights and centres
        homes = np.column_stack([rng.normal(0, 8.0, 8), rng.normal(0, 8.0, 8), rng.uniform(12.0, 38.0, 8)])
        style = _ChainStyle(
            speed_mps=(6.5, 14.5),
            climb_mps=rng.uniform(2.0, 4.0),
            accel_max_mps2=rng.uniform(6.0, 8.0),
            yaw_rate_max_radps=rng.uniform(0.6, 0.9),
            turn_prob=rng.uniform(0.4, 0.6),
            segment_s=(1.5, 5.0),
            home=homes,
            home_radius_m=rng.uniform(10.0, 18.0),
            home_period_s=rng.uniform(30.0, 60.0),
            cruise_share=0.6,
        )
        start = homes[0] + np.r_[rng.normal(0, 5.0, 2), 0.0]
        heading = rng.uniform(0, 2 * math.pi)
        v0 = rng.uniform(8.0, 12.0) * np.array([math.cos(heading), math.sin(heading), 0.0])
        if not space.ok(start[None]):
            continue
        motion = _chain_motion(steered_chain(rng, start, v0, t0, t1, style, space.ok, tries=30))
        if motion is None:
            continue
        pos, vel = motion(t_check)
        if not (space.ok(pos, vel) and _apart(pos, placed, 3.0)):
            continue
        seen = []
        for c, cam in enumerate(rig.cameras):
            p, _ = motion(clocks[c].t_exp)
            seen.append((_in_view(cam, info.r_max[c], p)[0] & delivered[c])[None])
        cov = float(np.mean(windowed_views(ticks, [c.t_exp for c in clocks], seen)[0] >= 2))
        if cov > best_cov:
            best, best_cov = (motion, pos), cov
        if cov >= 0.92:
            break
    if best is None:
        raise InputError("consumer-network: could not fly a drone inside the camera network's limits")
    placed.append(best[1])
    return best[0]


_MIN_STRETCH_S = 1.0 + MULTIVIEW_WINDOW_S  # an occlusion this long leaves >= 1 s of ticks without two views


def _plan_dropouts(
    rng: np.random.Generator, world: _World, obs: _Observed, target: float, duration: float
) -> list[Occlusion]:
    """Stretches of 1-15 s where the detections of every camera but one (75 %) or of all
    cameras (25 %) drop out, placed where the drone is otherwise seen by two or more, until
    the share of ticks with >= 2 views within 50 ms comes down to ``target``. First, every
    moment (< 1 s) the drone grazes a frustum edge becomes a stretch of 1-2.5 s."""
    rig = world.info.rig
    n = obs.tick_pos.shape[0]
    ticks = np.arange(world.n_ticks) / world.tick_hz
    exposures = [c.t_exp for c in world.clocks]
    occl: list[Occlusion] = []
    for i in range(n):
        hidden = [np.zeros(e.size, bool) for e in exposures]
        frusta = [f[i] for f in obs.frusta]

        def views_now(frusta: list[np.ndarray] = frusta, hidden: list[np.ndarray] = hidden) -> np.ndarray:
            return windowed_views(ticks, exposures, [(f & ~h)[None] for f, h in zip(frusta, hidden)])[0]

        def hide(t0: float, length: float, keep: int, i: int = i, hidden: list[np.ndarray] = hidden) -> None:
            for c, name in enumerate(rig.names):
                if c != keep:
                    occl.append(Occlusion(i, name, t0, t0 + length))
                    hidden[c] |= (exposures[c] >= t0) & (exposures[c] <= t0 + length)

        def survivor(t0: float, length: float, frusta: list[np.ndarray] = frusta) -> int:
            share = [
                float(np.mean(f[(e >= t0) & (e <= t0 + length)])) if np.any((e >= t0) & (e <= t0 + length)) else 0.0
                for f, e in zip(frusta, exposures)
            ]
            return int(np.argmax(share)) if max(share) > 0 else -1

        views = views_now()
        for a, b in _runs(views < 2):
            if (b - a) / world.tick_hz >= 1.0:
                continue
            length = float(rng.uniform(_MIN_STRETCH_S, 2.5))
            t0 = max(0.0, 0.5 * (a + b - 1) / world.tick_hz - 0.5 * length)
            hide(t0, length, survivor(t0, length))
        views = views_now()
        for _ in range(400):
            frac = float(np.mean(views >= 2))
            if frac <= target + 0.5 / max(views.size, 1):
                break
            length = float(rng.uniform(_MIN_STRETCH_S, 15.0))
            t0 = float(rng.uniform(0.0, max(duration - length, 0.0)))
            keep_one = rng.random() < 0.75
            a, b = np.searchsorted(ticks, [t0 - 1.0, t0 + length + 1.0])
            if np.any(views[a:b] < 2):
                continue  # keep stretches apart (each run of < 2 views stays one stretch)
            # shorten the stretch so the coverage does not undershoot the target
            need = (frac - target) * views.size / world.tick_hz  # seconds of multi-view still to remove
            length = max(_MIN_STRETCH_S, min(length, need + MULTIVIEW_WINDOW_S))
            hide(t0, length, survivor(t0, length) if keep_one else -1)
            views = views_now()
    return occl


def build_consumer_network(seed: int, overrides: Mapping[str, object]) -> tuple[Rig, TruthTable, DetectionTable, dict]:
    """Build the ``consumer-network`` scenario (see the module docstring).

    Overrides: ``duration_s`` (240), ``n_drones`` (1; more overlay independent flights),
    ``pixel_sigma_px`` (every camera's core std; default: median errors drawn in
    1.2-3.7 px), ``p_detect`` (default drawn 0.9-0.98), ``clutter_per_image`` (drawn
    0-0.3), ``merge_px`` (4), ``drone_size_m`` (0.8), ``drop_prob`` (drawn 0-0.5 %),
    ``multiview_target`` (share of ticks with >= 2 views within 50 ms; drawn 0.83-0.85).
    """
    v = _resolve("consumer-network", CONSUMER_OVERRIDES, overrides)
    rig_rng, draw_rng, flight_rng, stretch_rng, sensor_rng = np.random.default_rng(seed).spawn(5)
    duration = _resolved_number(v["duration_s"])
    n_drones = _resolved_int(v["n_drones"])
    target = _pick(v["multiview_target"], float(draw_rng.uniform(0.83, 0.85)))
    medians = np.sort(draw_rng.uniform(1.2, 3.7, 4))
    medians[0], medians[-1] = 1.2 + 0.3 * draw_rng.random(), 3.4 + 0.3 * draw_rng.random()  # span the band
    medians = draw_rng.permutation(medians)
    sensors = []
    for c in range(4):
        eps = float(draw_rng.uniform(0.03, 0.08))
        core_guess = medians[c] / 1.1774
        scale = float(max(1.5, draw_rng.uniform(4.0, 5.0) / core_guess))
        sigma = float(medians[c] / mixture_median(eps, scale))
        pd, clutter, drop = draw_rng.uniform(0.9, 0.98), draw_rng.uniform(0.0, 0.3), draw_rng.uniform(0.0, 0.005)
        sensors.append(
            CameraSensor(
                _pick(v["pixel_sigma_px"], sigma),
                eps,
                scale,
                13.0,
                _pick(v["p_detect"], pd),
                _pick(v["clutter_per_image"], clutter),
                _pick(v["drop_prob"], drop),
            )
        )
    info = _consumer_rig(rig_rng)
    rig = info.rig
    space = _space_for(
        rig,
        centre=np.zeros(3),
        range_m=_CONSUMER_RANGE_M,
        z_m=_CONSUMER_Z_M,
        min_depth_m=5.0,
        speed_mps=_CONSUMER_SPEED_MPS,
        per_camera_range=True,
    )
    tick_hz = max(_fps(c) for c in rig.cameras)
    n_ticks = max(1, round(duration * tick_hz))
    t_end = (n_ticks - 1) / tick_hz
    ticks = np.arange(n_ticks) / tick_hz
    clocks = tuple(
        _Clock(*exposure_schedule(_fps(c), info.clock[i], tick_hz, n_ticks)) for i, c in enumerate(rig.cameras)
    )
    drop_root, detect_rng = sensor_rng.spawn(2)
    drop_rngs = drop_root.spawn(4)
    delivered = tuple(drop_rngs[c].random(clocks[c].tick.size) >= sensors[c].drop_prob for c in range(4))
    t_check = np.arange(-0.05, t_end + 0.05 + 1e-9, 0.1)
    placed: list[np.ndarray] = []
    motions = tuple(
        _consumer_drone(r, rig, info, space, t_check, placed, -0.05, t_end + 0.05, clocks, delivered, ticks)
        for r in flight_rng.spawn(n_drones)
    )
    world = _World(info, tick_hz, n_ticks, clocks, delivered, motions, ("network-flight",) * n_drones)
    obs = _observe(world)
    occlusions = _plan_dropouts(stretch_rng, world, obs, target, duration)
    truth, det, views, dropped = _assemble(
        world,
        obs,
        occlusions,
        sensors,
        points=True,
        drone_size_m=_resolved_number(v["drone_size_m"]),
        merge_px=_resolved_number(v["merge_px"]),
        rng=detect_rng,
    )
    meta = _meta(
        world,
        sensors,
        views,
        occlusions,
        dropped,
        duration_s=duration,
        points=True,
        drone_size_m=_resolved_number(v["drone_size_m"]),
        merge_px=_resolved_number(v["merge_px"]),
        range_m=_CONSUMER_RANGE_M,
        extra={"multiview_target": target, "altitude_m": list(_CONSUMER_Z_M), "speed_mps": list(_CONSUMER_SPEED_MPS)},
    )
    return rig, truth, det, meta
