"""Benchmark of ``--smooth`` against the default causal tracker (issue 16, table row 9).

For each flight the default tracker (``TrackerConfig()``) runs once; its causal tracks and the
tracks ``swarmtrack track --smooth`` would write from the same run are both scored with
``scenarios.metrics.evaluate`` (3D CLEAR-MOT, match <= 1 m). Targets: MOTA and ID switches
with ``--smooth`` no worse than causal on ``maneuver`` seeds 1-3 and on swarm-50; smoothed
position RMSE <= 0.5 of the causal one on swarm-50 (mean over seeds).

The smoother is the filter's own RTS (each result carries the prior of every track,
``FrameResult.predicted_states`` / ``predicted_covariances``); ``--without-prior`` drops those
fields so the smoother rebuilds each step from the reported level and input, as it did before
(the comparison shows what the filter's own model is worth).

    python benchmarks/bench_smoothing.py                  # maneuver 1-3, swarm-50 1-3
    python benchmarks/bench_smoothing.py --quick          # maneuver 1-3, swarm-50 seed 1
    python benchmarks/bench_smoothing.py --json out.json  # also every figure as JSON (with provenance)
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.figures_provenance import provenance  # noqa: E402
from scenarios.catalog import build_scenario  # noqa: E402
from scenarios.metrics import evaluate  # noqa: E402
from swarmtrack.analysis.smoothing import (  # noqa: E402
    MAX_DEPARTURE_SIGMA,
    WARN_DEPARTURE_SIGMA,
    SmoothingCollector,
    smoothed_tracks,
)
from swarmtrack.io import write_json_atomic  # noqa: E402
from swarmtrack.pipeline import collect_tracks, scenario_frames  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.multi_tracker import MultiDroneTracker  # noqa: E402
from tracker.types import FrameResult  # noqa: E402


def _without_prior(r: FrameResult) -> FrameResult:
    """``r`` without the filter's priors: the smoother then rebuilds each step from the level and input."""
    return dataclasses.replace(r, predicted_states=None, predicted_covariances=None)


def track_and_smooth(name: str, seed: int, *, with_prior: bool = True) -> dict:
    """One default-tracker run of ``name``/``seed``: causal and smoothed figures."""
    s = build_scenario(name, seed=seed)
    config = TrackerConfig()
    tracker = MultiDroneTracker(s.rig, config)
    collector = SmoothingCollector()
    results = []
    for frame in scenario_frames(s):
        r = tracker.step(frame)
        collector.add(r if with_prior else _without_prior(r))
        results.append(r)
    centre = np.mean([c.center_world for c in s.rig.cameras], axis=0)
    messages: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        smooth = smoothed_tracks(collector, accel_std_mps2=config.accel_std_mps2, on_warning=messages.append)
    out = {
        "scenario": name,
        "seed": seed,
        "with_prior": with_prior,
        "smoother_warnings": [str(w.message) for w in caught] + messages,
        "held_rows": int(np.sum(smooth["departure_sigma"] > MAX_DEPARTURE_SIGMA)),
        "warned_rows": int(np.sum(smooth["departure_sigma"] > WARN_DEPARTURE_SIGMA)),
        "rows": int(smooth["frame"].size),
    }
    for label, cols in (("causal", collect_tracks(results)), ("smoothed", smooth)):
        e = evaluate(s.truth, cols, origin_world=centre)
        out[label] = {
            "mota": e.mota,
            "idsw": int(e.num_switches),
            "fp": int(e.num_false_positives),
            "fn": int(e.num_misses),
            "idf1": e.idf1,
            "rmse_m": e.position_rmse_m,
        }
    return out


def show(r: dict) -> bool:
    c, s = r["causal"], r["smoothed"]
    ok = s["mota"] >= c["mota"] - 1e-12 and s["idsw"] <= c["idsw"]
    print(
        f"  {r['scenario']:>9s} seed {r['seed']}: MOTA {c['mota']:.4f} -> {s['mota']:.4f}"
        f"  IDSW {c['idsw']} -> {s['idsw']}  FP {c['fp']} -> {s['fp']}  FN {c['fn']} -> {s['fn']}"
        f"  RMSE {c['rmse_m']:.4f} -> {s['rmse_m']:.4f} m ({s['rmse_m'] / c['rmse_m']:.3f})  {'PASS' if ok else 'MISS'}"
        + f"  (held {r['held_rows']} of {r['rows']} rows at {MAX_DEPARTURE_SIGMA:g} sigma,"
        f" {r['warned_rows']} beyond {WARN_DEPARTURE_SIGMA:g})"
    )
    return ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="swarm-50 seed 1 only")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--scenarios", nargs="+", default=["maneuver", "swarm-50"])
    ap.add_argument(
        "--without-prior",
        action="store_true",
        help="drop FrameResult.predicted_states/covariances: the smoother rebuilds each step from the "
        "reported level and acceleration input (the model it used before the filter reported its priors)",
    )
    ap.add_argument("--json", type=Path, help="also write every figure here, with the run's provenance")
    args = ap.parse_args()
    try:
        os.sched_setaffinity(0, {0})
    except (AttributeError, OSError):
        pass
    out: dict = {
        "benchmark": "bench_smoothing",
        "quick": bool(args.quick),
        "provenance": provenance(),
        "with_prior": not args.without_prior,
        "max_departure_sigma": MAX_DEPARTURE_SIGMA,
        "warn_departure_sigma": WARN_DEPARTURE_SIGMA,
        "runs": [],
    }
    source = "the level and input the results report" if args.without_prior else "the filter's own prior of every step"
    print(f"== --smooth against the default causal tracker ({source}): causal -> smoothed")
    for name in args.scenarios:
        seeds = args.seeds[:1] if (args.quick and name == "swarm-50") else args.seeds
        for seed in seeds:
            r = track_and_smooth(name, seed, with_prior=not args.without_prior)
            r["ok"] = show(r)
            out["runs"].append(r)
    out["mota_idsw_ok"] = all(r["ok"] for r in out["runs"])
    swarm = [r for r in out["runs"] if r["scenario"] == "swarm-50"]
    if swarm:
        ratio = float(
            np.mean([r["smoothed"]["rmse_m"] for r in swarm]) / np.mean([r["causal"]["rmse_m"] for r in swarm])
        )
        print(
            f"  swarm-50 smoothed / causal position RMSE (mean over seeds): {ratio:.3f}  target <= 0.5"
            f"  {'PASS' if ratio <= 0.5 else 'MISS'}"
        )
        out["swarm50_rmse_ratio"] = ratio
    if args.json is not None:
        write_json_atomic(args.json, out)


if __name__ == "__main__":
    main()
