"""Named synthetic scenarios: a rig, drone flights, ground truth and detections.

``build_scenario(name, seed=..., **overrides)`` is the one entry point. Every scenario
accepts the same overrides (:data:`COMMON_OVERRIDES` plus ``duration_s``, ``n_drones``,
``range_m``); a scenario may accept more (lightshow-1000: ``n_cameras``). Randomness: ``np.random.default_rng(seed)`` is split with
``Generator.spawn`` into one stream for the flights and one for the detections, so
changing a sensor setting (noise, p_detect, clutter, drops) never changes a trajectory.

Flights are sampled and then checked (range band, inside the images, separation from
the drones already placed); a sample that fails is redrawn, and after many failures
the drone falls back to a hover that satisfies the checks (recorded in ``meta``).

Rigs. swarm-50's two cameras converge on a point 25 m ahead so that their shared field
of view starts at about 5 m, the near end of its 5-60 m band; every drone but the
fly-throughs is seen by both cameras for the whole flight. lightshow-1000 has three
cameras (left, right and a raised ``top``): with only a horizontal baseline, a formation
row facing the rig lies in one epipolar plane, so every drone of that row projects onto
the same epipolar line and two-view pairing within the row is arbitrary; a third centre
off the baseline gives a second, crossing epipolar line that singles out the match.
``n_cameras=2`` keeps the two-camera rig for comparison (same flight, same seed).

``random`` and ``consumer-network`` (:mod:`scenarios.random_suite`) are built by their
own functions (:class:`SuiteSpec`): unsynchronised cameras with their own frame rates
and clocks, lens distortion, heavy-tailed per-camera noise; detections carry the exact
exposure time (``DetectionTable.t_obs_s``) and ``time_s`` is the tick of a common
frame clock at the highest camera rate. Their overrides default to None ("drawn from
the seed"); see :data:`scenarios.random_suite.RANDOM_OVERRIDES` and
:data:`~scenarios.random_suite.CONSUMER_OVERRIDES`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from geometry.builders import look_at_camera, parallel_stereo_rig
from geometry.errors import InputError
from geometry.rig import Rig
from scenarios import random_suite
from scenarios import trajectories as tr
from scenarios.sensors import Occlusion, SensorModel, synthesize_detections, visibility
from scenarios.tables import DetectionTable, TruthTable

G_MPS2 = 9.80665

#: Sensor and timing overrides every scenario accepts, with their defaults.
COMMON_OVERRIDES: dict[str, object] = {
    "pixel_sigma_px": 1.0,
    "p_detect": 0.95,
    "clutter_per_image": 1.0,
    "merge_px": 3.0,
    "drone_size_m": 0.35,
    "drop_prob": 0.0,
    "fps": 30.0,
}
_SENSOR_KEYS = ("pixel_sigma_px", "p_detect", "clutter_per_image", "merge_px", "drone_size_m", "drop_prob")


@dataclass(frozen=True, eq=False)
class Scenario:
    """One synthetic flight: the rig, what happened (truth), what the cameras saw."""

    rig: Rig
    truth: TruthTable
    detections: DetectionTable
    meta: dict[str, Any]


@dataclass(frozen=True)
class Flight:
    """Trajectories of N drones at T times: positions, velocities (N, T, 3); one motion
    name per drone; the occlusions the scenario imposes."""

    positions: np.ndarray
    velocities: np.ndarray
    motions: tuple[str, ...]
    occlusions: tuple[Occlusion, ...] = ()


@dataclass(frozen=True)
class Params:
    """Resolved scenario parameters (defaults with overrides applied)."""

    duration_s: float
    fps: float
    n_drones: int
    range_m: tuple[float, float]
    sensor: SensorModel
    extra: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class ScenarioSpec:
    """A named scenario: description, defaults, rig builder ``make_rig(params)``, flight
    sampler ``fly(rig, times_s, params, rng) -> Flight`` and any scenario-only overrides
    ``extra_overrides`` (name -> default; validated by :data:`_EXTRA_CHECKS`)."""

    name: str
    description: str
    duration_s: float
    n_drones: int
    range_m: tuple[float, float]
    make_rig: Callable[[Params], Rig] = field(repr=False)
    fly: Callable[[Rig, np.ndarray, Params, np.random.Generator], Flight] = field(repr=False)
    extra_overrides: Mapping[str, object] = field(default_factory=dict)

    @property
    def overrides(self) -> dict[str, object]:
        """Every accepted override with its default for this scenario."""
        return {
            "duration_s": self.duration_s,
            "n_drones": self.n_drones,
            "range_m": self.range_m,
            **COMMON_OVERRIDES,
            **self.extra_overrides,
        }


@dataclass(frozen=True)
class SuiteSpec:
    """A scenario with its own builder ``build(seed, overrides) -> (rig, truth,
    detections, meta)`` and its own overrides (name -> default, None = drawn from the
    seed); ``n_drones`` is None when the seed draws it."""

    name: str
    description: str
    duration_s: float
    n_drones: int | None
    defaults: Mapping[str, object] = field(repr=False)
    build: Callable[[int, Mapping[str, object]], tuple[Rig, TruthTable, DetectionTable, dict[str, Any]]] = field(
        repr=False
    )

    @property
    def overrides(self) -> dict[str, object]:
        """Every accepted override with its default (None: drawn from the seed)."""
        return dict(self.defaults)


# --------------------------------------------------------------------- placement helpers
def rig_centre(rig: Rig) -> np.ndarray:
    """(3,) mean camera centre (m, world)."""
    return np.mean([cam.center_world for cam in rig.cameras], axis=0)


def _forward(rig: Rig) -> np.ndarray:
    f = np.mean([cam.R[2] for cam in rig.cameras], axis=0)
    return f / np.linalg.norm(f)


def _views(rig: Rig, points: np.ndarray, margin_px: float) -> np.ndarray:
    return np.sum([cam.is_visible(points, margin_px=margin_px) for cam in rig.cameras], axis=0)


def sample_point(
    rig: Rig, rng: np.random.Generator, range_m: tuple[float, float], *, min_views: int, margin_px: float = 60.0
) -> np.ndarray | None:
    """A point at a range in ``range_m`` from the rig centre seen by >= ``min_views``
    cameras (pixel margin ``margin_px``): a random pixel of a random camera pushed out
    along its ray to a random range. None after 200 failed draws."""
    centre = rig_centre(rig)
    for _ in range(200):
        cam = rig.cameras[int(rng.integers(len(rig)))]
        pix = rng.uniform((margin_px, margin_px), (cam.width - margin_px, cam.height - margin_px))[None]
        origin, d = cam.rays(pix)
        r = rng.uniform(*range_m)
        oc = origin - centre
        b = float(d[0] @ oc)
        disc = b * b - (float(oc @ oc) - r * r)  # |o + s d - c| = r  =>  s^2 + 2 b s + |oc|^2 - r^2 = 0
        if disc < 0:
            continue
        p = origin + (-b + math.sqrt(disc)) * d[0]
        if _views(rig, p[None], margin_px)[0] >= min_views:
            return p
    return None


@dataclass(frozen=True)
class _Limits:
    """What an accepted trajectory must satisfy at every sample."""

    range_m: tuple[float, float] | None
    min_views: int
    margin_px: float = 40.0
    z_m: tuple[float, float] = (-math.inf, math.inf)
    separation_m: float = 1.0


def _acceptable(rig: Rig, pos: np.ndarray, placed: Sequence[np.ndarray], lim: _Limits) -> bool:
    """True when ``pos`` (T, 3) stays in the band, the images and apart from ``placed``."""
    if lim.range_m is not None:
        r = np.linalg.norm(pos - rig_centre(rig), axis=1)
        if r.min() < lim.range_m[0] or r.max() > lim.range_m[1]:
            return False
    if pos[:, 2].min() < lim.z_m[0] or pos[:, 2].max() > lim.z_m[1]:
        return False
    if np.any(_views(rig, pos, lim.margin_px) < lim.min_views):
        return False
    return all(np.min(np.linalg.norm(pos - other, axis=1)) >= lim.separation_m for other in placed)


def _place(rig, times, rng, propose, lim, placed, motions) -> None:
    """Draw ``propose(rng, anchor, attempt) -> (name, pos, vel)`` until one is acceptable;
    fall back to a near-still hover at an acceptable anchor. Appends to placed/motions."""
    for attempt in range(150):
        anchor = sample_point(rig, rng, lim.range_m or (1.0, 1e3), min_views=lim.min_views, margin_px=lim.margin_px * 2)
        if anchor is None:
            break
        name, pos, vel = propose(rng, anchor, attempt)
        if _acceptable(rig, pos, [p for p, _ in placed], lim):
            placed.append((pos, vel))
            motions.append(name)
            return
    relaxed = _Limits(lim.range_m, lim.min_views, 0.0, lim.z_m, lim.separation_m)  # same views, no pixel margin
    for _ in range(200):
        anchor = sample_point(rig, rng, lim.range_m or (1.0, 1e3), min_views=lim.min_views, margin_px=lim.margin_px)
        if anchor is None:
            continue
        pos, vel = tr.hover_jitter(times, anchor_world=anchor, rng=rng, amplitude_m=0.02)
        if _acceptable(rig, pos, [p for p, _ in placed], relaxed):
            placed.append((pos, vel))
            motions.append("hover-fallback")
            return
    raise InputError(
        f"could not place drone {len(placed)}: range_m={lim.range_m} leaves no room seen by {lim.min_views} camera(s)"
    )


def _flight(placed, motions, occlusions=()) -> Flight:
    return Flight(np.stack([p for p, _ in placed]), np.stack([v for _, v in placed]), tuple(motions), tuple(occlusions))


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _horizontal(rng: np.random.Generator, speed: float) -> np.ndarray:
    a = rng.uniform(0, 2 * math.pi)
    return np.array([speed * math.cos(a), speed * math.sin(a), 0.0])


# --------------------------------------------------------------------- motion proposals
_SLOW_TURN_RADPS = 0.6


def _gentle_proposal(times: np.ndarray, width_m: float) -> Callable:
    """Slow constant-velocity drifts (0.3-1.5 m/s), slow coordinated turns and racetracks
    (0.15-0.6 rad/s). Turn radii stay below ~0.4 of the band width so circles fit the band:
    in a narrow band the turning drones fly slower."""
    mid = float(times.mean()) if times.size else 0.0

    def propose(rng: np.random.Generator, anchor: np.ndarray, attempt: int):
        kind = ("cv", "turn", "racetrack")[int(rng.integers(3 if attempt < 100 else 2) + (attempt >= 100))]
        v = _horizontal(rng, rng.uniform(0.3, 1.5))
        if kind == "cv":
            pos, vel = tr.constant_velocity(times, position_world=anchor, velocity_mps=v, t_ref_s=mid)
            return "constant-velocity", pos, vel
        w = rng.uniform(0.15, _SLOW_TURN_RADPS)
        # A slow turn that fits the band: radius v/w <= 0.4 band width, by flying slower
        # (never by turning faster, which would make a gentle flight a tight manoeuvre).
        v = v * min(1.0, 0.4 * width_m * w / float(np.linalg.norm(v)))
        w *= rng.choice((-1.0, 1.0))
        if kind == "turn":
            return (
                "coordinated-turn",
                *tr.coordinated_turn(times, position_world=anchor, velocity_mps=v, yaw_rate_radps=w),
            )
        pos, vel = tr.racetrack(
            times,
            position_world=anchor,
            velocity_mps=v,
            straight_s=rng.uniform(1.0, 4.0),
            yaw_rate_radps=w,
            t0_s=float(times[0]) if times.size else 0.0,
        )
        return "racetrack", pos, vel

    return propose


def _gentle_flight(
    rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator, z_m=(-math.inf, math.inf)
) -> Flight:
    lim = _Limits(p.range_m, len(rig), z_m=z_m)
    placed: list = []
    motions: list[str] = []
    propose = _gentle_proposal(times, p.range_m[1] - p.range_m[0])
    for _ in range(p.n_drones):
        _place(rig, times, rng, propose, lim, placed, motions)
    return _flight(placed, motions)


def _fly_seed_airsim(rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator) -> Flight:
    return _gentle_flight(rig, times, p, rng, z_m=(-2.0, 3.0))


def _fly_occlusion(rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator) -> Flight:
    """Gentle flight; drone 0 hidden from the right camera for 2 s (at most 40 % of the
    flight) centred on mid-flight (t = 4..6 s for the default 10 s)."""
    flight = _gentle_flight(rig, times, p, rng)
    gap = min(2.0, 0.4 * p.duration_s)
    t0 = 0.5 * p.duration_s - 0.5 * gap
    occ = Occlusion(drone_id=0, camera=rig.names[-1], t0_s=t0, t1_s=t0 + gap)
    return Flight(flight.positions, flight.velocities, flight.motions, (occ,))


def _fly_crossing(rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator) -> Flight:
    """Straight lines at 2-4 m/s through one point at mid-flight (a frame time). Depth
    offsets up to +-0.15 m keep the drones apart in 3D while their images merge."""
    n = p.n_drones
    fwd = _forward(rig)
    right = np.cross(fwd, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    point = rig_centre(rig) + rng.uniform(*p.range_m) * fwd
    t_cross = round(0.5 * (times.size - 1)) / p.fps if times.size else 0.0
    # Directions within +-20 deg of horizontal in the image plane, both senses, spread out.
    tilt = np.deg2rad(np.linspace(-20, 20, n) if n > 1 else np.zeros(1)) + rng.normal(0, np.deg2rad(2), n)
    sense = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    speed = rng.uniform(2.0, 4.0, n)
    lateral = sense[:, None] * (np.cos(tilt)[:, None] * right + np.sin(tilt)[:, None] * up)
    vel = speed[:, None] * lateral + rng.uniform(-0.3, 0.3, n)[:, None] * fwd
    depth = np.linspace(-0.15, 0.15, n) if n > 1 else np.zeros(1)
    offsets = depth[:, None] * fwd + rng.normal(0, 0.01, (n, 2)) @ np.stack([right, up])
    pos, v = tr.crossing_paths(times, point_world=point, time_s=t_cross, velocities_mps=vel, offsets_world=offsets)
    return Flight(pos, v, ("crossing",) * n)


def _maneuver_proposal(times: np.ndarray, a_max: tuple[float, float], v_max: tuple[float, float]) -> Callable:
    """Random manoeuvres (constant-acceleration and turn segments, |w| <= 1.5 rad/s)
    around a home point; softened on repeated failures."""
    t0, t1 = (float(times[0]), float(times[-1])) if times.size else (0.0, 0.0)

    def propose(rng: np.random.Generator, anchor: np.ndarray, attempt: int):
        soften = 0.985**attempt
        speed_max = rng.uniform(*v_max) * soften
        segs = tr.random_maneuver_segments(
            rng=rng,
            position_world=anchor,
            velocity_mps=_horizontal(rng, 0.5 * speed_max),
            t0_s=t0,
            t1_s=t1,
            accel_max_mps2=rng.uniform(*a_max),
            speed_max_mps=speed_max,
            yaw_rate_max_radps=1.5,
            turn_prob=rng.uniform(0.3, 0.7),
            home_world=anchor,
            home_radius_m=rng.uniform(1.0, 3.0) * soften + 0.5,
        )
        return "random-maneuver", *tr.evaluate_segments(times, segs)

    return propose


def _fly_maneuver(rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator) -> Flight:
    lim = _Limits(p.range_m, len(rig))
    placed: list = []
    motions: list[str] = []
    propose = _maneuver_proposal(times, (0.5 * 2 * G_MPS2, 2 * G_MPS2), (6.0, 12.0))
    for _ in range(p.n_drones):
        _place(rig, times, rng, propose, lim, placed, motions)
    return _flight(placed, motions)


def _swarm_proposal(times: np.ndarray, kind: str) -> Callable:
    gentle = _gentle_proposal(times, 10.0)
    manoeuvre = _maneuver_proposal(times, (3.0, 5.0), (2.0, 8.0))
    mid = float(times.mean()) if times.size else 0.0

    def propose(rng: np.random.Generator, anchor: np.ndarray, attempt: int):
        soften = 0.98**attempt
        if kind == "hover":
            return "hover", *tr.hover_jitter(times, anchor_world=anchor, rng=rng, amplitude_m=rng.uniform(0.1, 0.3))
        if kind == "cv":
            v = _unit(rng) * rng.uniform(0.3, 4.0) * soften
            return "constant-velocity", *tr.constant_velocity(times, position_world=anchor, velocity_mps=v, t_ref_s=mid)
        if kind == "turn":
            speed = rng.uniform(1.0, 8.0) * soften
            radius = rng.uniform(2.0, 0.1 * float(np.linalg.norm(anchor)) + 2.5)
            v = _horizontal(rng, speed) + np.array([0, 0, rng.uniform(-0.2, 0.2)]) * soften
            w = min(1.5, speed / radius, 5.0 / speed) * rng.choice((-1.0, 1.0))  # |a| = v w <= 5 m/s^2
            return "coordinated-turn", *tr.coordinated_turn(
                times, position_world=anchor, velocity_mps=v, yaw_rate_radps=w, t_ref_s=mid
            )
        if kind == "maneuver":
            return manoeuvre(rng, anchor, attempt)
        return gentle(rng, anchor, attempt)

    return propose


def _lateral_reach(rig: Rig, fwd: np.ndarray, right: np.ndarray, depth_m: float) -> float:
    """Largest |offset| (m) along ``right`` that any image edge reaches at ``depth_m``
    along ``fwd`` from the rig centre, for cameras yawed (not pitched) about world z."""
    reach = 0.0
    for cam in rig.cameras:
        rel = cam.center_world - rig_centre(rig)
        x0, d = float(rel @ right), depth_m - float(rel @ fwd)
        yaw = math.atan2(float(cam.R[2] @ right), float(cam.R[2] @ fwd))
        half = math.atan(0.5 * cam.width / cam.focal_px)
        for edge in (yaw - half, yaw + half):
            reach = max(reach, abs(x0 + d * math.tan(max(-1.4, min(1.4, edge)))))
    return reach


def _fly_through(rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator, placed, motions) -> None:
    """A drone crossing the view laterally: starts and ends outside every image."""
    fwd = _forward(rig)
    right = np.cross(fwd, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    cam = rig.cameras[0]
    half_tan = 0.5 * cam.width / cam.focal_px
    for _ in range(100):
        depth = rng.uniform(max(p.range_m[0], 10.0), max(p.range_m[0], 10.0, 0.8 * p.range_m[1]))
        centre = rig_centre(rig) + depth * fwd + np.array([0, 0, rng.uniform(-0.2, 0.2) * depth * 0.5 / half_tan])
        reach = _lateral_reach(rig, fwd, right, depth) + 3.0
        side = rng.choice((-1.0, 1.0))
        span = rng.uniform(0.3, 0.5) * p.duration_s
        t_in = rng.uniform(0.1, 0.9 - span / max(p.duration_s, 1e-9)) * p.duration_s
        pos, vel = tr.fly_through(
            times,
            entry_world=centre - side * reach * right,
            exit_world=centre + side * reach * right,
            t_entry_s=t_in,
            t_exit_s=t_in + span,
        )
        views = _views(rig, pos, 0.0)
        speed = float(np.linalg.norm(vel[0])) if times.size else 0.0
        apart = all(np.min(np.linalg.norm(pos - q, axis=1)) >= 1.0 for q, _ in placed)
        if (
            speed <= 8.0
            and apart
            and (times.size == 0 or (views[0] == 0 and views[-1] == 0 and views.max() == len(rig)))
        ):
            placed.append((pos, vel))
            motions.append("fly-through")
            return
    _place(rig, times, rng, _swarm_proposal(times, "hover"), _Limits(p.range_m, len(rig)), placed, motions)


def _fly_swarm(rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator) -> Flight:
    """Mixed motions; about one drone in twelve flies through the view. Every other
    drone stays in the band and in every camera's image for the whole flight."""
    kinds = ("cv", "turn", "hover", "maneuver", "gentle")
    n_through = p.n_drones // 12
    placed: list = []
    motions: list[str] = []
    lo, hi = p.range_m
    for i in range(p.n_drones - n_through):
        propose = _swarm_proposal(times, kinds[i % len(kinds)])
        # Each drone gets its own slice of the band, so the near end is populated too.
        r = rng.uniform(lo, hi)
        band = (max(lo, 0.8 * r), min(hi, 1.2 * r + 1.0))
        _place(rig, times, rng, propose, _Limits(band, len(rig)), placed, motions)
    for _ in range(n_through):
        _fly_through(rig, times, p, rng, placed, motions)
    return _flight(placed, motions)


