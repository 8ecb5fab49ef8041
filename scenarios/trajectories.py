"""Analytic drone trajectories sampled at given times.

Every model returns positions and velocities in the world frame (m, m/s, z up) at
the requested times. Velocities are the exact time derivatives of the closed-form
positions, never finite differences. Single-drone models return ``(T, 3)`` arrays,
multi-drone models ``(N, T, 3)``. Random models take an ``np.random.Generator``.

Models
------
- :func:`constant_velocity`, :func:`fly_through` (straight line; entering/leaving the view),
- :func:`coordinated_turn` (constant speed, yaw rate, climb rate),
- :func:`racetrack` (a holding pattern: straight legs joined by half turns),
- :func:`hover_jitter` (anchor plus a few smooth random sinusoids),
- :func:`random_maneuver` (chained constant-acceleration and turn segments, ``|a| <= a_max``),
- :func:`crossing_paths` (straight lines through one point at one time),
- :func:`formation_morph` (minimum-jerk transitions between formation keyframes) and the
  formation shapes :func:`grid_formation`, :func:`ring_formation`, :func:`sphere_formation`,
  :func:`text_formation`, with :func:`assign_slots` to pair drones with target slots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from geometry.errors import InputError

#: A 3-vector or a sequence of times: anything ``np.asarray`` turns into floats.
Vector = Sequence[float] | np.ndarray

ACCEL = "accel"
TURN = "turn"
_Z = np.array([0.0, 0.0, 1.0])


def _times(times_s: np.ndarray) -> np.ndarray:
    t = np.asarray(times_s, dtype=np.float64)
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise InputError(f"times_s must be a 1-D array of finite seconds, got shape {t.shape}")
    return t


def _vec3(value: Vector | np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be 3 finite numbers, got {value!r}")
    return v


# --------------------------------------------------------------------- straight lines
def constant_velocity(
    times_s: np.ndarray, *, position_world: Vector, velocity_mps: Vector, t_ref_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Straight line ``p(t) = p_ref + v (t - t_ref)``.

    Parameters
    ----------
    times_s : (T,) sample times (s).
    position_world : (3,) position at ``t_ref_s`` (m).
    velocity_mps : (3,) constant velocity (m/s).

    Returns
    -------
    positions (T, 3) m, velocities (T, 3) m/s.
    """
    t = _times(times_s)
    p0, v = _vec3(position_world, "position_world"), _vec3(velocity_mps, "velocity_mps")
    return p0 + (t - t_ref_s)[:, None] * v, np.broadcast_to(v, (t.size, 3)).copy()


