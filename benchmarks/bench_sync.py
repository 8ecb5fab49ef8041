"""Clock-offset recovery of ``swarmtrack rig sync`` on ``consumer-network`` flights.

Each flight's cameras get clock errors drawn uniformly in +-200 ms (seeded): a camera's
recorded exposure times are ``t_obs - delta_c + 0.25`` (the 0.25 s keeps times positive),
its frames re-assigned to the nearest tick of the common frame clock, so the true
``time_offset_s`` is ``delta_c - 0.25``. The sync sees only the recorded file; its offsets
(on the first camera's clock) are compared with the truth relative to that camera.

Prints per flight the largest offset error (ms) and the time reading the file and estimating
took (wall clock and CPU: the machine may be shared); then the
dev and held-out seed groups separately. Run: ``python benchmarks/bench_sync.py``
(``--dev 1,2,3 --held-out 11,12,13,14,15 --duration 240``; ``--json PATH``: every figure, with the
run's provenance, for ``benchmarks/figures.py``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.figures_provenance import provenance
from geometry.rig import save_rig
from scenarios.random_suite import build_consumer_network
from swarmtrack.calibration.clock_sync import SyncConfig, estimate_clock_offsets
from swarmtrack.calibration.sync_cli import detections_by_camera
from swarmtrack.io import write_detections

SHIFT_S = 0.25


def unsynchronised_flight(
    seed: int, duration_s: float, folder: Path, max_offset_s: float = 0.2, max_drift_ppm: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Write rig.json and detections.csv of a consumer-network flight whose camera clocks are
    off by up to ``max_offset_s`` at mid-flight and run fast or slow by up to ``max_drift_ppm``;
    returns the true ``time_offset_s`` (at mid-flight) and rate (s/s) per camera."""
    rig, _truth, det, _meta = build_consumer_network(seed, {"duration_s": duration_s})
    rng = np.random.default_rng(10_000 + seed)
    delta = rng.uniform(-max_offset_s, max_offset_s, len(rig))
    drift = rng.uniform(-max_drift_ppm, max_drift_ppm, len(rig)) * 1e-6
    tick_hz = max(float(c.fps) for c in rig.cameras if c.fps is not None)
    cam_index = np.array([rig.index(str(c)) for c in det.camera])
    # camera clock t_c = T - delta - r (T - T_mid): T = t_c + delta + r (t_c - t_mid) to first order
    t_mid = 0.5 * float(det.t_obs_s.min() + det.t_obs_s.max())
    true_t = det.t_obs_s
    recorded = true_t - delta[cam_index] - drift[cam_index] * (true_t - t_mid) + SHIFT_S
    frame = np.rint(recorded * tick_hz).astype(np.int64)
    order = np.lexsort((cam_index, frame))
    columns = {
        "frame": frame[order],
        "time_s": frame[order] / tick_hz,
        "camera": det.camera[order],
        "centers_px": det.centers_px[order],
        "sizes_px": det.sizes_px[order],
        "scores": det.scores[order],
        "t_obs_s": recorded[order],
    }
    save_rig(rig, folder / "rig.json")
    write_detections(folder / "detections.csv", columns, rig)
    return delta - SHIFT_S, drift


def run_one(
    seed: int, duration_s: float, config: SyncConfig, max_drift_ppm: float = 0.0
) -> tuple[float, float, float, np.ndarray, np.ndarray]:
    """Max |offset error| (ms), wall and CPU seconds of reading + estimating, per-camera
    offset errors (ms) and rate errors (ppm)."""
    from geometry.rig import load_rig

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        truth, drift = unsynchronised_flight(seed, duration_s, folder, max_drift_ppm=max_drift_ppm)
        rig = load_rig(folder / "rig.json")
        start, cpu = time.perf_counter(), time.process_time()
        times, pixels = detections_by_camera(folder / "detections.csv", rig)
        result = estimate_clock_offsets(rig, times, pixels, reference=0, config=config)
        seconds, cpu_s = time.perf_counter() - start, time.process_time() - cpu
    errors_ms = 1000 * (np.array(result.offsets_s) - (truth - truth[0]))
    rate_errors_ppm = 1e6 * (np.array(result.rates) - (drift - drift[0]))
    return float(np.max(np.abs(errors_ms))), seconds, cpu_s, errors_ms, rate_errors_ppm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dev", default="1,2,3")
    ap.add_argument("--held-out", default="11,12,13,14,15")
    ap.add_argument("--duration", type=float, default=240.0)
    ap.add_argument("--rate", action="store_true", help="also estimate clock rates")
    ap.add_argument("--drift-ppm", type=float, default=0.0, help="clock rates drawn in +-this (ppm)")
    ap.add_argument("--json", type=Path, help="also write every figure here (read by benchmarks/figures.py)")
    args = ap.parse_args()
    out: dict = {
        "benchmark": "bench_sync",
        "quick": False,
        "provenance": provenance(),
        "duration_s": args.duration,
        "max_offset_s": 0.2,
        "rate": bool(args.rate),
        "drift_ppm": args.drift_ppm,
        "target_ms": 2.0,
        "groups": {},
    }
    config = SyncConfig(estimate_rate=args.rate)
    for group, seeds in (("dev", args.dev), ("held-out", args.held_out)):
        worst, secs = [], []
        flights = out["groups"].setdefault(group, [])
        for seed in [int(s) for s in seeds.split(",") if s]:
            err, seconds, cpu_s, per_cam, rate_err = run_one(seed, args.duration, config, args.drift_ppm)
            worst.append(err)
            secs.append(seconds)
            flights.append(
                {
                    "seed": seed,
                    "max_abs_error_ms": err,
                    "errors_ms": per_cam,
                    "rate_errors_ppm": rate_err if args.rate else None,
                    "wall_s": seconds,
                    "cpu_s": cpu_s,
                }
            )
            cams = " ".join(f"{e:+.2f}" for e in per_cam) + " ms"
            if args.rate:
                cams += "; rate errors " + " ".join(f"{e:+.1f}" for e in rate_err) + " ppm"
            print(
                f"{group} seed {seed}: max |error| {err:.2f} ms (per camera {cams}), {seconds:.1f} s wall, {cpu_s:.1f} s CPU"
            )
        if worst:
            print(
                f"{group}: {len(worst)} flights of {args.duration:g} s, max |error| median {np.median(worst):.2f} ms, "
                f"worst {max(worst):.2f} ms, within 2 ms: {sum(w <= 2.0 for w in worst)}/{len(worst)}; "
                f"time median {np.median(secs):.1f} s, worst {max(secs):.1f} s"
            )
    if args.json is not None:
        from swarmtrack.io import write_json_atomic

        write_json_atomic(args.json, out)


if __name__ == "__main__":
    main()