# --------------------------------------------------------------------- dense random swarm
_DENSE_KINDS = ("hover", "straight", "turn")


def _fly_dense_swarm(rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator) -> Flight:
    """Drones at random in the cameras' shared view, a third each hovering, flying straight
    at 1-10 m/s (any heading, climbing or sinking up to 2 m/s) and turning at 0.1-0.5 rad/s;
    each seen by every camera for the whole flight and at least 1.5 m from the others on a
    coarse time grid. No formation: the drones' images are scattered at random, so a
    two-camera rig's epipolar lines hold several of them by chance (the dense-swarm ghost
    problem), not by the structure of a show."""
    n = p.n_drones
    placed: list[np.ndarray] = []
    vels: list[np.ndarray] = []
    motions: list[str] = []
    probe = np.linspace(0, times.size - 1, min(times.size, 6)).round().astype(int)
    mid = float(times.mean()) if times.size else 0.0
    for i in range(n):
        kind = _DENSE_KINDS[i % len(_DENSE_KINDS)]
        for _ in range(400):
            anchor = sample_point(rig, rng, p.range_m, min_views=len(rig), margin_px=40.0)
            if anchor is None:
                raise InputError(f"could not place drone {i}: range_m={p.range_m} leaves no room seen by every camera")
            if kind == "hover":
                pos, vel = tr.hover_jitter(times, anchor_world=anchor, rng=rng, amplitude_m=0.1)
            elif kind == "straight":
                v = _horizontal(rng, rng.uniform(1.0, 10.0)) + np.array([0.0, 0.0, rng.uniform(-2.0, 2.0)])
                pos, vel = tr.constant_velocity(times, position_world=anchor, velocity_mps=v, t_ref_s=mid)
            else:
                v = _horizontal(rng, rng.uniform(1.0, 8.0))
                w = rng.uniform(0.1, 0.5) * rng.choice((-1.0, 1.0))
                pos, vel = tr.coordinated_turn(times, position_world=anchor, velocity_mps=v, yaw_rate_radps=w)
            if np.any(_views(rig, pos, 10.0) < len(rig)):
                continue
            r = np.linalg.norm(pos - rig_centre(rig), axis=1)
            if r.min() < 0.5 * p.range_m[0]:
                continue
            if placed:
                others = np.stack(placed)[:, probe]  # (k, probes, 3)
                if np.min(np.linalg.norm(others - pos[probe][None], axis=2)) < 1.5:
                    continue
            placed.append(pos)
            vels.append(vel)
            motions.append(kind)
            break
        else:
            raise InputError(f"could not place drone {i}: range_m={p.range_m} is too crowded for {n} drones")
    return Flight(np.stack(placed), np.stack(vels), tuple(motions))