def fly_through(
    times_s: np.ndarray,
    *,
    entry_world: Vector,
    exit_world: Vector,
    t_entry_s: float,
    t_exit_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Straight line through ``entry_world`` at ``t_entry_s`` and ``exit_world`` at ``t_exit_s``.

    With the two points outside the field of view on either side, the drone enters the
    view, crosses it and leaves; outside ``[t_entry, t_exit]`` it keeps flying straight.
    """
    if not t_exit_s > t_entry_s:
        raise InputError(f"t_exit_s must be after t_entry_s, got {t_entry_s} and {t_exit_s}")
    a, b = _vec3(entry_world, "entry_world"), _vec3(exit_world, "exit_world")
    return constant_velocity(
        times_s, position_world=a, velocity_mps=(b - a) / (t_exit_s - t_entry_s), t_ref_s=t_entry_s
    )


def crossing_paths(
    times_s: np.ndarray,
    *,
    point_world: Vector,
    time_s: float,
    velocities_mps: np.ndarray,
    offsets_world: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """N straight lines that all pass (near) one point at one time.

    Drone ``i`` is at ``point_world + offsets_world[i]`` at ``time_s`` and flies with
    ``velocities_mps[i]``.

    Returns
    -------
    positions (N, T, 3) m, velocities (N, T, 3) m/s.
    """
    t = _times(times_s)
    c = _vec3(point_world, "point_world")
    v = np.asarray(velocities_mps, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"velocities_mps must have shape (N, 3), got {v.shape}")
    off = np.zeros_like(v) if offsets_world is None else np.asarray(offsets_world, dtype=np.float64)
    if off.shape != v.shape:
        raise InputError(f"offsets_world must have shape {v.shape}, got {off.shape}")
    pos = (c + off)[:, None, :] + (t - time_s)[None, :, None] * v[:, None, :]
    return pos, np.broadcast_to(v[:, None, :], pos.shape).copy()


# --------------------------------------------------------------------- segment chains
@dataclass(frozen=True)
class Segment:
    """One piece of a chained trajectory, valid from ``t0_s`` until the next segment.

    ``kind == "accel"``: constant acceleration ``accel_mps2`` (3,) m/s^2.
    ``kind == "turn"``: coordinated turn; the horizontal velocity rotates about +z at
    ``yaw_rate_radps`` (speed kept), the vertical velocity stays constant (climb).
    ``position_world`` (3,) m and ``velocity_mps`` (3,) m/s are the state at ``t0_s``.
    """

    t0_s: float
    kind: str
    position_world: np.ndarray
    velocity_mps: np.ndarray
    accel_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rate_radps: float = 0.0

    def state(self, tau_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (T, 3) and velocities (T, 3) at ``tau_s`` (T,) seconds after ``t0_s``."""
        p0, v0 = self.position_world, self.velocity_mps
        tau = np.asarray(tau_s, dtype=np.float64)[:, None]
        if self.kind == ACCEL:
            a = self.accel_mps2
            return p0 + v0 * tau + 0.5 * a * tau**2, v0 + a * tau  # p = p0 + v0 t + a t^2 / 2
        w, s = self.yaw_rate_radps, math.hypot(v0[0], v0[1])
        psi0 = math.atan2(v0[1], v0[0])
        half = psi0 + 0.5 * w * tau[:, 0]
        # (sin(psi0 + w t) - sin psi0) / w = t cos(psi0 + w t / 2) sinc(w t / 2 pi): stable at w = 0
        chord = s * tau[:, 0] * np.sinc(w * tau[:, 0] / (2.0 * np.pi))
        psi = psi0 + w * tau[:, 0]
        pos = np.column_stack([p0[0] + chord * np.cos(half), p0[1] + chord * np.sin(half), p0[2] + v0[2] * tau[:, 0]])
        vel = np.column_stack([s * np.cos(psi), s * np.sin(psi), np.full(psi.shape, v0[2])])
        return pos, vel

    def acceleration(self, tau_s: np.ndarray) -> np.ndarray:
        """Exact acceleration (T, 3) m/s^2 at ``tau_s`` seconds after ``t0_s``."""
        tau = np.asarray(tau_s, dtype=np.float64)
        if self.kind == ACCEL:
            return np.broadcast_to(self.accel_mps2, (tau.size, 3)).copy()
        _, vel = self.state(tau)
        return self.yaw_rate_radps * np.cross(_Z, vel)  # a = w z x v


def chain_segments(
    position_world: Vector, velocity_mps: Vector, *, t0_s: float, pieces: Sequence[tuple[str, float, object]]
) -> list[Segment]:
    """Chain pieces ``(kind, duration_s, parameter)`` into continuous segments.

    ``parameter`` is the (3,) acceleration for ``"accel"`` and the yaw rate (rad/s) for
    ``"turn"``. Position and velocity are continuous across the joins.
    """
    p, v, t = _vec3(position_world, "position_world"), _vec3(velocity_mps, "velocity_mps"), float(t0_s)
    out: list[Segment] = []
    for kind, duration, param in pieces:
        if kind == ACCEL:
            seg = Segment(t, ACCEL, p, v, accel_mps2=_vec3(param, "accel_mps2"))  # type: ignore[arg-type]
        elif kind == TURN:
            seg = Segment(t, TURN, p, v, yaw_rate_radps=float(param))  # type: ignore[arg-type]
        else:
            raise InputError(f"segment kind must be {ACCEL!r} or {TURN!r}, got {kind!r}")
        out.append(seg)
        end_p, end_v = seg.state(np.array([duration]))
        p, v, t = end_p[0], end_v[0], t + float(duration)
    return out


def _segment_index(t: np.ndarray, segments: Sequence[Segment]) -> np.ndarray:
    if not segments:
        raise InputError("segments must not be empty")
    starts = np.array([s.t0_s for s in segments])
    return np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(segments) - 1)


