"""Held-out benchmark (issue 13): the tracker at default settings on randomly drawn flights,
against an oracle bound, plus the consumer-camera network.

Run:

    python benchmarks/bench_random.py                 # dev seeds 0-49, held-out 1000-1049, consumer network
    python benchmarks/bench_random.py --quick         # 10 + 10 seeds (0-9, 1000-1009), network seeds 0, 100
    python benchmarks/bench_random.py --heldout --json out.json --verbose
    python benchmarks/bench_random.py --seeds 3-7     # just these seeds of the random scenario

The rule of the project: a figure counts only at default settings. Every tracker run here is
``MultiDroneTracker(rig, TrackerConfig())``; nothing is taken from the scenario (not its pixel
noise, not its motion), because on a real flight nobody tells the tracker either.

``random`` draws the rig, noise, motion and timing from the seed: seeds 0-49 are the
development set (look at them while tuning), 1000-1049 the held-out set (look at them only to
report). Scoring (``Scoring``; ``--min-views``, ``--match-m``, ``--match-frac``): a track
matches a drone within 1 m (evaluate's default), and truth rows seen by fewer than 2 cameras
within 50 ms (``visible_views``, the scenario's own count) are "don't care": a drone seen by
one camera since it appeared cannot be placed in 3-D by anyone. MOTA with every visible row
counted (evaluate's defaults) is printed below, for the tracker and the oracle. For flights
far beyond what the rig triangulates to 1 m, ``--match-frac F`` widens the radius to
``max(--match-m, F x the far end of the seed's range band)``. Each seed's figures:

- MOTA, IDF1 (``scenarios.metrics.evaluate`` with that radius; origin the rig centre);
- ID switches per drone-minute (switches / (ground-truth rows x frame interval / 60 s));
- position RMSE (m) over the matches;
- NEES of confirmed tracks: the median over matched confirmed rows of the 3-D position NEES
  (a consistent filter: median 2.37, the median of chi-square with 3 dof; mean 3); the
  mean over the same rows is printed below it;
- the same for the oracle (``benchmarks/oracle.py``: the same CV image-space filter fed the
  true association and the true pixel noise), and the ratio RMSE / oracle RMSE per seed.

Over a set: the median and the worst decile (the 10th percentile of MOTA and IDF1, the 90th
of the others, over seeds), next to the targets: held-out median MOTA >= 0.97 with worst
decile >= 0.90, median RMSE / oracle RMSE <= 1.5, median NEES (row medians) in 2-4.5.

``consumer-network`` (4 unsynchronised consumer cameras, one drone, 4 min; seeds 0-2 dev,
100-102 held-out), scored at evaluate's defaults (1 m): the fraction of truth rows with a
track within 1 m (any track of the frame) among the rows whose drone some camera sees
(also printed: among rows seen by >= 2 cameras, and among all rows), the number of distinct
track IDs matched to each drone, and the median 3-D error of the matches at 60-90 m, range
from the *nearest camera* (the cameras stand around a field; a rig centre would lie in the
middle of it). Targets: >= 95 % within 1 m, one ID per drone, median <= 0.15 m. The oracle's
figures are printed beside. Then the "overlay" case: four drones at once, MOTA and IDF1 (at
1 m). By default (``--overlay copies``, the case issue 13 scores on a real flight) the one
drone's flight is overlaid on itself at four time offsets (0, 1/8, 2/8, 3/8 of the flight),
so four drones fly one path seconds apart: copy k at frame f is the drone at frame
f + k F/8, its detections moved to frame f with their exposure times shifted alike, for the
frames that exist (copy k is absent from the last k F/8 frames); clutter of copy 0 only.
``--overlay auto`` builds the scenario with ``n_drones=4`` (four flights drawn from the seed)
when it takes that, and falls back to the copies otherwise. The overlay flight lasts ``--overlay-duration`` (60 s) to keep a full run short.

Seeds run in parallel over ``--jobs`` processes (default 2), the 4-minute flights first. A
full run took 8.8 min of wall time on this project's two cores (1054 s of work, two thirds
of it the tracker's), ``--quick`` about 3.5 min. Until ``random`` / ``consumer-network`` exist
the script says so and runs ``--scenario`` (default ``maneuver``) and skips the network.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import subprocess
import sys
import time
import traceback
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # tiny matrices; one BLAS thread per worker
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.figures_provenance import provenance  # noqa: E402
from benchmarks.oracle import scenario_frame_times, scenario_oracle  # noqa: E402
from geometry.errors import InputError  # noqa: E402
from scenarios.catalog import SCENARIOS, build_scenario  # noqa: E402
from scenarios.metrics import evaluate  # noqa: E402
from scenarios.tables import DetectionTable, TruthTable  # noqa: E402
from swarmtrack.pipeline import collect_tracks, scenario_frames  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.multi_tracker import MultiDroneTracker  # noqa: E402

RANDOM = "random"
CONSUMER = "consumer-network"
DEV_SEEDS = list(range(0, 50))
HELDOUT_SEEDS = list(range(1000, 1050))
QUICK_DEV, QUICK_HELDOUT = DEV_SEEDS[:10], HELDOUT_SEEDS[:10]
CN_DEV, CN_HELDOUT = [0, 1, 2], [100, 101, 102]
QUICK_CN_DEV, QUICK_CN_HELDOUT = CN_DEV[:1], CN_HELDOUT[:1]
CN_BAND_M = (60.0, 90.0)
OVERLAY_COPIES = 4
OVERLAY_DURATION_S = 60.0  # the overlay flight is cut to 1 min: four drones for 4 min would add minutes to a run

# (key, label, "low" = 10th percentile is the worst decile, "high" = 90th)
RANDOM_FIGURES = [
    ("mota", "MOTA", "low"),
    ("idf1", "IDF1", "low"),
    ("idsw_per_drone_min", "ID switches per drone-minute", "high"),
    ("rmse_m", "position RMSE, m", "high"),
    ("nees_mean", "NEES confirmed, mean over rows (ANEES)", "high"),
    ("nees_median", "NEES confirmed, median over rows (consistent: 2.37)", "high"),
    ("rmse_ratio", "RMSE / oracle RMSE", "high"),
]


# --------------------------------------------------------------------------- one run


def frames_of(s) -> list:
    return list(scenario_frames(s))


def track_default(s) -> tuple[dict[str, np.ndarray], float]:
    """The tracker at default settings over the scenario; (tracks columns, tracker seconds)."""
    frames = frames_of(s)
    tracker = MultiDroneTracker(s.rig, TrackerConfig())  # default settings: nothing from the scenario
    t0 = time.perf_counter()
    results = [tracker.step(f) for f in frames]
    return collect_tracks(results), time.perf_counter() - t0


def rig_centre(rig) -> np.ndarray:
    return np.mean([c.center_world for c in rig.cameras], axis=0)


def frame_interval_s(s) -> float:
    t = scenario_frame_times(s)
    return float((t[-1] - t[0]) / (t.size - 1)) if t.size > 1 else 1.0 / float(s.meta["params"]["fps"])


def nees_figures(ev) -> tuple[float, float]:
    """(median, mean) position NEES over the matched confirmed rows (NaN when none)."""
    n = ev.pairs.nees[(ev.pairs.status == "confirmed") & np.isfinite(ev.pairs.nees)]
    return (float(np.median(n)), float(np.mean(n))) if n.size else (math.nan, math.nan)


def scenario_summary(s) -> dict[str, Any]:
    """A few of the drawn settings, for the per-seed rows."""
    p = s.meta.get("params", {})
    cams = s.rig.cameras
    fps = [c.fps for c in cams]
    sig = p.get("pixel_sigma_px")
    out = {
        "n_cameras": len(cams),
        "n_drones": int(np.unique(s.truth.drone_id).size),
        "duration_s": p.get("duration_s"),
        "camera_fps": fps,
    }
    if isinstance(sig, (int, float)):
        out["pixel_sigma_px"] = float(sig)
    for key in ("pixel_sigma_px_by_camera", "motion", "timing"):
        if key in s.meta:
            out[key] = _jsonable(s.meta[key])
    return out


@dataclass(frozen=True)
class Scoring:
    """How the ``random`` runs are scored (see the module docstring): truth rows seen by fewer
    than ``min_views`` cameras are "don't care"; a track matches a drone within ``match_m``,
    or ``max(match_m, match_frac x the far end of the range band)`` with ``match_frac``."""

    min_views: int = 2
    match_m: float = 1.0
    match_frac: float | None = None

    def radius_m(self, s) -> float:
        if not self.match_frac:
            return float(self.match_m)
        band = s.meta.get("params", {}).get("range_m")
        far = (
            float(band[1])
            if band is not None
            else float(np.max(np.linalg.norm(s.truth.position - rig_centre(s.rig), axis=1), initial=0.0))
        )
        return max(float(self.match_m), self.match_frac * far)


def run_random_seed(name: str, seed: int, scoring: Scoring) -> dict[str, Any]:
    """Tracker (default settings) and oracle on one seed; the per-seed figures."""
    t_start = time.perf_counter()
    s = build_scenario(name, seed=seed)
    centre = rig_centre(s.rig)
    radius = scoring.radius_m(s)
    tracks, tracker_secs = track_default(s)
    ev = evaluate(s.truth, tracks, origin_world=centre, match_dist_m=radius, min_views=scoring.min_views)
    strict = evaluate(s.truth, tracks, origin_world=centre)  # evaluate's defaults: 1 m, every visible row
    t0 = time.perf_counter()
    oracle = scenario_oracle(s)
    oracle_secs = time.perf_counter() - t0
    ev_o = evaluate(s.truth, oracle, origin_world=centre, match_dist_m=radius, min_views=scoring.min_views)
    strict_o = evaluate(s.truth, oracle, origin_world=centre)
    drone_min = ev.num_gt * frame_interval_s(s) / 60.0
    nees_med, nees_mean = nees_figures(ev)
    o_med, o_mean = nees_figures(ev_o)
    return {
        "seed": seed,
        "scenario": name,
        **scenario_summary(s),
        "match_m": radius,
        "min_views": scoring.min_views,
        "mota": ev.mota,
        "idf1": ev.idf1,
        "idsw": ev.num_switches,
        "drone_minutes": drone_min,
        "idsw_per_drone_min": ev.num_switches / drone_min if drone_min > 0 else math.nan,
        "rmse_m": ev.position_rmse_m,
        "nees_median": nees_med,
        "nees_mean": nees_mean,
        "fp": ev.num_false_positives,
        "fn": ev.num_misses,
        "gt": ev.num_gt,
        "track_ids": ev.num_track_ids,
        "oracle_mota": ev_o.mota,
        "oracle_idf1": ev_o.idf1,
        "oracle_rmse_m": ev_o.position_rmse_m,
        "oracle_nees_median": o_med,
        "oracle_nees_mean": o_mean,
        "rmse_ratio": ev.position_rmse_m / ev_o.position_rmse_m if ev_o.position_rmse_m > 0 else math.nan,
        "mota_1m": strict.mota,
        "idf1_1m": strict.idf1,
        "oracle_mota_1m": strict_o.mota,
        "tracker_secs": tracker_secs,
        "oracle_secs": oracle_secs,
        "total_secs": time.perf_counter() - t_start,
    }


def nearest_camera_range(rig, points: np.ndarray) -> np.ndarray:
    """(K,) distance (m) from each point to the nearest camera centre."""
    centres = np.stack([c.center_world for c in rig.cameras])
    return np.min(np.linalg.norm(points[:, None, :] - centres[None], axis=2), axis=1)


def within_1m(truth, tracks, radius_m: float = 1.0) -> np.ndarray:
    """(T,) bool: truth rows with some track row of the same frame within ``radius_m``."""
    tf, tp = np.asarray(truth.frame), np.asarray(truth.position)
    hf, hp = np.asarray(tracks["frame"]), np.asarray(tracks["position"])
    order = np.argsort(hf, kind="stable")
    hf, hp = hf[order], hp[order]
    lo, hi = np.searchsorted(hf, tf, "left"), np.searchsorted(hf, tf, "right")
    hit = np.zeros(tf.size, dtype=bool)
    for k in np.flatnonzero(hi > lo):
        hit[k] = np.min(np.linalg.norm(hp[lo[k] : hi[k]] - tp[k], axis=1)) <= radius_m
    return hit


def network_figures(s, tracks) -> dict[str, Any]:
    """The consumer-network figures of one run (evaluate's defaults: match within 1 m)."""
    ev = evaluate(s.truth, tracks, origin_world=rig_centre(s.rig))
    p = ev.pairs
    ids = {int(d): int(np.unique(p.track_id[p.truth_id == d]).size) for d in np.unique(s.truth.drone_id)}
    r = nearest_camera_range(s.rig, p.truth_position_m)
    band = (r >= CN_BAND_M[0]) & (r <= CN_BAND_M[1])
    hit = within_1m(s.truth, tracks)
    views = np.asarray(s.truth.visible_views)
    share = {
        f"within_1m_views{k}": float(hit[views >= k].mean()) if np.any(views >= k) else math.nan for k in (0, 1, 2)
    }
    return {
        "within_1m": share["within_1m_views1"],
        **share,
        "ids_per_drone": ids,
        "max_ids_per_drone": max(ids.values()),
        "n_track_ids": ev.num_track_ids,
        "median_err_band_m": float(np.median(p.distance_m[band])) if band.any() else math.nan,
        "n_band": int(band.sum()),
        "rmse_m": ev.position_rmse_m,
        "mota": ev.mota,
        "idf1": ev.idf1,
        "idsw": ev.num_switches,
    }


def run_network_seed(name: str, seed: int) -> dict[str, Any]:
    t_start = time.perf_counter()
    s = build_scenario(name, seed=seed)
    tracks, tracker_secs = track_default(s)
    oracle = scenario_oracle(s)
    out = {
        "seed": seed,
        "scenario": name,
        **scenario_summary(s),
        **network_figures(s, tracks),
        "oracle": network_figures(s, oracle),
        "tracker_secs": tracker_secs,
    }
    out["total_secs"] = time.perf_counter() - t_start
    return out


def run_overlay_seed(name: str, seed: int, option: tuple[str, float | None]) -> dict[str, Any]:
    t_start = time.perf_counter()
    s, how = overlay_scenario(name, seed, *option)
    tracks, tracker_secs = track_default(s)
    ev = evaluate(s.truth, tracks, origin_world=rig_centre(s.rig))  # evaluate's defaults: within 1 m
    return {
        "seed": seed,
        "scenario": name,
        "overlay": how,
        "n_drones": int(np.unique(s.truth.drone_id).size),
        "mota": ev.mota,
        "idf1": ev.idf1,
        "idsw": ev.num_switches,
        "rmse_m": ev.position_rmse_m,
        "track_ids": ev.num_track_ids,
        "tracker_secs": tracker_secs,
        "total_secs": time.perf_counter() - t_start,
    }


# --------------------------------------------------------------------------- the overlay


def overlay_scenario(name: str, seed: int, mode: str, duration_s: float | None = None):
    """Four drones at once (see the module docstring); returns (scenario, how it was made)."""
    length = {} if duration_s is None else {"duration_s": duration_s}
    span = "" if duration_s is None else f", {duration_s:g} s"
    if mode in ("auto", "drones"):
        try:
            return (
                build_scenario(name, seed=seed, n_drones=OVERLAY_COPIES, **length),
                f"n_drones={OVERLAY_COPIES}{span}",
            )
        except InputError:  # the scenario takes no n_drones, or cannot place that many
            if mode == "drones":
                raise
    base = build_scenario(name, seed=seed, **length)
    return overlay_copies(base, OVERLAY_COPIES), f"{OVERLAY_COPIES} time-shifted copies{span}"


def overlay_copies(s, copies: int):
    """The scenario's flight overlaid on itself at ``copies`` frame offsets k F / (2 copies)."""
    n_frames = int(s.meta["n_frames"])
    times = scenario_frame_times(s)
    ids = np.unique(s.truth.drone_id)
    span = int(ids.max()) + 1 if ids.size else 1
    T, D = s.truth, s.detections
    t_obs = getattr(D, "t_obs_s", None)
    truth_parts, det_parts = [], []
    offsets = [k * n_frames // (2 * copies) for k in range(copies)]
    for k, off in enumerate(offsets):
        keep_t = T.frame >= off
        shift_t = times[T.frame[keep_t]] - times[T.frame[keep_t] - off]
        truth_parts.append(
            {
                "frame": T.frame[keep_t] - off,
                "time_s": T.time_s[keep_t] - shift_t,
                "drone_id": T.drone_id[keep_t] + k * span,
                "position": T.position[keep_t],
                "velocity": T.velocity[keep_t],
                "visible_views": T.visible_views[keep_t],
            }
        )
        keep_d = (D.frame >= off) & ((D.truth_id >= 0) | (k == 0))
        shift_d = times[D.frame[keep_d]] - times[D.frame[keep_d] - off]
        part = {
            "frame": D.frame[keep_d] - off,
            "time_s": D.time_s[keep_d] - shift_d,
            "camera": D.camera[keep_d],
            "centers_px": D.centers_px[keep_d],
            "sizes_px": D.sizes_px[keep_d],
            "scores": D.scores[keep_d],
            "truth_id": np.where(D.truth_id[keep_d] >= 0, D.truth_id[keep_d] + k * span, -1),
            "merged_count": D.merged_count[keep_d],
        }
        if t_obs is not None:
            part["t_obs_s"] = np.asarray(t_obs)[keep_d] - shift_d
        det_parts.append(part)
    truth = {k: np.concatenate([p[k] for p in truth_parts]) for k in truth_parts[0]}
    order = np.lexsort((truth["drone_id"], truth["frame"]))
    truth_table = TruthTable(**{k: v[order] for k, v in truth.items()})
    det = {k: np.concatenate([p[k] for p in det_parts]) for k in det_parts[0]}
    cam_index = np.array([s.rig.index(str(c)) for c in det["camera"].tolist()], dtype=np.int64)
    order = np.lexsort((cam_index, det["frame"]))
    allowed = {f.name for f in fields(DetectionTable)}
    det_table = DetectionTable(**{k: v[order] for k, v in det.items() if k in allowed})
    if "t_obs_s" in det and "t_obs_s" not in allowed:
        object.__setattr__(det_table, "t_obs_s", det["t_obs_s"][order])
    meta = dict(s.meta)
    meta["dropped_frames"] = _overlaid_drops(meta.get("dropped_frames"), n_frames, offsets)
    return type(s)(s.rig, truth_table, det_table, meta)


def _overlaid_drops(dropped: dict | None, n_frames: int, offsets: list[int]) -> dict | None:
    """The frames a camera delivers no image in the overlay: those where no copy delivers one
    (copy ``k``'s frame ``f`` is the flight's frame ``f + offsets[k]``, absent past its end).
    Keeping the flight's own drops would throw away every copy's detections that land on
    them (three in five of a 25 fps camera's on a 59.94 fps clock)."""
    if not dropped:
        return dropped
    frames = np.arange(n_frames)
    out = {}
    for cam, drops in dropped.items():
        lost = np.zeros(n_frames + max(offsets) + 1, bool)
        lost[n_frames:] = True  # past the flight's end: nothing to deliver
        lost[np.asarray(sorted(drops), dtype=np.int64)] = True
        everywhere = np.logical_and.reduce([lost[frames + off] for off in offsets])
        out[cam] = frames[everywhere].tolist()
    return out


# --------------------------------------------------------------------------- pool and report


def _job(job: tuple) -> tuple[tuple, dict[str, Any] | None, str | None]:
    """Run one ``(kind, scenario, seed, option)`` job; returns (job, figures, traceback)."""
    kind, name, seed, option = job
    try:
        if kind == "random":
            return job, run_random_seed(name, seed, option), None
        if kind == "network":
            return job, run_network_seed(name, seed), None
        return job, run_overlay_seed(name, seed, option), None
    except Exception:  # a failed seed is reported, the rest go on
        return job, None, traceback.format_exc()


def run_jobs(jobs: list[tuple], n_procs: int) -> tuple[dict[tuple, dict], dict[tuple, str]]:
    results, errors = {}, {}
    pool = multiprocessing.get_context().Pool(n_procs, maxtasksperchild=10) if n_procs > 1 else None
    try:
        for job, res, err in pool.imap_unordered(_job, jobs) if pool else map(_job, jobs):
            if err is None:
                results[job[:3]] = res
            else:
                errors[job[:3]] = err
                print(f"FAILED {job[:3]}: {err.strip().splitlines()[-1]}", file=sys.stderr)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    return results, errors


def percentile(values: list[float], q: float) -> float:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    return float(np.percentile(a, q)) if a.size else math.nan


def summarise_random(rows: list[dict]) -> dict[str, Any]:
    """Median and worst decile over seeds of every figure (and of the oracle's)."""
    out: dict[str, Any] = {"n_seeds": len(rows)}
    extra = [
        ("oracle_mota", "low"),
        ("oracle_idf1", "low"),
        ("oracle_rmse_m", "high"),
        ("oracle_nees_median", "high"),
        ("oracle_nees_mean", "high"),
        ("mota_1m", "low"),
        ("oracle_mota_1m", "low"),
        ("idf1_1m", "low"),
    ]
    for key, worst in [(k, w) for k, _, w in RANDOM_FIGURES] + extra:
        vals = [r[key] for r in rows]
        out[key] = {"median": percentile(vals, 50), "worst_decile": percentile(vals, 10 if worst == "low" else 90)}
    return out


def fmt(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def mark(ok: bool | None) -> str:
    return "" if ok is None else ("PASS" if ok else "MISS")


ORACLE_OF = {
    "mota": "oracle_mota",
    "idf1": "oracle_idf1",
    "rmse_m": "oracle_rmse_m",
    "nees_median": "oracle_nees_median",
    "nees_mean": "oracle_nees_mean",
}


def print_random_set(
    label: str, name: str, seeds: list[int], rows: list[dict], scoring: Scoring, verbose: bool
) -> dict[str, Any]:
    summ = summarise_random(rows)
    how = (
        f"match within {scoring.match_m:g} m"
        if not scoring.match_frac
        else f"match within max({scoring.match_m:g} m, {100 * scoring.match_frac:g} % of the far range)"
    )
    print(
        f"\n== {label}: {name}, seeds {_ranges(seeds)} ({len(rows)} ran), tracker at default settings;"
        f" {how}, truth seen by < {scoring.min_views} cameras is don't-care"
    )
    if not rows:
        return summ
    print(f"  {'figure':34s} {'median':>8s} {'worst decile':>14s}   {'oracle med.':>11s} {'oracle w.d.':>11s}   target")

    def line(title: str, key: str, worst: str, oracle: str | None, tail: str) -> None:
        wd = f"{fmt(summ[key]['worst_decile'], 4)} ({'p10' if worst == 'low' else 'p90'})"
        o_med, o_wd = (fmt(summ[oracle]["median"], 4), fmt(summ[oracle]["worst_decile"], 4)) if oracle else ("", "")
        print(f"  {title:34s} {fmt(summ[key]['median'], 4):>8s} {wd:>14s}   {o_med:>11s} {o_wd:>11s}   {tail}")

    for key, title, worst in RANDOM_FIGURES:
        target, ok = _random_target(key, summ[key]["median"], summ[key]["worst_decile"])
        line(title, key, worst, ORACLE_OF.get(key), f"{target:<26s} {mark(ok)}")
    line("MOTA at 1 m, every visible row", "mota_1m", "low", "oracle_mota_1m", "(evaluate's defaults, for reference)")
    if verbose:
        print(
            f"    {'seed':>5s} {'cams':>4s} {'drones':>6s} {'match':>6s} {'MOTA':>7s} {'IDF1':>7s} {'IDSW':>4s}"
            f" {'/d-min':>7s} {'RMSE m':>8s} {'NEESmed':>7s} {'NEESavg':>7s} {'orMOTA':>7s} {'orRMSE':>8s}"
            f" {'orNEES':>7s} {'ratio':>6s} {'MOTA1m':>7s} {'secs':>5s}"
        )
        for r in sorted(rows, key=lambda r: r["seed"]):
            print(
                f"    {r['seed']:>5d} {r['n_cameras']:>4d} {r['n_drones']:>6d} {r['match_m']:>6.1f}"
                f" {fmt(r['mota'], 4):>7s} {fmt(r['idf1'], 4):>7s} {r['idsw']:>4d}"
                f" {fmt(r['idsw_per_drone_min'], 3):>7s}"
                f" {fmt(r['rmse_m'], 4):>8s} {fmt(r['nees_median'], 2):>7s} {fmt(r['nees_mean'], 2):>7s}"
                f" {fmt(r['oracle_mota'], 4):>7s} {fmt(r['oracle_rmse_m'], 4):>8s}"
                f" {fmt(r['oracle_nees_median'], 2):>7s}"
                f" {fmt(r['rmse_ratio'], 2):>6s} {fmt(r['mota_1m'], 3):>7s} {r['total_secs']:>5.1f}"
            )
    return summ


def _random_target(key: str, med: float, wd: float) -> tuple[str, bool | None]:
    if key == "mota":
        return "median >= 0.97, p10 >= 0.90", med >= 0.97 and wd >= 0.90
    if key == "rmse_ratio":
        return "median <= 1.5", med <= 1.5
    if key == "nees_mean":  # ANEES: a consistent filter's mean 3-D NEES is 3
        return "median 2 .. 4.5", 2.0 <= med <= 4.5
    return "", None


def print_network(label: str, name: str, rows: list[dict], overlay: list[dict], verbose: bool) -> None:
    print(
        f"\n== {label}: {name}, seeds {_ranges([r['seed'] for r in rows])}, tracker at default settings"
        " (match within 1 m)"
    )
    for r in sorted(rows, key=lambda r: r["seed"]):
        o = r["oracle"]
        band = r["median_err_band_m"]
        print(
            f"  seed {r['seed']:>3d}: truth rows with a track within 1 m {100 * r['within_1m']:6.2f} %"
            f" (oracle {100 * o['within_1m']:6.2f} %)   target >= 95 %  {mark(r['within_1m'] >= 0.95)}"
        )
        print(
            f"            (of rows seen by >= 2 cameras {100 * r['within_1m_views2']:.2f} %, of all rows"
            f" {100 * r['within_1m_views0']:.2f} %; oracle {100 * o['within_1m_views2']:.2f} / "
            f"{100 * o['within_1m_views0']:.2f} %)"
        )
        print(
            f"            track IDs matched per drone {r['ids_per_drone']} ({r['n_track_ids']} track IDs in all)"
            f"   target 1  {mark(r['max_ids_per_drone'] == 1)}"
        )
        print(
            f"            median 3-D error at {CN_BAND_M[0]:g}-{CN_BAND_M[1]:g} m from the nearest camera"
            f" {fmt(band, 3)} m (n={r['n_band']}; oracle {fmt(o['median_err_band_m'], 3)} m)"
            f"   target <= 0.15 m  {mark(band <= 0.15 if math.isfinite(band) else None)}"
        )
        if verbose:
            print(
                f"            MOTA {fmt(r['mota'], 4)} IDF1 {fmt(r['idf1'], 4)} RMSE {fmt(r['rmse_m'], 3)} m"
                f" (oracle MOTA {fmt(o['mota'], 4)}, RMSE {fmt(o['rmse_m'], 3)} m); {r['n_cameras']} cameras at"
                f" {[round(f, 2) for f in r['camera_fps']]} fps; {r['total_secs']:.0f} s"
            )
    for r in sorted(overlay, key=lambda r: r["seed"]):
        print(
            f"  overlay seed {r['seed']:>3d} ({r['overlay']}): MOTA {fmt(r['mota'], 4)}  IDF1 {fmt(r['idf1'], 4)}"
            f"  IDSW {r['idsw']}  track IDs {r['track_ids']} for {r['n_drones']} drones"
            f"  RMSE {fmt(r['rmse_m'], 3)} m"
        )


def _ranges(seeds: list[int]) -> str:
    seeds = sorted(seeds)
    if not seeds:
        return "none"
    parts, start, prev = [], seeds[0], seeds[0]
    for s in seeds[1:] + [None]:
        if s is not None and s == prev + 1:
            prev = s
            continue
        parts.append(f"{start}-{prev}" if prev > start else f"{start}")
        if s is not None:
            start = prev = s
    return ", ".join(parts)


def parse_seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-", 1)
            out.extend(range(int(a), int(b) + 1))
        elif part.strip():
            out.append(int(part))
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def git_state() -> dict[str, Any]:
    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10).stdout
        except (OSError, subprocess.SubprocessError):
            return ""

    dirty = git("status", "--porcelain", "--", "tracker", "scenarios", "geometry", "swarmtrack", "benchmarks")
    return {"commit": git("rev-parse", "HEAD").strip(), "dirty_files": [line[3:] for line in dirty.splitlines()]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dev", action="store_true", help="development seeds only (0-49)")
    ap.add_argument("--heldout", action="store_true", help="held-out seeds only (1000-1049)")
    ap.add_argument("--seeds", help="these seeds of the random scenario instead, e.g. 3-7 or 0,5,1000-1004")
    ap.add_argument("--quick", action="store_true", help="10 + 10 seeds (0-9, 1000-1009); network seeds 0 and 100")
    ap.add_argument("--json", help="write every per-seed row and the summaries here (benchmarks/figures.py reads it)")
    ap.add_argument("--verbose", action="store_true", help="print per-seed rows")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--scenario", help=f"scenario of the seed sets (default {RANDOM!r}; 'maneuver' until it exists)")
    ap.add_argument("--network-scenario", default=CONSUMER, help=f"default {CONSUMER!r}")
    ap.add_argument("--no-network", action="store_true", help=f"skip the {CONSUMER} section")
    ap.add_argument(
        "--overlay",
        choices=("auto", "drones", "copies"),
        default="copies",
        help="overlay case: the flight on itself at four time offsets (copies, default), or n_drones=4"
        " when the scenario takes it (auto)",
    )
    ap.add_argument(
        "--overlay-duration",
        type=float,
        default=OVERLAY_DURATION_S,
        help=f"length of the overlay flight, s (default {OVERLAY_DURATION_S:g}; 0: the scenario's own)",
    )
    ap.add_argument(
        "--min-views",
        type=int,
        default=Scoring.min_views,
        help=f"random: truth rows seen by fewer cameras are don't-care (default {Scoring.min_views})",
    )
    ap.add_argument(
        "--match-m", type=float, default=Scoring.match_m, help=f"random: match radius, m (default {Scoring.match_m:g})"
    )
    ap.add_argument(
        "--match-frac",
        type=float,
        help="random: widen the radius to this share of the seed's far range (at least --match-m)",
    )
    args = ap.parse_args()
    t_start = time.perf_counter()
    started = provenance()
    scoring = Scoring(args.min_views, args.match_m, args.match_frac)
    name = args.scenario or (RANDOM if RANDOM in SCENARIOS else "maneuver")
    if name not in SCENARIOS:
        raise SystemExit(f"unknown scenario {name!r}; have {sorted(SCENARIOS)}")
    if name != RANDOM and not args.scenario:
        print(f"note: {RANDOM!r} is not in scenarios.catalog yet: the seed sets run {name!r}")
    sets: dict[str, list[int]] = {}
    if args.seeds:
        sets["seeds"] = parse_seeds(args.seeds)
    else:
        both = not (args.dev or args.heldout)
        if args.dev or both:
            sets["development"] = QUICK_DEV if args.quick else DEV_SEEDS
        if args.heldout or both:
            sets["held-out"] = QUICK_HELDOUT if args.quick else HELDOUT_SEEDS
    net = args.network_scenario
    net_sets: dict[str, list[int]] = {}
    if not args.no_network and not args.seeds:
        if net not in SCENARIOS:
            print(f"note: {net!r} is not in scenarios.catalog yet: its section is skipped")
        else:
            dev, held = (QUICK_CN_DEV, QUICK_CN_HELDOUT) if args.quick else (CN_DEV, CN_HELDOUT)
            net_sets = {k: v for k, v in (("development", dev), ("held-out", held)) if k in sets}
    jobs = []
    for seeds in net_sets.values():  # first: 4-minute flights, the longest jobs
        jobs += [("network", net, s, None) for s in seeds]
        jobs += [("overlay", net, s, (args.overlay, args.overlay_duration or None)) for s in seeds]
    for seeds in sets.values():
        jobs += [("random", name, s, scoring) for s in seeds]
    results, errors = run_jobs(jobs, args.jobs)
    report: dict[str, Any] = {
        "benchmark": "bench_random",
        "quick": bool(args.quick),
        "provenance": started,
        "jobs": args.jobs,
        "git": git_state(),
        "scenario": name,
        "tracker_config": "TrackerConfig() (defaults)",
        "scoring": asdict(scoring),
        "sets": {},
        "network": {},
    }
    for label, seeds in sets.items():
        rows = [results[("random", name, s)] for s in seeds if ("random", name, s) in results]
        summ = print_random_set(label, name, seeds, rows, scoring, args.verbose)
        report["sets"][label] = {"seeds": seeds, "summary": summ, "rows": rows}
    for label, seeds in net_sets.items():
        rows = [results[("network", net, s)] for s in seeds if ("network", net, s) in results]
        over = [results[("overlay", net, s)] for s in seeds if ("overlay", net, s) in results]
        print_network(label, net, rows, over, args.verbose)
        report["network"][label] = {"seeds": seeds, "rows": rows, "overlay": over}
    for job, err in sorted(errors.items(), key=lambda kv: str(kv[0])):
        print(f"\nFAILED {job}:\n{err}", file=sys.stderr)
    wall = time.perf_counter() - t_start
    work = sum(r.get("total_secs", 0.0) for r in results.values())
    git = report["git"]
    dirty = f" + uncommitted changes in {', '.join(git['dirty_files'])}" if git["dirty_files"] else ""
    print(
        f"\nwall time {wall:.0f} s on {args.jobs} processes ({work:.0f} s of work in {len(results)} runs"
        f"{f', {len(errors)} failed' if errors else ''}); commit {git['commit'][:10]}{dirty}"
    )
    report["wall_secs"], report["errors"] = wall, {str(k): v for k, v in errors.items()}
    if args.json:
        Path(args.json).write_text(json.dumps(_jsonable(report), indent=1) + "\n", encoding="utf-8")
    if errors:
        sys.exit(1)


if __name__ == "__main__":
    main()
