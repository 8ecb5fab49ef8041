"""Camera clock offsets (and optionally rates) from a flight's own detections.

Each camera ``c`` stamps its exposures on its own clock; on the rig's common clock an
exposure recorded at ``t_c`` happened at ``T = t_c + o_c`` (``o_c`` is rig.json's
``time_offset_s``). For a camera pair ``(a, b)`` and a trial ``D = o_b - o_a``, each
detection of ``a`` at ``t_a`` is compared with camera ``b``'s image position of the same
drone at ``b``'s clock time ``t_a - D``, interpolated along a ``b`` tracklet
(:mod:`~swarmtrack.calibration.tracklets`): the signed distance of that position from the
epipolar line of the ``a`` detection. The right ``D`` makes these distances small (pixel
noise only); a wrong one adds the drone's image motion across the epipolar lines.

1. **Coarse**: per pair, the truncated mean squared distance (each ``a`` detection takes its
   best ``b`` tracklet; unmatched ones count as truncated) on a grid of ``D`` over
   ``+-max_offset_s`` (a thinned set of ``a`` detections).
2. **Fine**: Gauss-Newton with Cauchy weights (iteratively reweighted least squares) from
   the best grid point, on every ``a`` detection; the derivative of a distance with respect
   to ``D`` is the interpolated image velocity across the epipolar line. The pair's standard
   error follows from the weighted residual scale and the summed squared derivatives.
3. **Combine**: weighted least squares over the pairs for every camera's offset, the
   reference camera at 0; a pair that disagrees with the others by more than 5 standard
   errors (and 5 ms) is dropped and the solve repeated.

With ``estimate_rate`` each pair fits ``D(t) = D + rho (t - t_mid)`` and each camera gets a
rate ``r_c`` (``T = t_c + o_c + r_c (t_c - t_mid)``); ``o_c`` is then the offset at the
middle of the flight, the best single offset for the tracker, which applies offsets only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from geometry.epipolar import fundamental_matrix
from geometry.errors import InputError
from geometry.rig import Rig
from swarmtrack.calibration.tracklets import CameraSeries, link_tracklets, smooth_tracklets


@dataclass(frozen=True)
class SyncConfig:
    """Settings of :func:`estimate_clock_offsets` (units in the names)."""

    max_offset_s: float = 1.0
    coarse_step_s: float = 0.02
    coarse_points: int = 4000
    truncate_px: float = 20.0
    segment_gap_s: float = 0.13
    smooth_s: float = 0.25
    estimate_rate: bool = False
    min_matches: int = 100

    def __post_init__(self) -> None:
        for name in ("max_offset_s", "coarse_step_s", "truncate_px", "segment_gap_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"{name}: must be a positive number, got {value!r}")


@dataclass(frozen=True)
class PairEstimate:
    """``offset_s`` = ``o_b - o_a`` (s), its standard error, inlier matches, rms residual (px)."""

    a: int
    b: int
    offset_s: float
    std_s: float
    rate: float
    rate_std: float
    matches: int
    rms_px: float
    used: bool = True


@dataclass(frozen=True)
class SyncResult:
    """Per rig camera its offset (s, the reference 0), standard error, rate (s/s), and the pairs."""

    offsets_s: tuple[float, ...]
    std_s: tuple[float, ...]
    rates: tuple[float, ...]
    reference: int
    pairs: tuple[PairEstimate, ...]
    mid_time_s: float


# ----------------------------------------------------------------------- pair cost
def _segments(series: CameraSeries, q: np.ndarray, gap_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For query times ``q`` (N,) the candidate tracklet segments covering each: indices
    (N, K) of segment starts (-1 none), interpolated pixels (N, K, 2), velocities (N, K, 2)."""
    t, nxt = series.time_s, series.next_index
    lo = np.searchsorted(t, q - gap_s, side="left")
    hi = np.searchsorted(t, q, side="right")
    width = int(np.max(hi - lo)) if q.size else 0
    K = max(width, 1)
    idx = lo[:, None] + np.arange(K)[None, :]
    ok = idx < hi[:, None]
    idx = np.where(ok, idx, 0)
    if t.size == 0:
        return np.full((q.size, K), -1), np.zeros((q.size, K, 2)), np.zeros((q.size, K, 2))
    n = nxt[idx]
    ok &= n >= 0
    n = np.where(ok, n, idx)
    t0, t1 = t[idx], t[n]
    ok &= (t1 >= q[:, None]) & (t1 - t0 <= gap_s) & (t1 > t0)
    dt = np.where(ok, t1 - t0, 1.0)
    vel = (series.ideal_px[n] - series.ideal_px[idx]) / dt[..., None]
    pos = series.ideal_px[idx] + (q[:, None] - t0)[..., None] * vel
    return np.where(ok, idx, -1), pos, vel