def evaluate_segments(times_s: np.ndarray, segments: Sequence[Segment]) -> tuple[np.ndarray, np.ndarray]:
    """Positions (T, 3) and velocities (T, 3) of a segment chain; the first and last
    segments extend before and after the chain."""
    t = _times(times_s)
    idx = _segment_index(t, segments)
    pos, vel = np.empty((t.size, 3)), np.empty((t.size, 3))
    for k in np.unique(idx):
        m = idx == k
        pos[m], vel[m] = segments[k].state(t[m] - segments[k].t0_s)
    return pos, vel


def segment_accelerations(times_s: np.ndarray, segments: Sequence[Segment]) -> np.ndarray:
    """Exact accelerations (T, 3) m/s^2 of a segment chain at ``times_s``."""
    t = _times(times_s)
    idx = _segment_index(t, segments)
    acc = np.empty((t.size, 3))
    for k in np.unique(idx):
        m = idx == k
        acc[m] = segments[k].acceleration(t[m] - segments[k].t0_s)
    return acc


def coordinated_turn(
    times_s: np.ndarray,
    *,
    position_world: Vector,
    velocity_mps: Vector,
    yaw_rate_radps: float,
    t_ref_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Constant-speed turn about +z at ``yaw_rate_radps`` (positive = counter-clockwise
    seen from above) with constant climb rate ``velocity_mps[2]``.

    ``position_world`` and ``velocity_mps`` (3,) are the state at ``t_ref_s``. The
    horizontal path is a circle of radius ``|v_h| / |w|``; ``|a| = |v_h| |w|``.
    """
    seg = Segment(
        float(t_ref_s),
        TURN,
        _vec3(position_world, "position_world"),
        _vec3(velocity_mps, "velocity_mps"),
        yaw_rate_radps=float(yaw_rate_radps),
    )
    t = _times(times_s)
    return seg.state(t - t_ref_s)


def racetrack_segments(
    position_world: Vector,
    velocity_mps: Vector,
    *,
    straight_s: float,
    yaw_rate_radps: float,
    t0_s: float,
    t1_s: float,
) -> list[Segment]:
    """Segments of a holding pattern from ``t0_s`` to at least ``t1_s``: straight leg of
    ``straight_s`` seconds, half turn at ``yaw_rate_radps``, straight leg, half turn, ..."""
    if straight_s < 0 or yaw_rate_radps == 0 or not t1_s >= t0_s:
        raise InputError(
            f"racetrack needs straight_s >= 0, yaw_rate_radps != 0, t1_s >= t0_s; "
            f"got {straight_s}, {yaw_rate_radps}, {t0_s}..{t1_s}"
        )
    half_turn_s = math.pi / abs(yaw_rate_radps)
    period = straight_s + half_turn_s
    n = math.ceil((t1_s - t0_s) / period) + 1
    pieces: list[tuple[str, float, object]] = []
    for _ in range(n):
        if straight_s > 0:
            pieces.append((ACCEL, straight_s, np.zeros(3)))
        pieces.append((TURN, half_turn_s, yaw_rate_radps))
    return chain_segments(position_world, velocity_mps, t0_s=t0_s, pieces=pieces)


def racetrack(
    times_s: np.ndarray,
    *,
    position_world: Vector,
    velocity_mps: Vector,
    straight_s: float,
    yaw_rate_radps: float,
    t0_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A racetrack holding pattern (constant-velocity legs and coordinated half turns),
    bounded for any duration: within ``|v| straight_s`` by ``2 |v_h| / |w|`` horizontally.

    Set ``velocity_mps[2] = 0`` for a level pattern (a climb rate keeps climbing)."""
    t = _times(times_s)
    t1 = float(t.max()) if t.size else t0_s
    segs = racetrack_segments(
        position_world,
        velocity_mps,
        straight_s=straight_s,
        yaw_rate_radps=yaw_rate_radps,
        t0_s=t0_s,
        t1_s=max(t1, t0_s),
    )
    return evaluate_segments(t, segs)


# --------------------------------------------------------------------- random manoeuvres
def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _turn_rate(rng, p, v, *, home, homing, dur, w_max) -> float:
    if not homing:
        return float(rng.uniform(-w_max, w_max))
    d = home - p
    err = math.atan2(d[1], d[0]) - math.atan2(v[1], v[0])
    err = (err + math.pi) % (2 * math.pi) - math.pi  # heading error wrapped to [-pi, pi)
    return float(np.clip(err / dur, -w_max, w_max))


def _accel(rng, p, v, *, home, homing, dur, a_max, v_max) -> np.ndarray:
    if homing:
        d = home - p
        target = d / max(np.linalg.norm(d), 1e-12) * v_max * rng.uniform(0.3, 1.0)
    else:
        target = _random_unit(rng) * v_max * rng.uniform(0.0, 1.0) ** (1 / 3)  # uniform in the ball
    a = (target - v) / dur
    norm = np.linalg.norm(a)
    # Scaling a towards zero keeps v + a dur on the segment [v, target], inside the speed ball.
    return a * (a_max / norm) if norm > a_max else a


def random_maneuver_segments(
    *,
    rng: np.random.Generator,
    position_world: Vector,
    velocity_mps: Vector,
    t0_s: float,
    t1_s: float,
    accel_max_mps2: float,
    speed_max_mps: float,
    yaw_rate_max_radps: float = 1.5,
    turn_prob: float = 0.4,
    segment_range_s: tuple[float, float] = (0.5, 2.0),
    home_world: Vector | None = None,
    home_radius_m: float = math.inf,
) -> list[Segment]:
    """Random chain of constant-acceleration and coordinated-turn segments.

    Bounds (exact, by construction): ``|a(t)| <= accel_max_mps2`` everywhere (a turn's
    acceleration is ``|v_h| |w|`` and ``|w|`` is capped at ``accel_max / |v_h|``) and
    ``|v(t)| <= max(speed_max_mps, |v(t0)|)`` (a constant-acceleration segment moves
    the velocity along a chord towards a target inside the speed ball; a turn keeps the
    speed). When ``home_world`` is given and the drone is farther than ``home_radius_m``
    from it at a segment start, the segment steers back towards home.
    """
    if not (accel_max_mps2 > 0 and speed_max_mps > 0 and 0 < segment_range_s[0] <= segment_range_s[1]):
        raise InputError(
            "random_maneuver needs accel_max_mps2 > 0, speed_max_mps > 0 and 0 < segment_range_s[0] <= [1]"
        )
    home = None if home_world is None else _vec3(home_world, "home_world")
    p, v, t = _vec3(position_world, "position_world"), _vec3(velocity_mps, "velocity_mps"), float(t0_s)
    segs: list[Segment] = []
    while t < t1_s or not segs:
        dur = float(rng.uniform(*segment_range_s))
        homing = home is not None and float(np.linalg.norm(p - home)) > home_radius_m
        speed_h = math.hypot(v[0], v[1])
        if speed_h > 0.1 and rng.random() < turn_prob:
            w_max = min(yaw_rate_max_radps, accel_max_mps2 / speed_h)
            w = _turn_rate(rng, p, v, home=home, homing=homing, dur=dur, w_max=w_max)
            seg = Segment(t, TURN, p, v, yaw_rate_radps=w)
        else:
            a = _accel(rng, p, v, home=home, homing=homing, dur=dur, a_max=accel_max_mps2, v_max=speed_max_mps)
            seg = Segment(t, ACCEL, p, v, accel_mps2=a)
        segs.append(seg)
        end_p, end_v = seg.state(np.array([dur]))
        p, v, t = end_p[0], end_v[0], t + dur
    return segs


def random_maneuver(
    times_s: np.ndarray, *, rng: np.random.Generator, **kwargs: object
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (T, 3) of :func:`random_maneuver_segments` over ``times_s``
    (``t0_s``/``t1_s`` default to the first and last time)."""
    t = _times(times_s)
    kwargs.setdefault("t0_s", float(t.min()) if t.size else 0.0)
    kwargs.setdefault("t1_s", float(t.max()) if t.size else 0.0)
    return evaluate_segments(t, random_maneuver_segments(rng=rng, **kwargs))  # type: ignore[arg-type]


# --------------------------------------------------------------------- hover
def sinusoid_jitter(
    times_s: np.ndarray,
    *,
    rng: np.random.Generator,
    n_drones: int,
    amplitude_m: float = 0.2,
    n_terms: int = 3,
    period_range_s: tuple[float, float] = (2.0, 8.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Smooth random offsets: per drone and axis a sum of ``n_terms`` sinusoids whose
    amplitudes add up to ``amplitude_m`` (so ``|offset_axis| <= amplitude_m``).

    Returns
    -------
    offsets (N, T, 3) m, their exact derivatives (N, T, 3) m/s.
    """
    t = _times(times_s)
    if amplitude_m < 0 or n_terms < 1 or not 0 < period_range_s[0] <= period_range_s[1]:
        raise InputError("sinusoid_jitter needs amplitude_m >= 0, n_terms >= 1, 0 < period_range_s[0] <= [1]")
    shape = (n_drones, 3, n_terms)
    amp = amplitude_m * rng.dirichlet(np.ones(n_terms), size=(n_drones, 3))
    omega = 2 * np.pi / rng.uniform(*period_range_s, size=shape)
    phase = rng.uniform(0, 2 * np.pi, size=shape)
    arg = omega[:, None] * t[None, :, None, None] + phase[:, None]  # (N, T, 3, K)
    pos = np.sum(amp[:, None] * np.sin(arg), axis=-1)
    vel = np.sum((amp * omega)[:, None] * np.cos(arg), axis=-1)
    return pos, vel


def hover_jitter(
    times_s: np.ndarray, *, anchor_world: Vector, rng: np.random.Generator, amplitude_m: float = 0.2, **kwargs: object
) -> tuple[np.ndarray, np.ndarray]:
    """Hover at ``anchor_world`` with :func:`sinusoid_jitter` motion; (T, 3) each."""
    off, vel = sinusoid_jitter(times_s, rng=rng, n_drones=1, amplitude_m=amplitude_m, **kwargs)  # type: ignore[arg-type]
    return _vec3(anchor_world, "anchor_world") + off[0], vel[0]


# --------------------------------------------------------------------- formations
def minimum_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk profile ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` on ``tau`` clipped to [0, 1],
    and ``ds/dtau`` (zero velocity and acceleration at both ends; Flash & Hogan 1985)."""
    x = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2), 30 * x**2 * (1 - x) ** 2


def formation_morph(
    times_s: np.ndarray, *, keyframes: np.ndarray, key_times_s: Vector, transition_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Drones holding formation ``k`` and moving to ``k + 1`` by minimum-jerk straight lines.

    Parameters
    ----------
    keyframes : (K, N, 3) slot of each drone in each formation (m, world).
    key_times_s : (K,) increasing times at which the drones are exactly in formation k.
    transition_s : duration of each move; the move to formation ``k + 1`` occupies
        ``[key_times_s[k+1] - transition_s, key_times_s[k+1]]``.

    Returns
    -------
    positions (N, T, 3) m, velocities (N, T, 3) m/s.
    """
    t = _times(times_s)
    keys = np.asarray(keyframes, dtype=np.float64)
    kt = np.asarray(key_times_s, dtype=np.float64)
    if keys.ndim != 3 or keys.shape[2] != 3 or kt.shape != (keys.shape[0],) or keys.shape[0] < 1:
        raise InputError(f"keyframes must be (K, N, 3) with key_times_s (K,), got {keys.shape} and {kt.shape}")
    if keys.shape[0] == 1:
        return np.repeat(keys[0][:, None], t.size, axis=1), np.zeros((keys.shape[1], t.size, 3))
    if transition_s <= 0 or np.any(np.diff(kt) < transition_s):
        raise InputError(f"key times must be at least transition_s={transition_s} apart, got {kt.tolist()}")
    j = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, kt.size - 2)
    s, ds = minimum_jerk((t - (kt[j + 1] - transition_s)) / transition_s)
    a, step = keys[j], keys[j + 1] - keys[j]  # (T, N, 3)
    pos = a + s[:, None, None] * step
    vel = (ds / transition_s)[:, None, None] * step
    return pos.transpose(1, 0, 2), vel.transpose(1, 0, 2)


def min_spacing(points: np.ndarray) -> float:
    """Smallest pairwise distance (m) among (N, 3) points (inf for N < 2); O(N^2) memory in chunks."""
    pts = np.asarray(points, dtype=np.float64)
    best = math.inf
    for i in range(0, pts.shape[0], 512):
        block = pts[i : i + 512]
        d2 = np.sum((block[:, None, :] - pts[None, :, :]) ** 2, axis=-1)
        d2[np.arange(block.shape[0]), np.arange(i, i + block.shape[0])] = np.inf
        best = min(best, float(d2.min()) if d2.size else math.inf)
    return math.sqrt(best)


def _plane_axes(right_world: Vector) -> tuple[np.ndarray, np.ndarray]:
    r = _vec3(right_world, "right_world")
    r = r - r[2] * _Z
    if np.linalg.norm(r) == 0:
        raise InputError("right_world must have a horizontal component")
    return r / np.linalg.norm(r), _Z


def grid_formation(n: int, *, spacing_m: float, centre_world: Vector, right_world: Vector = (1, 0, 0)) -> np.ndarray:
    """(n, 3) slots on a square-ish grid in the vertical plane through ``centre_world``
    spanned by the horizontal ``right_world`` and +z, rows ``spacing_m`` apart."""
    cols = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols)
    r, u = _plane_axes(right_world)
    k = np.arange(n)
    x = (k % cols - (cols - 1) / 2) * spacing_m
    z = ((rows - 1) / 2 - k // cols) * spacing_m
    return _vec3(centre_world, "centre_world") + x[:, None] * r + z[:, None] * u


def ring_formation(n: int, *, spacing_m: float, centre_world: Vector) -> np.ndarray:
    """(n, 3) slots on a vertical cylinder: stacked horizontal rings ``spacing_m`` apart,
    neighbours on a ring ``spacing_m`` apart (chord), height about the diameter."""
    layers = max(1, round(math.sqrt(n / math.pi)))
    per = math.ceil(n / layers)
    radius = spacing_m / (2 * math.sin(math.pi / per)) if per > 1 else 0.0
    k = np.arange(n)
    layer, slot = k // per, k % per
    ang = 2 * np.pi * (slot + 0.5 * (layer % 2)) / per  # stagger alternate rings
    z = ((layers - 1) / 2 - layer) * spacing_m
    return _vec3(centre_world, "centre_world") + np.column_stack([radius * np.cos(ang), radius * np.sin(ang), z])


def sphere_formation(n: int, *, spacing_m: float, centre_world: Vector) -> np.ndarray:
    """(n, 3) slots on a sphere (Fibonacci lattice) scaled so the closest pair is exactly
    ``spacing_m`` apart."""
    c = _vec3(centre_world, "centre_world")
    if n < 2:
        return np.tile(c, (n, 1))
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    ang = np.pi * (1 + math.sqrt(5)) * k  # golden angle steps
    rho = np.sqrt(1 - z**2)
    unit = np.column_stack([rho * np.cos(ang), rho * np.sin(ang), z])
    return c + unit * (spacing_m / min_spacing(unit))


# 5 x 7 glyphs, '#' lit; a deliberately small alphabet (extend as needed).
_FONT = {
    "3": ["####.", "....#", "....#", ".###.", "....#", "....#", "####."],
    "D": ["####.", "#...#", "#...#", "#...#", "#...#", "#...#", "####."],
    "S": [".####", "#....", "#....", ".###.", "....#", "....#", "####."],
    "W": ["#...#", "#...#", "#...#", "#.#.#", "#.#.#", "##.##", "#...#"],
    "A": [".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"],
    "R": ["####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#"],
    "M": ["#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#"],
    "H": ["#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"],
    "I": ["#####", "..#..", "..#..", "..#..", "..#..", "..#..", "#####"],
}


def _lit_pixels(text: str) -> np.ndarray:
    """(P, 2) lit (column, row) cells of ``text`` in the 5 x 7 font, one blank column between glyphs."""
    cells = []
    for g, ch in enumerate(text.upper()):
        if ch not in _FONT:
            raise InputError(f"text_formation: no glyph for {ch!r}; available: {''.join(sorted(_FONT))}")
        cells += [(6 * g + c, r) for r, line in enumerate(_FONT[ch]) for c, cell in enumerate(line) if cell == "#"]
    return np.array(cells, dtype=np.float64)


def text_formation(
    n: int,
    *,
    spacing_m: float,
    centre_world: Vector,
    text: str = "3D",
    layers: int = 2,
    right_world: Vector = (1, 0, 0),
) -> np.ndarray:
    """(n, 3) slots spelling ``text`` in a vertical plane, in ``layers`` parallel planes
    ``spacing_m`` apart in depth (alternate layers shifted half a step so they do not
    hide each other); every pair at least ``spacing_m`` apart."""
    lit = _lit_pixels(text)
    sub = max(1, math.ceil(math.sqrt(n / (layers * lit.shape[0]))))  # sub-slots per glyph cell side
    grid = (np.arange(sub) + 0.5) / sub
    fine = (lit[:, None, None, :] + np.stack(np.meshgrid(grid, grid, indexing="ij"), -1)[None]).reshape(-1, 2)
    cell_m = spacing_m * sub
    xs = (fine[:, 0] - (lit[:, 0].max() + 1) / 2) * cell_m
    zs = ((lit[:, 1].max() + 1) / 2 - fine[:, 1]) * cell_m
    r, u = _plane_axes(right_world)
    depth = np.cross(u, r)  # away from a viewer facing the plane
    plane = np.concatenate([np.column_stack([xs, zs]) + 0.5 * spacing_m * (layer % 2) for layer in range(layers)])
    layer_idx = np.repeat(np.arange(layers), xs.size)
    pick = np.floor(np.linspace(0, plane.shape[0], n, endpoint=False)).astype(int)
    pts = plane[pick, :1] * r + plane[pick, 1:] * u + (layer_idx[pick] * spacing_m)[:, None] * depth
    return _vec3(centre_world, "centre_world") + pts - 0.5 * (layers - 1) * spacing_m * depth


def assign_slots(current_world: np.ndarray, slots_world: np.ndarray, *, swap_rounds: int | None = None) -> np.ndarray:
    """Assign N drones to N slots, keeping the longest move short.

    Greedy nearest matching (repeatedly pair the closest free drone and slot, done in
    rounds of mutual nearest pairs, which gives the same matching), then pairwise swaps
    that shorten the currently longest move (a bottleneck 2-exchange), at most
    ``swap_rounds`` (default N) times. Greedy alone leaves a few very long moves at the
    end; the swaps remove most of them. Not optimal (no Hungarian: scenarios depends on
    numpy only), but the result is always a permutation.

    Returns
    -------
    slot_of_drone : (N,) int64 permutation; drone ``i`` goes to ``slots_world[slot_of_drone[i]]``.
    """
    a, b = np.asarray(current_world, dtype=np.float64), np.asarray(slots_world, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise InputError(f"current_world and slots_world must both be (N, 3), got {a.shape} and {b.shape}")
    d2 = np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None, :] - 2 * a @ b.T
    out = np.full(a.shape[0], -1, dtype=np.int64)
    src, dst = np.arange(a.shape[0]), np.arange(a.shape[0])
    while src.size:
        sub = d2[np.ix_(src, dst)]
        best_dst = np.argmin(sub, axis=1)
        best_src = np.argmin(sub, axis=0)
        mutual = best_src[best_dst] == np.arange(src.size)
        out[src[mutual]] = dst[best_dst[mutual]]
        keep_dst = np.ones(dst.size, dtype=bool)
        keep_dst[best_dst[mutual]] = False
        src, dst = src[~mutual], dst[keep_dst]
    return _bottleneck_swaps(d2, out, a.shape[0] if swap_rounds is None else swap_rounds)


def _bottleneck_swaps(d2: np.ndarray, slot: np.ndarray, rounds: int) -> np.ndarray:
    """Swap the slots of the drone with the longest move and the partner that most
    shortens the longer of their two moves, while that helps."""
    slot = slot.copy()
    idx = np.arange(slot.size)
    for _ in range(rounds):
        cost = d2[idx, slot]
        i = int(np.argmax(cost))
        # After swapping i and j: i -> slot[j], j -> slot[i]; both must beat cost[i].
        worst = np.maximum(d2[i, slot], d2[:, slot[i]])
        j = int(np.argmin(worst))
        if worst[j] >= cost[i]:
            break
        slot[i], slot[j] = slot[j], slot[i]
    return slot