# --------------------------------------------------------------------- light show
_SHAPES = ("grid", "ring", "sphere", "text")
# 5 s per formation with 4 s moves keeps peak speeds near 10 m/s for 1000 drones.
_SHOW_PERIOD_S = 5.0
_SHOW_TRANSITION_S = 4.0
_SHOW_JITTER_M = 0.05


def _shape(kind: str, n: int, spacing_m: float, centre: np.ndarray) -> np.ndarray:
    if kind == "grid":
        return tr.grid_formation(n, spacing_m=spacing_m, centre_world=centre)
    if kind == "ring":
        return tr.ring_formation(n, spacing_m=spacing_m, centre_world=centre)
    if kind == "sphere":
        return tr.sphere_formation(n, spacing_m=spacing_m, centre_world=centre)
    return tr.text_formation(n, spacing_m=spacing_m, centre_world=centre, text="3D")


def _fly_lightshow(rig: Rig, times: np.ndarray, p: Params, rng: np.random.Generator) -> Flight:
    """Formations (grid, ring, sphere, text, repeating) every 5 s with 4 s minimum-jerk
    moves; drones greedily assigned to the nearest free slot; 5 cm hover jitter. Slot
    spacing is 2 m plus twice the largest jitter, so drones in formation stay >= 2 m apart.
    The show centre lies on the left/right pair's axis (:func:`_show_axis`), so the flight
    does not depend on ``n_cameras``."""
    n = p.n_drones
    base, fwd = _show_axis(rig)
    centre = base + rng.uniform(*p.range_m) * fwd
    spacing = 2.0 + 2 * math.sqrt(3) * _SHOW_JITTER_M
    n_keys = max(2, math.floor(p.duration_s / _SHOW_PERIOD_S + 1e-9) + 1)
    key_times = np.linspace(0.0, (n_keys - 1) * _SHOW_PERIOD_S, n_keys)
    keys = [_shape(_SHAPES[0], n, spacing, centre)]
    for k in range(1, n_keys):
        slots = _shape(_SHAPES[k % len(_SHAPES)], n, spacing, centre)
        keys.append(slots[tr.assign_slots(keys[-1], slots)])
    transition = min(_SHOW_TRANSITION_S, _SHOW_PERIOD_S)
    pos, vel = tr.formation_morph(times, keyframes=np.stack(keys), key_times_s=key_times, transition_s=transition)
    jit, jit_v = tr.sinusoid_jitter(times, rng=rng, n_drones=n, amplitude_m=_SHOW_JITTER_M, period_range_s=(1.5, 5.0))
    return Flight(pos + jit, vel + jit_v, ("formation",) * n)