def _distances(
    lines: np.ndarray, series: CameraSeries, t_a: np.ndarray, D: float, rho: float, t_mid: float, gap_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance (px) of each ``a`` detection's best ``b`` match from its epipolar
    line, the derivative with respect to ``D`` (px/s), and whether it has a match."""
    q = t_a - (D + rho * (t_a - t_mid))
    seg, pos, vel = _segments(series, q, gap_s)
    # lines are normalised: l = (n_x, n_y, c) with |n| = 1, distance = n . u + c
    d = np.einsum("nj,nkj->nk", lines[:, :2], pos) + lines[:, 2:3]
    g = -np.einsum("nj,nkj->nk", lines[:, :2], vel)  # d(dist)/dD: q moves by -dD
    has = seg >= 0
    absd = np.where(has, np.abs(d), np.inf)
    best = np.argmin(absd, axis=1)
    rows = np.arange(q.size)
    matched = np.isfinite(absd[rows, best])
    return d[rows, best], g[rows, best], matched


@dataclass(frozen=True)
class _Pair:
    a: int
    b: int
    t_a: np.ndarray  # (N,) a's exposure times (a's clock)
    lines: np.ndarray  # (N, 3) normalised epipolar lines in b of a's detections
    series_b: CameraSeries


def _pair(a: int, b: int, rig: Rig, times: Sequence[np.ndarray], ideal: Sequence[np.ndarray], series) -> _Pair:
    F = fundamental_matrix(rig.cameras[a], rig.cameras[b])
    x = ideal[a]
    lines = x @ F[:, :2].T + F[:, 2]
    lines /= np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-300)[:, None]
    return _Pair(a, b, times[a], lines, series[b])


def _grid_cost(p: _Pair, grid: np.ndarray, points: int, cfg: SyncConfig) -> np.ndarray:
    """Truncated mean squared distance (px^2) at each trial ``D`` of ``grid``, on about
    ``points`` evenly thinned ``a`` detections."""
    step = max(1, p.t_a.size // points)
    t_a, lines = p.t_a[::step], p.lines[::step]
    tau2 = cfg.truncate_px**2
    costs = np.empty(grid.size)
    for k, D in enumerate(grid):
        d, _, matched = _distances(lines, p.series_b, t_a, float(D), 0.0, 0.0, cfg.segment_gap_s)
        costs[k] = np.mean(np.where(matched, np.minimum(d * d, tau2), tau2))
    return costs


def _coarse(p: _Pair, cfg: SyncConfig) -> float:
    """The grid minimum: every ``coarse_step_s`` over the search range on a thinned set, then
    every ``coarse_step_s / 10`` within two coarse steps of the best, on more detections.
    The truncated cost's basin is ``truncate_px`` over the image speed across the epipolar
    lines wide (~0.1-0.3 s), so the coarse step cannot step over it."""
    grid = np.arange(-cfg.max_offset_s, cfg.max_offset_s + 0.5 * cfg.coarse_step_s, cfg.coarse_step_s)
    best = float(grid[int(np.argmin(_grid_cost(p, grid, cfg.coarse_points // 3, cfg)))])
    fine = best + np.arange(-2 * cfg.coarse_step_s, 2.05 * cfg.coarse_step_s, cfg.coarse_step_s / 10)
    return float(fine[int(np.argmin(_grid_cost(p, fine, cfg.coarse_points, cfg)))])


def _refine(p: _Pair, D0: float, t_mid: float, cfg: SyncConfig) -> PairEstimate:
    """Gauss-Newton with Cauchy weights on ``D`` (and ``rho``); see the module docstring."""
    D, rho = D0, 0.0
    scale = cfg.truncate_px / 3.0
    for _ in range(30):
        d, g, matched = _distances(p.lines, p.series_b, p.t_a, D, rho, t_mid, cfg.segment_gap_s)
        near = matched & (np.abs(d) < cfg.truncate_px)
        if np.count_nonzero(near) < cfg.min_matches:
            return PairEstimate(p.a, p.b, D, np.inf, 0.0, np.inf, int(np.count_nonzero(near)), np.nan)
        # robust scale from the median absolute residual (1.4826 MAD), Cauchy constant 2.385
        sigma = max(1.4826 * float(np.median(np.abs(d[near]))), 0.05)
        scale = 2.385 * sigma
        w = np.where(near, 1.0 / (1.0 + (d / scale) ** 2), 0.0)
        J = g[:, None] if not cfg.estimate_rate else np.column_stack([g, g * (p.t_a - t_mid)])
        H = (J * w[:, None]).T @ J
        b = (J * w[:, None]).T @ d
        try:
            step = -np.linalg.solve(H, b)
        except np.linalg.LinAlgError:
            return PairEstimate(p.a, p.b, D, np.inf, rho, np.inf, int(np.count_nonzero(near)), sigma)
        step[0] = float(np.clip(step[0], -0.02, 0.02))  # stay in the basin the grid found
        D += float(step[0])
        if cfg.estimate_rate:
            rho += float(step[1])
        if abs(step[0]) < 1e-7:
            break
    # covariance ~ sigma_w^2 H^-1 with the weighted residual variance
    sigma_w2 = float(np.sum(w * d * d) / max(np.sum(w), 1.0))
    cov = np.linalg.inv(H) * sigma_w2 if np.all(np.isfinite(H)) and np.linalg.det(H) > 0 else np.full((2, 2), np.inf)
    rate_std = float(np.sqrt(cov[1, 1])) if cfg.estimate_rate else 0.0
    rms = float(np.sqrt(np.mean(d[near] ** 2)))
    return PairEstimate(p.a, p.b, D, float(np.sqrt(cov[0, 0])), rho, rate_std, int(np.count_nonzero(near)), rms)


# ----------------------------------------------------------------------- combining
def _solve(pairs: Sequence[PairEstimate], n: int, ref: int, rate: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least squares of ``o_b - o_a = D_ab`` with ``o_ref = 0`` (and the same for rates)."""
    free = [c for c in range(n) if c != ref]
    col = {c: i for i, c in enumerate(free)}
    A = np.zeros((len(pairs), len(free)))
    for k, p in enumerate(pairs):
        if p.b in col:
            A[k, col[p.b]] += 1.0
        if p.a in col:
            A[k, col[p.a]] -= 1.0
    out = []
    stds = np.zeros(n)
    for field, std_field in (("offset_s", "std_s"), ("rate", "rate_std")):
        if field == "rate" and not rate:
            out.append(np.zeros(n))
            continue
        y = np.array([getattr(p, field) for p in pairs])
        w = 1.0 / np.array([getattr(p, std_field) for p in pairs]) ** 2
        H = (A * w[:, None]).T @ A
        x = np.linalg.solve(H, (A * w[:, None]).T @ y)
        full = np.zeros(n)
        full[free] = x
        out.append(full)
        if field == "offset_s":
            stds[free] = np.sqrt(np.diag(np.linalg.inv(H)))
    return out[0], stds, out[1]


def _connected(pairs: Sequence[PairEstimate], n: int, ref: int) -> set[int]:
    seen, todo = {ref}, [ref]
    while todo:
        c = todo.pop()
        for p in pairs:
            for u, v in ((p.a, p.b), (p.b, p.a)):
                if u == c and v not in seen:
                    seen.add(v)
                    todo.append(v)
    return seen


def estimate_clock_offsets(
    rig: Rig,
    times_s: Sequence[np.ndarray],
    pixels_raw: Sequence[np.ndarray],
    *,
    reference: int = 0,
    config: SyncConfig | None = None,
) -> SyncResult:
    """Each camera's clock offset on the reference camera's clock (see the module docstring).

    Parameters
    ----------
    rig : the calibrated cameras (their poses and lenses; offsets in it are not used).
    times_s : per camera (N_c,) exposure times of its detections on its own clock (s).
    pixels_raw : per camera (N_c, 2) raw pixel positions of the detections.
    reference : index of the camera whose clock is the common clock (offset 0).

    Raises
    ------
    InputError
        A camera that no pair links to the reference (too few consistent detections).
    """
    cfg = config or SyncConfig()
    n = len(rig)
    ideal = [rig.cameras[c].undistort(np.asarray(pixels_raw[c], dtype=np.float64).reshape(-1, 2)) for c in range(n)]
    times = [np.asarray(t, dtype=np.float64) for t in times_s]
    series = [
        smooth_tracklets(link_tracklets(times[c], ideal[c], max_gap_s=cfg.segment_gap_s), half_window_s=cfg.smooth_s)
        for c in range(n)
    ]
    # a's side: the smoothed detections of kept tracklets (clutter and stray points left out)
    kept = [series[c].label >= 0 for c in range(n)]
    times = [series[c].time_s[kept[c]] for c in range(n)]
    ideal = [series[c].ideal_px[kept[c]] for c in range(n)]
    all_t = np.concatenate([t for t in times if t.size]) if any(t.size for t in times) else np.zeros(1)
    t_mid = 0.5 * float(np.min(all_t) + np.max(all_t))
    estimates = []
    for a in range(n):
        for b in range(a + 1, n):
            if times[a].size == 0 or times[b].size == 0:
                continue
            p = _pair(a, b, rig, times, ideal, series)
            est = _refine(p, _coarse(p, cfg), t_mid, cfg)
            estimates.append(est)
    return _combine(estimates, n, reference, cfg, rig, t_mid)


def _combine(estimates: list[PairEstimate], n: int, ref: int, cfg: SyncConfig, rig: Rig, t_mid: float) -> SyncResult:
    good = [p for p in estimates if np.isfinite(p.std_s) and p.std_s > 0 and p.matches >= cfg.min_matches]
    while True:
        linked = _connected(good, n, ref)
        missing = [rig.names[c] for c in range(n) if c not in linked]
        if missing:
            raise InputError(
                f"camera {missing[0]!r}: too few detections consistent with the other cameras to measure its clock"
            )
        offsets, stds, rates = _solve(good, n, ref, cfg.estimate_rate)
        resid = [abs(offsets[p.b] - offsets[p.a] - p.offset_s) for p in good]
        worst = int(np.argmax([r / p.std_s for r, p in zip(resid, good)]))
        p = good[worst]
        redundant = len(good) > n - 1
        if not (redundant and resid[worst] > max(5 * p.std_s, 0.005)):
            break
        trial = good[:worst] + good[worst + 1 :]
        if len(_connected(trial, n, ref)) < n:
            break
        good = trial
    used = {(p.a, p.b) for p in good}
    pairs = tuple(PairEstimate(**{**vars(p), "used": (p.a, p.b) in used}) for p in estimates)
    return SyncResult(tuple(offsets.tolist()), tuple(stds.tolist()), tuple(rates.tolist()), ref, pairs, t_mid)
