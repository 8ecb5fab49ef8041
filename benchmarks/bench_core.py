"""Benchmark of the core pipeline (issue 2): accuracy, identity, consistency and speed.

Prints every figure of the issue's table next to its target. Run:

    python benchmarks/bench_core.py            # everything (a few minutes)
    python benchmarks/bench_core.py --quick    # accuracy cases only, one seed
    python benchmarks/bench_core.py --json benchmarks/results/core.json   # also every figure as JSON
                                                                          # (benchmarks/figures.py reads it)

All runs are seeded and the tracker runs at default settings, ``TrackerConfig()``: nothing
is taken from the scenario (not its pixel noise), because a figure counts only at default
settings. The one exception is the light show, a labelled non-default experiment: it is
tracked with the show's range band and formation-sized process noise (``LIGHTSHOW_CONFIG``
below), and its rows say so. "Tracker core alone" times ``MultiDroneTracker.step`` over
frames already in memory, on one core (the process is pinned to CPU 0 where the OS allows it).

Sections (``--only``): ``range`` (seed-airsim, the paper's rig: mean range error beside raw
triangulation and the one-frame Cramér–Rao floor), ``fifty`` (the 50-drone case: swarm-50,
two cameras 10 m apart, f 1400 px, 5-60 m, 0.5 px noise, p_detect 0.95, one clutter point
per image), ``identity`` (crossing, swarm-50 NEES, light show, occlusion), ``speed``,
``cli``, ``memory``.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.figures_provenance import provenance  # noqa: E402
from geometry.triangulation import triangulate  # noqa: E402
from scenarios.catalog import build_scenario  # noqa: E402
from scenarios.metrics import evaluate, range_error_in_band  # noqa: E402
from swarmtrack.pipeline import collect_tracks, scenario_frames  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.multi_tracker import MultiDroneTracker  # noqa: E402
from tracker.types import CameraDetections, FrameDetections  # noqa: E402

# NON-DEFAULT EXPERIMENT (its rows say so). The light show is tracked as an operator would
# set it up: the show's range band is known (new tracks outside 70-170 m are rejected; it
# kills far/near ghost pairings) and the process noise matches formation moves (minimum-jerk
# transitions reach ~10 m/s^2), fixed (the whole formation manoeuvres at once, so the
# per-track adaptive level buys nothing).
LIGHTSHOW_CONFIG = TrackerConfig(accel_std_mps2=10.0, adaptive_max_scale=1.0, min_range_m=70.0, max_range_m=170.0)
# Timing on a shared machine: the fastest of several runs is the one least disturbed. A
# 10 s flight of 10 or 100 drones takes a fraction of a second, shorter than the host's slow
# spells, so those get more runs (the light show's runs take seconds each).
SPEED_REPEATS = {10: 10, 100: 10, 1000: 5}
LIGHTSHOW_FLAGS = ["--accel-std", "10", "--adaptive-max", "1", "--min-range", "70", "--max-range", "170"]
# Every figure the sections measure, at full precision, by section (written by --json).
FIGURES: dict = {}


def run(name: str, seed: int, *, config: TrackerConfig | None = None, **overrides):
    """Simulate, track in memory, evaluate. Returns (scenario, results, evaluation, tracker_secs)."""
    s = build_scenario(name, seed=seed, **overrides)
    frames = list(scenario_frames(s))
    tracker = MultiDroneTracker(s.rig, config or TrackerConfig())  # default settings unless a section says otherwise
    t0 = time.perf_counter()
    results = [tracker.step(f) for f in frames]
    secs = time.perf_counter() - t0
    centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
    ev = evaluate(s.truth, collect_tracks(results), origin_world=centre)
    return s, results, ev, secs


def raw_triangulation_errors(s) -> tuple[np.ndarray, np.ndarray]:
    """Relative range error (%) of triangulating each drone's own detections frame by frame
    (true pairs, from the simulator's truth_id): the triangulation-only baseline."""
    d = s.detections
    t = s.truth
    proj = np.stack([c.projection for c in s.rig.cameras])
    names = list(s.rig.names)
    centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
    keyed = {}
    for k in np.flatnonzero(d.truth_id >= 0):
        keyed.setdefault((int(d.frame[k]), int(d.truth_id[k])), {})[names.index(str(d.camera[k]))] = k
    pix, true_r = [], []
    truth_index = {(int(f), int(i)): j for j, (f, i) in enumerate(zip(t.frame, t.drone_id))}
    for key, views in keyed.items():
        if len(views) < 2:
            continue
        row = np.full((len(names), 2), np.nan)
        for v, k in views.items():
            row[v] = s.rig.cameras[v].undistort(d.centers_px[k][None])[0]
        pix.append(row)
        true_r.append(np.linalg.norm(t.position[truth_index[key]] - centre))
    X = triangulate(proj, np.asarray(pix), refine_iters=5)
    r = np.linalg.norm(X - centre, axis=1)
    true_r = np.asarray(true_r)
    return true_r, 100.0 * np.abs(r - true_r) / true_r


def crb_mean_abs_pct(range_m: np.ndarray, focal_px: float, baseline_m: float, sigma_px: float) -> np.ndarray:
    """Cramér–Rao bound on the mean |relative range error| of one stereo frame (%):
    σ_Z ≈ Z² σ_d / (f B), σ_d = √2 σ, and E|e| = σ √(2/π) for a Gaussian error."""
    sigma_z = range_m**2 * np.sqrt(2.0) * sigma_px / (focal_px * baseline_m)
    return 100.0 * sigma_z * np.sqrt(2.0 / np.pi) / range_m


def row(label: str, value: str, target: str, ok: bool | None) -> None:
    mark = "" if ok is None else ("PASS" if ok else "MISS")
    print(f"  {label:58s} {value:>22s}   target {target:<18s} {mark}")


def bench_range(seeds: list[int]) -> None:
    print(
        "\n== seed-airsim, the paper's rig (f 960 px, 0.12 m baseline): mean range error, default settings"
        " (the paper: 23 % at 5.7-7.7 m)"
    )
    cases = [((5.7, 7.7), 0.5, 1.0), ((5.7, 7.7), 2.0, 4.0), ((3.0, 12.0), 1.0, 3.0)]
    for band, sigma, target in cases:
        errs, raws, crbs, evs = [], [], [], []
        for seed in seeds:
            s, _, ev, _ = run("seed-airsim", seed, range_m=band, pixel_sigma_px=sigma)
            errs.append(range_error_in_band(ev, *band))
            tr, raw = raw_triangulation_errors(s)
            inside = (tr >= band[0]) & (tr <= band[1])
            raws.append(np.mean(raw[inside]))
            crbs.append(np.mean(crb_mean_abs_pct(tr[inside], *_stereo_geometry(s), sigma)))
            evs.append(ev)
        FIGURES.setdefault("range", []).append(
            {
                "scenario": "seed-airsim",
                "band_m": list(band),
                "pixel_sigma_px": sigma,
                "target_pct": target,
                "seeds": list(seeds),
                "range_error_pct": [float(e) for e in errs],
                "mean_range_error_pct": float(np.mean(errs)),
                "raw_triangulation_pct": float(np.mean(raws)),
                "cramer_rao_pct": float(np.mean(crbs)),
            }
        )
        row(
            f"drones {band[0]:g}-{band[1]:g} m, sigma {sigma:g} px, mean of {len(seeds)} seed(s)",
            f"{np.mean(errs):.2f} %",
            f"<= {target:g} %",
            np.mean(errs) <= target,
        )
        per_seed = f"per seed {' / '.join(f'{e:.2f}' for e in errs)} %; " if len(seeds) > 1 else ""
        print(
            f"    {per_seed}floor: raw triangulation {np.mean(raws):.2f} %, one-frame Cramér–Rao {np.mean(crbs):.2f} %"
        )
        if band == (3.0, 12.0):
            _range_table(s, evs[-1], sigma)


def _stereo_geometry(s) -> tuple[float, float]:
    """(focal px, baseline m) of a two-camera rig."""
    cams = s.rig.cameras
    return cams[0].focal_px, float(np.linalg.norm(cams[1].center_world - cams[0].center_world))


def _range_table(s, ev, sigma: float) -> None:
    f, B = _stereo_geometry(s)
    tr, raw = raw_triangulation_errors(s)
    print(f"    per 1 m range bin, sigma {sigma:g} px: tracker vs triangulation only vs Cramér–Rao (one frame)")
    print(f"    {'range m':>10} {'n':>6} {'tracker %':>10} {'triang. %':>10} {'CRB %':>8}")
    for b in ev.range_bins:
        sel = (tr >= b.lo_m) & (tr < b.hi_m)
        crb = crb_mean_abs_pct(np.array([(b.lo_m + b.hi_m) / 2]), f, B, sigma)[0]
        tri = f"{np.mean(raw[sel]):.2f}" if sel.any() else "-"
        print(f"    {f'[{b.lo_m:g},{b.hi_m:g})':>10} {b.count:>6d} {b.mean_error_pct:>10.2f} {tri:>10} {crb:>8.2f}")


def bench_fifty(seeds: list[int]) -> None:
    """The 50-drone case: swarm-50 as built (two cameras 10 m apart converging 25 m ahead,
    f 1400 px, drones at 5-60 m, p_detect 0.95, one clutter point per image) at 0.5 px noise."""
    print(
        "\n== the 50-drone case: swarm-50, 2 cameras 10 m apart, f 1400 px, 5-60 m, sigma 0.5 px, p_detect 0.95,"
        " 1 clutter/image; default settings"
    )
    for seed in seeds:
        _, _, ev, _ = run("swarm-50", seed, pixel_sigma_px=0.5)
        FIGURES.setdefault("fifty", []).append(
            {
                "scenario": "swarm-50",
                "pixel_sigma_px": 0.5,
                "seed": seed,
                "mota": ev.mota,
                "idf1": ev.idf1,
                "id_switches": int(ev.num_switches),
                "position_rmse_m": ev.position_rmse_m,
                "mean_nees_confirmed": ev.mean_nees_confirmed,
            }
        )
        for label, value, target, ok in [
            ("MOTA", ev.mota, ">= 0.99", ev.mota >= 0.99),
            ("IDF1", ev.idf1, ">= 0.98", ev.idf1 >= 0.98),
            ("ID switches", ev.num_switches, "<= 2", ev.num_switches <= 2),
            ("position RMSE m", ev.position_rmse_m, "<= 0.04", ev.position_rmse_m <= 0.04),
            ("mean NEES, confirmed", ev.mean_nees_confirmed, "", None),
        ]:
            shown = f"{value:.4f}" if isinstance(value, float) else str(value)
            row(f"swarm-50 sigma 0.5 px seed {seed} {label}", shown, target, ok)


def bench_identity(seeds: list[int]) -> None:
    print(
        "\n== identity and accuracy (default settings; [non-default]: the light show's range band and"
        " accel 10, LIGHTSHOW_CONFIG)"
    )
    for name, kw, checks in [
        (
            "crossing",
            {},
            lambda e: [
                ("ID switches", e.num_switches, "0", e.num_switches == 0),
                ("MOTA", e.mota, ">= 0.97", e.mota >= 0.97),
            ],
        ),
        (
            "swarm-50",
            {},
            lambda e: [
                (
                    "mean NEES, confirmed (sigma 1 px)",
                    e.mean_nees_confirmed,
                    "2 .. 4.5",
                    2 <= e.mean_nees_confirmed <= 4.5,
                )
            ],
        ),
        ("lightshow-1000", {}, lambda e: [("MOTA", e.mota, ">= 0.90", e.mota >= 0.90), ("IDF1", e.idf1, "", None)]),
    ]:
        for seed in seeds:
            config = LIGHTSHOW_CONFIG if name == "lightshow-1000" else None
            sc, _, ev, _ = run(name, seed, config=config, **kw)
            FIGURES.setdefault("identity", []).append(
                {
                    "scenario": name,
                    "seed": seed,
                    "config": "LIGHTSHOW_CONFIG" if config is not None else "default",
                    "pixel_sigma_px": sc.meta["params"].get("pixel_sigma_px"),
                    "mota": ev.mota,
                    "idf1": ev.idf1,
                    "id_switches": int(ev.num_switches),
                    "position_rmse_m": ev.position_rmse_m,
                    "mean_nees_confirmed": ev.mean_nees_confirmed,
                }
            )
            note = " [non-default]" if config is not None else ""  # LIGHTSHOW_CONFIG
            for label, value, target, ok in checks(ev):
                shown = f"{value:.4f}" if isinstance(value, float) else str(value)
                row(f"{name}{note} seed {seed} {kw or ''} {label}", shown, target, ok)
    bench_occlusion(seeds)


def bench_occlusion(seeds: list[int]) -> None:
    for seed in seeds:
        s, results, ev, _ = run("occlusion", seed)
        occ = s.meta["occlusions"][0]
        drone, t0, t1 = occ["drone_id"], occ["t0_s"], occ["t1_s"]
        p = ev.pairs
        gap = (p.truth_id == drone) & np.isin(p.frame, s.truth.frame[(s.truth.time_s >= t0) & (s.truth.time_s < t1)])
        ids = np.unique(p.track_id[p.truth_id == drone])
        gap_frames = np.unique(s.truth.frame[(s.truth.time_s >= t0) & (s.truth.time_s < t1)])
        covered = np.unique(p.frame[gap]).size / max(gap_frames.size, 1)
        err = p.distance_m[gap].max() if gap.any() else float("nan")
        FIGURES.setdefault("occlusion", []).append(
            {
                "scenario": "occlusion",
                "seed": seed,
                "drone_id": int(drone),
                "gap_s": [float(t0), float(t1)],
                "track_ids": [int(i) for i in ids],
                "gap_covered": float(covered),
                "max_gap_error_m": float(err),
            }
        )
        row(
            f"occlusion seed {seed}: occluded drone's track ids (gap covered {covered:.0%})",
            str(ids.tolist()),
            "one id",
            ids.size == 1 and covered > 0.99,
        )
        row(f"occlusion seed {seed}: max position error in the gap, m", f"{err:.3f}", "<= 1", err <= 1.0)


def bench_speed() -> None:
    runs = ", ".join(f"{n} drones: {k}" for n, k in SPEED_REPEATS.items())
    print(f"\n== speed, tracker core alone (MultiDroneTracker.step on frames in memory, one core, best of {runs} runs)")
    for n, name, target in [(10, "swarm-50", 2000), (100, "swarm-50", 1000), (1000, "lightshow-1000", 60)]:
        kw = {"n_drones": n} if name == "swarm-50" else {}
        s = build_scenario(name, seed=1, duration_s=10.0, **kw)
        frames = list(scenario_frames(s))
        for motion in ("cv", "imm"):
            base = LIGHTSHOW_CONFIG if name == "lightshow-1000" else TrackerConfig()
            config = TrackerConfig(
                **{
                    **{f: getattr(base, f) for f in ("min_range_m", "max_range_m")},
                    "motion": motion,
                    **({"accel_std_mps2": base.accel_std_mps2} if motion == "cv" else {}),
                }
            )
            best = float("inf")
            for _ in range(SPEED_REPEATS[n]):
                tracker = MultiDroneTracker(s.rig, config)
                t0 = time.perf_counter()
                for f in frames:
                    tracker.step(f)
                best = min(best, time.perf_counter() - t0)
            fps = len(frames) / best
            FIGURES.setdefault("speed", []).append(
                {
                    "drones": n,
                    "scenario": name,
                    "motion": motion,
                    "frames": len(frames),
                    "repeats": SPEED_REPEATS[n],
                    "best_s": best,
                    "frames_per_s": fps,
                    "target_frames_per_s": target,
                    "config": "show range band" if name == "lightshow-1000" else "default",
                }
            )
            note = " [non-default: show range band]" if name == "lightshow-1000" else ""
            row(
                f"{n} drones ({name}, 10 s at 30 fps), motion {motion}{note}",
                f"{fps:.0f} frames/s",
                f">= {target}",
                fps >= target if motion == "cv" else None,
            )


def bench_cli() -> None:
    print(
        "\n== whole `swarmtrack track` run, 1000 drones x 300 frames (reading and writing included;"
        " NON-DEFAULT: the light show's flags)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(
            [sys.executable, "-m", "swarmtrack.cli", "simulate", "lightshow-1000", "--seed", "1", "--out", tmp],
            check=True,
            capture_output=True,
            cwd=ROOT,
        )
        t0 = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "swarmtrack.cli",
                "track",
                "--rig",
                f"{tmp}/rig.json",
                "--detections",
                f"{tmp}/detections.csv",
                "--out",
                f"{tmp}/tracks.csv",
                *LIGHTSHOW_FLAGS,
            ],
            check=True,
            capture_output=True,
            cwd=ROOT,
        )
        wall = time.perf_counter() - t0
    FIGURES["cli"] = {
        "scenario": "lightshow-1000",
        "seed": 1,
        "flags": LIGHTSHOW_FLAGS,
        "wall_s": wall,
        "target_s": 10.0,
    }
    row("wall time", f"{wall:.2f} s", "<= 10 s", wall <= 10.0)