_SHOW_TILT_DEG = 17.0
_SHOW_BASELINE_M = 20.0
_SHOW_TOP_RISE_M = 12.0
# Off the pair's midpoint on purpose: with the third camera exactly above the midpoint, its
# baselines line up with the rows and columns of a grid formation and whole lattices of
# three-view-consistent ghosts appear (seen at half the show's range); a generic position
# breaks those coincidences.
_SHOW_TOP_POSITION_M = (3.7, -2.9, _SHOW_TOP_RISE_M)


def _show_axis(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """(3,) midpoint of the first two cameras (m, world) and (3,) unit mean optical axis."""
    pair = rig.cameras[:2]
    fwd = np.mean([cam.R[2] for cam in pair], axis=0)
    return np.mean([cam.center_world for cam in pair], axis=0), fwd / np.linalg.norm(fwd)


def _lightshow_rig(p: Params) -> Rig:
    """left / right: 20 m apart at height 0, parallel, tilted up 17 deg. With
    ``n_cameras=3`` (default) also ``top``, 12 m up and off their midpoint, aimed at the
    nominal show centre (the middle of ``range_m`` along the pair's axis). All
    f = 1400 px, 1920 x 1080."""
    tilt = math.radians(_SHOW_TILT_DEG)
    fwd = np.array([0.0, math.cos(tilt), math.sin(tilt)])
    half = 0.5 * _SHOW_BASELINE_M
    cams = [
        look_at_camera(
            name,
            (x, 0.0, 0.0),
            np.array([x, 0.0, 0.0]) + 100.0 * fwd,
            focal_px=1400.0,
            width=1920,
            height=1080,
            fps=p.fps,
        )
        for name, x in (("left", -half), ("right", half))
    ]
    if p.extra.get("n_cameras", 3) == 3:
        target = 0.5 * (p.range_m[0] + p.range_m[1]) * fwd
        cams.append(
            look_at_camera("top", _SHOW_TOP_POSITION_M, target, focal_px=1400.0, width=1920, height=1080, fps=p.fps)
        )
    return Rig(tuple(cams))


def _dense_rig(p: Params) -> Rig:
    """The light show's left/right pair (no third camera)."""
    return _lightshow_rig(replace(p, extra={"n_cameras": 2}))


def _stereo(baseline_m: float, focal_px: float) -> Callable[[Params], Rig]:
    def make(p: Params) -> Rig:
        return parallel_stereo_rig(baseline_m=baseline_m, focal_px=focal_px, width=1920, height=1080, fps=p.fps)

    return make


def _converging(baseline_m: float, focal_px: float, target_m: float) -> Callable[[Params], Rig]:
    """Two cameras at x = -+baseline/2 (height 0) both aimed at (0, target_m, 0)."""

    def make(p: Params) -> Rig:
        aim = (0.0, target_m, 0.0)
        return Rig(
            tuple(
                look_at_camera(name, (x, 0.0, 0.0), aim, focal_px=focal_px, width=1920, height=1080, fps=p.fps)
                for name, x in (("left", -0.5 * baseline_m), ("right", 0.5 * baseline_m))
            )
        )

    return make


def _camera_count(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value not in (2, 3):
        raise InputError(f"override n_cameras must be 2 or 3, got {value!r}")
    return int(value)


#: Validators of the scenario-only overrides (name -> checked value or InputError).
_EXTRA_CHECKS: dict[str, Callable[[object], object]] = {"n_cameras": _camera_count}


SCENARIOS: dict[str, ScenarioSpec | SuiteSpec] = {
    s.name: s
    for s in (
        ScenarioSpec(
            "seed-airsim",
            "paper's AirSim stereo pair (f=960 px, 0.12 m baseline); 4 drones drifting and turning slowly at 3-12 m",
            20.0,
            4,
            (3.0, 12.0),
            _stereo(0.12, 960.0),
            _fly_seed_airsim,
        ),
        ScenarioSpec(
            "crossing",
            "4 drones on straight lines at 2-4 m/s crossing one point ~15 m away at mid-flight "
            "(f=960 px, 1 m baseline)",
            10.0,
            4,
            (14.0, 16.0),
            _stereo(1.0, 960.0),
            _fly_crossing,
        ),
        ScenarioSpec(
            "occlusion",
            "3 gentle drones at 8-15 m; drone 0 hidden from the right camera for 2 s mid-flight (1 m baseline)",
            10.0,
            3,
            (8.0, 15.0),
            _stereo(1.0, 960.0),
            _fly_occlusion,
        ),
        ScenarioSpec(
            "maneuver",
            "5 drones at 15-40 m with sharp turns (up to 1.5 rad/s) and accelerations up to 2 g "
            "(f=1400 px, 2 m baseline)",
            20.0,
            5,
            (15.0, 40.0),
            _stereo(2.0, 1400.0),
            _fly_maneuver,
        ),
        ScenarioSpec(
            "swarm-50",
            "50 drones at 5-60 m with mixed motions (hover, straight, turns, manoeuvres, "
            "fly-throughs) on a 10 m baseline converging 25 m ahead (f=1400 px), all but the "
            "fly-throughs seen by both cameras",
            30.0,
            50,
            (5.0, 60.0),
            _converging(10.0, 1400.0, 25.0),
            _fly_swarm,
        ),
        ScenarioSpec(
            "lightshow-1000",
            "1000-drone light show ~110 m away morphing grid/ring/sphere/text every "
            "5 s; 3 cameras: left/right 20 m apart tilted up 17 deg plus 'top' 12 m above them, because "
            "formation rows lie in the pair's epipolar planes (n_cameras=2 drops 'top')",
            10.0,
            1000,
            (100.0, 120.0),
            _lightshow_rig,
            _fly_lightshow,
            {"n_cameras": 3},
        ),
        ScenarioSpec(
            "swarm-1000",
            "1000 drones at random (hover, straight lines at 1-10 m/s, turns) 40-160 m "
            "from a two-camera rig (the light show's left/right pair: 20 m apart, tilted up 17 deg, "
            "f=1400 px); every drone in both images, so same-frame stereo pairs are often ghosts",
            10.0,
            1000,
            (40.0, 160.0),
            _dense_rig,
            _fly_dense_swarm,
        ),
        SuiteSpec(
            "random",
            random_suite.RANDOM_DESCRIPTION,
            float(random_suite.RANDOM_OVERRIDES["duration_s"]),  # type: ignore[arg-type]
            None,
            random_suite.RANDOM_OVERRIDES,
            random_suite.build_random,
        ),
        SuiteSpec(
            "consumer-network",
            random_suite.CONSUMER_DESCRIPTION,
            float(random_suite.CONSUMER_OVERRIDES["duration_s"]),  # type: ignore[arg-type]
            int(random_suite.CONSUMER_OVERRIDES["n_drones"]),  # type: ignore[call-overload]
            random_suite.CONSUMER_OVERRIDES,
            random_suite.build_consumer_network,
        ),
    )
}


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every built-in scenario."""
    return [(s.name, s.description) for s in SCENARIOS.values()]


# --------------------------------------------------------------------- building
def _number(name: str, value: object, *, positive: bool = True) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not np.isfinite(value)
    ):
        raise InputError(f"override {name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise InputError(f"override {name} must be > 0, got {value!r}")
    return float(value)


def _resolve(spec: ScenarioSpec, overrides: Mapping[str, object]) -> Params:
    allowed = spec.overrides
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise InputError(f"unknown override(s) {unknown} for scenario {spec.name!r}; valid: {sorted(allowed)}")
    v = {**allowed, **overrides}
    n = v["n_drones"]
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"override n_drones must be a positive integer, got {n!r}")
    rng_m = v["range_m"]
    if not isinstance(rng_m, (tuple, list, np.ndarray)) or len(rng_m) != 2:
        raise InputError(f"override range_m must be (min, max) in metres, got {rng_m!r}")
    lo, hi = (_number("range_m", x) for x in rng_m)
    if lo > hi:
        raise InputError(f"override range_m must have min <= max, got {rng_m!r}")
    sensor = SensorModel(**{k: _number(k, v[k], positive=False) for k in _SENSOR_KEYS})  # type: ignore[arg-type]
    extra = {k: _EXTRA_CHECKS[k](v[k]) for k in spec.extra_overrides}
    return Params(_number("duration_s", v["duration_s"]), _number("fps", v["fps"]), int(n), (lo, hi), sensor, extra)


def _truth(rig: Rig, flight: Flight, times: np.ndarray) -> TruthTable:
    n, f = flight.positions.shape[:2]
    frame = np.repeat(np.arange(f, dtype=np.int64), n)
    drone = np.tile(np.arange(n, dtype=np.int64), f)
    pos = flight.positions.transpose(1, 0, 2).reshape(-1, 3)
    vel = flight.velocities.transpose(1, 0, 2).reshape(-1, 3)
    time_s = times[frame]
    views = visibility(rig, pos, time_s, drone, flight.occlusions).sum(axis=0)
    return TruthTable(frame=frame, time_s=time_s, drone_id=drone, position=pos, velocity=vel, visible_views=views)


def build_scenario(name: str, *, seed: int, **overrides: object) -> Scenario:
    """Build the named scenario.

    Parameters
    ----------
    name : a key of :data:`SCENARIOS`.
    seed : non-negative integer; equal seeds and overrides give identical tables.
    overrides : ``duration_s``, ``fps``, ``n_drones``, ``range_m=(min, max)`` (m from the rig
        centre: seed-airsim, occlusion, maneuver and swarm-50 keep every drone in the band
        for the whole flight (swarm-50's fly-throughs excepted); crossing draws the crossing
        point's range and lightshow-1000 the show centre's range from it), and the :class:`~scenarios.sensors.SensorModel` fields
        ``pixel_sigma_px, p_detect, clutter_per_image, merge_px, drone_size_m, drop_prob``.
        lightshow-1000 also takes ``n_cameras`` (3, default, or 2 without ``top``).
        ``random`` and ``consumer-network`` take their own (:class:`SuiteSpec`), e.g.
        ``n_drones``, ``duration_s``, and the sensor names above applied to every camera.

    Raises
    ------
    InputError
        Unknown scenario or override (the message lists the valid ones), or a bad value.
    """
    if name not in SCENARIOS:
        raise InputError(f"unknown scenario {name!r}; valid: {sorted(SCENARIOS)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    spec = SCENARIOS[name]
    if isinstance(spec, SuiteSpec):
        rig, truth, detections, extra = spec.build(int(seed), overrides)
        return Scenario(
            rig, truth, detections, {"scenario": name, "description": spec.description, "seed": int(seed), **extra}
        )
    params = _resolve(spec, overrides)
    flight_rng, sensor_rng = np.random.default_rng(int(seed)).spawn(2)
    times = np.arange(max(1, round(params.duration_s * params.fps))) / params.fps  # frame k at k / fps
    rig = spec.make_rig(params)
    flight = spec.fly(rig, times, params, flight_rng)
    truth = _truth(rig, flight, times)
    detections, delivered = synthesize_detections(
        rig, truth, model=params.sensor, rng=sensor_rng, occlusions=flight.occlusions
    )
    meta = {
        "scenario": name,
        "description": spec.description,
        "seed": int(seed),
        "params": {
            "duration_s": params.duration_s,
            "fps": params.fps,
            "n_drones": params.n_drones,
            "range_m": params.range_m,
            **asdict(params.sensor),
            **params.extra,
        },
        "n_frames": int(times.size),
        "motions": list(flight.motions),
        "occlusions": [asdict(o) for o in flight.occlusions],
        "dropped_frames": {cam: np.flatnonzero(~delivered[:, c]).tolist() for c, cam in enumerate(rig.names)},
    }
    return Scenario(rig, truth, detections, meta)
