"""Benchmark of offline analysis (issue 5, baselines of issue 15): smoothing, IMM, report speed.

Every comparison is against the tracker at its **default** settings (``TrackerConfig()``:
the adaptive constant-velocity filter, noise estimated from the data, nothing taken from the
scenario):

* ``--smooth``: the default causal tracker's tracks, then RTS-smoothed with that filter's own
  model step by step (its reported prior of every track and frame, ``FrameResult.predicted_*``:
  what ``swarmtrack track --smooth`` writes; the forward filter is not changed);
* ``--motion imm``: ``TrackerConfig(motion="imm")`` at its defaults against the default CV.

    python benchmarks/bench_offline.py                    # seeds 1 2 3 (a few minutes)
    python benchmarks/bench_offline.py --quick            # one seed, a 1-minute report flight
    python benchmarks/bench_offline.py --json out.json    # also every figure as JSON (benchmarks/figures.py)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.figures_provenance import provenance  # noqa: E402
from scenarios.catalog import build_scenario  # noqa: E402
from scenarios.metrics import evaluate, range_error_in_band  # noqa: E402
from swarmtrack.analysis.report import write_report  # noqa: E402
from swarmtrack.analysis.smoothing import SmoothingCollector, smoothed_tracks  # noqa: E402
from swarmtrack.io import write_json_atomic  # noqa: E402
from swarmtrack.pipeline import collect_tracks, frames_from_table  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.multi_tracker import MultiDroneTracker  # noqa: E402

BAND_M = (5.7, 7.7)


def row(label: str, value: str, target: str, ok: bool | None) -> None:
    mark = "" if ok is None else ("PASS" if ok else "MISS")
    print(f"  {label:62s} {value:>26s}   target {target:<22s} {mark}")


def run(name: str, seed: int, *, config_kw: dict | None = None, **overrides):
    """Simulate and track at default settings (plus ``config_kw``); returns (scenario, causal
    columns, smoothed columns, rig centre)."""
    s = build_scenario(name, seed=seed, **overrides)
    p = s.meta["params"]
    config = TrackerConfig(**(config_kw or {}))
    tracker = MultiDroneTracker(s.rig, config)
    collector = SmoothingCollector()
    results = []
    for frame in frames_from_table(
        s.rig, s.detections, n_frames=s.meta["n_frames"], fps=p["fps"], dropped=s.meta["dropped_frames"]
    ):
        r = tracker.step(frame)
        collector.add(r)
        results.append(r)
    centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
    return s, collect_tracks(results), smoothed_tracks(collector, accel_std_mps2=config.accel_std_mps2), centre


def bench_smoothing(seeds: list[int], out: dict) -> None:
    print("\n== --smooth: RTS over the default tracker's tracks (its own model: the prior it reported for every step)")
    causal, smooth = [], []
    for seed in seeds:
        s, c, sm, centre = run("swarm-50", seed)
        ec, es = evaluate(s.truth, c, origin_world=centre), evaluate(s.truth, sm, origin_world=centre)
        causal.append(ec.position_rmse_m)
        smooth.append(es.position_rmse_m)
        row(
            f"swarm-50 seed {seed}: position RMSE causal -> smoothed",
            f"{ec.position_rmse_m:.4f} -> {es.position_rmse_m:.4f} m",
            "",
            None,
        )
    ratio = float(np.mean(smooth) / np.mean(causal))
    row(f"swarm-50 mean over seeds {seeds}: smoothed / causal RMSE", f"{ratio:.3f}", "<= 0.5", ratio <= 0.5)
    out["smooth_swarm50"] = {"seeds": seeds, "causal_rmse_m": causal, "smoothed_rmse_m": smooth, "ratio": ratio}
    causal, smooth = [], []
    for seed in seeds:
        s, c, sm, centre = run("seed-airsim", seed, range_m=BAND_M, pixel_sigma_px=2.0)
        ec, es = evaluate(s.truth, c, origin_world=centre), evaluate(s.truth, sm, origin_world=centre)
        causal.append(float(range_error_in_band(ec, *BAND_M)))
        smooth.append(float(range_error_in_band(es, *BAND_M)))
        row(
            f"seed-airsim seed {seed}, sigma 2 px: range error causal -> smoothed",
            f"{causal[-1]:.2f} -> {smooth[-1]:.2f} %",
            "",
            None,
        )
    ratio = float(np.mean(smooth) / np.mean(causal))
    row("seed-airsim 5.7-7.7 m, sigma 2 px: smoothed / causal range error", f"{ratio:.3f}", "<= 0.5", ratio <= 0.5)
    out["smooth_airsim"] = {
        "seeds": seeds,
        "causal_range_error_pct": causal,
        "smoothed_range_error_pct": smooth,
        "ratio": ratio,
    }


def bench_imm(seeds: list[int], out: dict) -> None:
    print("\n== --motion imm against the default CV tracker (both at their defaults)")
    for name, limit in (("maneuver", 0.7), ("swarm-50", 1.05)):
        per_seed = []
        for seed in seeds:
            s, c_cv, _, centre = run(name, seed)
            _, c_imm, _, _ = run(name, seed, config_kw={"motion": "imm"})
            cv, im = evaluate(s.truth, c_cv, origin_world=centre), evaluate(s.truth, c_imm, origin_world=centre)
            better = 1.0 - im.position_rmse_m / cv.position_rmse_m
            ok = im.position_rmse_m <= limit * cv.position_rmse_m and (
                name != "maneuver" or im.num_switches <= cv.num_switches
            )
            row(
                f"{name} seed {seed}: RMSE CV -> IMM (IDSW CV -> IMM)",
                f"{cv.position_rmse_m:.4f} -> {im.position_rmse_m:.4f} ({cv.num_switches}->{im.num_switches})",
                f"RMSE <= {limit:g} x CV" + (", IDSW <= CV" if name == "maneuver" else ""),
                ok,
            )
            per_seed.append(
                {
                    "seed": seed,
                    "cv_rmse_m": cv.position_rmse_m,
                    "imm_rmse_m": im.position_rmse_m,
                    "cv_idsw": int(cv.num_switches),
                    "imm_idsw": int(im.num_switches),
                    "rmse_lower_frac": better,
                }
            )
        out[f"imm_{name.replace('-', '')}"] = per_seed


def bench_report(minutes: float, out: dict) -> None:
    print(f"\n== report on a {minutes:g}-minute swarm-50 flight (with truth; tracking not timed)")
    s, tracks, _, _ = run("swarm-50", 1, duration_s=60.0 * minutes)
    truth = {
        "frame": s.truth.frame,
        "time_s": s.truth.time_s,
        "drone_id": s.truth.drone_id,
        "position": s.truth.position,
        "velocity": s.truth.velocity,
    }
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_report(
            tracks,
            s.rig,
            Path(tmp) / "report",
            truth=truth,
            assets=[{"name": "hq", "position": [0.0, 20.0, 0.0], "radius_m": 5.0}],
        )
        secs = time.perf_counter() - t0
    row(f"write_report, {tracks['frame'].size} track rows", f"{secs:.2f} s", "<= 20 s", secs <= 20.0)
    out["report"] = {"minutes": minutes, "rows": int(tracks["frame"].size), "seconds": secs}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="one seed, a 1-minute report flight")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--json", type=Path, help="also write every figure here (read by benchmarks/figures.py)")
    args = ap.parse_args()
    try:
        os.sched_setaffinity(0, {0})
    except (AttributeError, OSError):
        pass
    seeds = args.seeds[:1] if args.quick else args.seeds
    out: dict = {"benchmark": "bench_offline", "quick": bool(args.quick), "provenance": provenance()}
    bench_smoothing(seeds, out)
    bench_imm(seeds, out)
    bench_report(1.0 if args.quick else 5.0, out)
    if args.json is not None:
        write_json_atomic(args.json, out)


if __name__ == "__main__":
    main()