def bench_memory(minutes: float) -> None:
    print(f"\n== memory over a {minutes:g}-minute, 30 fps recording of 10 drones (streamed, not stored)")
    from geometry.builders import parallel_stereo_rig

    rig = parallel_stereo_rig(baseline_m=1.0, focal_px=960.0, width=1920, height=1080)
    rng = np.random.default_rng(0)
    tracker = MultiDroneTracker(rig, TrackerConfig())
    n, fps = 10, 30.0
    phase = rng.uniform(0, 2 * np.pi, n)
    centre = np.column_stack([np.linspace(-4, 4, n), np.full(n, 15.0), np.linspace(-2, 2, n)])
    samples = []
    total = int(minutes * 60 * fps)
    for k in range(total):
        t = k / fps
        pos = centre + np.column_stack([np.cos(0.2 * t + phase), np.sin(0.3 * t + phase), 0.3 * np.sin(t + phase)])
        views = {}
        for cam in rig.cameras:
            px = cam.project(pos) + rng.normal(0, 1.0, (n, 2))
            keep = rng.random(n) < 0.95
            views[cam.name] = CameraDetections(px[keep], np.full((keep.sum(), 2), 8.0), np.ones(keep.sum()))
        tracker.step(FrameDetections(k, t, views))
        if k % int(60 * fps) == 0:
            samples.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    growth = samples[-1] - samples[1] if len(samples) > 2 else 0.0
    FIGURES["memory"] = {
        "minutes": minutes,
        "fps": fps,
        "drones": n,
        "peak_rss_mb_per_minute": samples,
        "growth_after_minute_1_mb": growth,
        "flat_below_mb": 5.0,
    }
    row(
        f"peak RSS after minute 1 -> minute {minutes:g}",
        f"{samples[1]:.1f} -> {samples[-1]:.1f} MB",
        "flat (< 5 MB growth)",
        growth < 5.0,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="accuracy cases, one seed")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--memory-minutes", type=float, default=60.0, help="length of the memory run (default 60)")
    ap.add_argument("--only", choices=("range", "fifty", "identity", "speed", "cli", "memory"), help="run one section")
    ap.add_argument("--json", type=Path, help="also write every figure here (read by benchmarks/figures.py)")
    args = ap.parse_args()
    started = provenance()
    try:
        os.sched_setaffinity(0, {0})
    except (AttributeError, OSError):
        pass
    seeds = args.seeds[:1] if args.quick else args.seeds
    sections = {
        "range": lambda: bench_range(seeds),
        "fifty": lambda: bench_fifty(seeds),
        "identity": lambda: bench_identity(seeds),
        "speed": bench_speed,
        "cli": bench_cli,
        "memory": lambda: bench_memory(args.memory_minutes),
    }
    if args.only:
        sections[args.only]()
    else:
        bench_range(seeds)
        bench_fifty(seeds)
        bench_identity(seeds)
        if not args.quick:
            bench_speed()
            bench_cli()
            bench_memory(args.memory_minutes)
    if args.json is not None:
        from swarmtrack.io import write_json_atomic

        write_json_atomic(
            args.json,
            {
                "benchmark": "bench_core",
                "quick": bool(args.quick),
                "only": args.only,
                "seeds": seeds,
                "provenance": started,
                **FIGURES,
            },
        )


if __name__ == "__main__":
    main()
