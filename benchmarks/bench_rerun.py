"""Benchmark of the Rerun sink: bulk file logging and the per-frame live cost.

Run: ``python benchmarks/bench_rerun.py [--quick] [--json out.json]`` (the JSON feeds
``benchmarks/figures.py``). Prints wall time, file size and
per-frame cost against the quality bars of the Rerun issue:

- 1000 drones, 10 s at 30 fps, to a file: <= 15 s, file <= 200 MB;
- 50 drones, 5 min at 30 fps, to a file: <= 30 s;
- live logging (per-frame ``rr.log``): cost per frame, to compare with tracking time
  (must not slow tracking by more than 20 %).

The frames are synthetic (numpy only): drones on smooth random flights, two cameras with
noisy detections of each drone, lifecycle events, covariances.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.figures_provenance import provenance
from geometry.builders import look_at_camera
from geometry.rig import Rig
from swarmtrack.rerun import RerunSink
from tracker.types import (
    CameraDetections,
    FrameDetections,
    FrameResult,
    TrackEvent,
    TrackStatus,
)


def demo_rig(*, fps: float = 30.0) -> Rig:
    """Two cameras 20 m apart on the ground looking at a point 150 m away, 60 m up."""
    target = (0.0, 150.0, 60.0)
    kw = {"focal_px": 1400.0, "width": 1920, "height": 1080, "fps": fps}
    return Rig(
        (
            look_at_camera("left", (-10.0, 0.0, 1.5), target, **kw),
            look_at_camera("right", (10.0, 0.0, 1.5), target, **kw),
        )
    )


def synthetic_frames(
    rig: Rig, *, n_drones: int, n_frames: int, fps: float, rng: np.random.Generator
) -> Iterator[tuple[FrameDetections, FrameResult]]:
    """Frames of a fake tracker: drone ``i`` is track ``i + 1``; tentative for the first
    5 frames of its life, then confirmed, coasting 10 % of the time; staggered births."""
    center = np.array([0.0, 150.0, 60.0])
    phase = rng.uniform(0, 2 * np.pi, (n_drones, 3))
    amp = rng.uniform(5.0, 40.0, (n_drones, 3))
    omega = rng.uniform(0.05, 0.4, (n_drones, 3))
    birth = rng.integers(0, max(1, n_frames // 10), n_drones)
    base_cov = np.diag([0.3, 0.6, 0.3, 1.0, 1.0, 1.0])
    ids = np.arange(1, n_drones + 1, dtype=np.int64)
    for f in range(n_frames):
        t = f / fps
        alive = birth <= f
        pos = center + amp * np.sin(omega * t + phase)
        vel = amp * omega * np.cos(omega * t + phase)
        m = int(alive.sum())
        age = f - birth[alive]
        coast = rng.random(m) < 0.1
        status = np.where(
            age < 5, TrackStatus.TENTATIVE, np.where(coast, TrackStatus.COASTING, TrackStatus.CONFIRMED)
        ).astype(np.int8)
        states = np.hstack([pos[alive], vel[alive]])
        cov = np.broadcast_to(base_cov, (m, 6, 6)) * rng.uniform(0.5, 2.0, (m, 1, 1))
        events = tuple(TrackEvent(t, f, int(i), "born") for i in ids[alive][age == 0]) + tuple(
            TrackEvent(t, f, int(i), "confirmed") for i in ids[alive][age == 5]
        )
        views, assignments = {}, {}
        for cam in rig.cameras:
            px = cam.project(states[:, :3]) + rng.normal(0, 0.7, (m, 2))
            views[cam.name] = CameraDetections(px, np.full((m, 2), 12.0), rng.uniform(0.3, 1.0, m))
            assignments[cam.name] = np.where(status == TrackStatus.TENTATIVE, -1, ids[alive])
        nis = np.where(coast, np.nan, rng.chisquare(4, m))
        yield (
            FrameDetections(f, t, views),
            FrameResult(
                f,
                t,
                ids[alive],
                status,
                states,
                np.ascontiguousarray(cov),
                age / fps,
                np.where(coast, 1 / fps, 0.0),
                nis,
                np.where(coast, 0, 4),
                np.full(m, 3),
                assignments,
                states[:, :3] + rng.normal(0, 0.2, (m, 3)),
                events,
            ),
        )


def bench_file(rig: Rig, n_drones: int, seconds: float, fps: float, out: Path) -> tuple[float, float]:
    """Seconds spent in the sink (construction to close, frames made beforehand), file MB."""
    frames = list(
        synthetic_frames(rig, n_drones=n_drones, n_frames=int(seconds * fps), fps=fps, rng=np.random.default_rng(0))
    )
    t0 = time.perf_counter()
    sink = RerunSink(rig, mode="file", path=out)
    for det, res in frames:
        sink.log_frame(det, res)
    sink.close()
    return time.perf_counter() - t0, out.stat().st_size / 1e6


def bench_live(
    rig: Rig, n_drones: int, n_frames: int, fps: float, out: Path, *, background: bool
) -> tuple[float, float]:
    """Seconds per ``log_frame`` in the caller with the live strategy (file sink), and
    the seconds ``close`` then waits for the worker to catch up."""
    frames = list(synthetic_frames(rig, n_drones=n_drones, n_frames=n_frames, fps=fps, rng=np.random.default_rng(1)))
    sink = RerunSink(rig, mode="file", path=out, live=True, background=background)
    t0 = time.perf_counter()
    for det, res in frames:
        sink.log_frame(det, res)
    per_frame = (time.perf_counter() - t0) / n_frames
    t1 = time.perf_counter()
    sink.close()
    return per_frame, time.perf_counter() - t1


def scenario_frames(name: str, n_frames: int) -> tuple[Rig, list[FrameDetections]] | None:
    """The detections of a catalogue scenario as frames (None when scenarios is missing)."""
    try:
        from scenarios.catalog import build_scenario
    except ImportError:
        return None
    sc = build_scenario(name, seed=0)
    det = sc.detections
    frame, camera = np.asarray(det.frame), np.asarray(det.camera)
    starts = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
    out = []
    for lo, hi in zip(starts[:n_frames], np.r_[starts[1:], frame.size][:n_frames]):
        views = {}
        for cam in sc.rig.names:
            rows = lo + np.flatnonzero(camera[lo:hi] == cam)
            views[cam] = CameraDetections(det.centers_px[rows], det.sizes_px[rows], det.scores[rows])
        out.append(FrameDetections(int(frame[lo]), float(det.time_s[lo]), views))
    return sc.rig, out


def bench_tracking_overhead(out: Path, n_frames: int) -> dict[str, float]:
    """swarm-50 through the real tracker, without a sink and with each strategy."""
    try:
        from tracker.multi_tracker import MultiDroneTracker
    except ImportError:
        print("tracking overhead: tracker not importable, skipped")
        return {}
    loaded = scenario_frames("swarm-50", n_frames)
    if loaded is None:
        print("tracking overhead: scenarios not importable, skipped")
        return {}
    rig, frames = loaded

    def run(make_sink: object) -> tuple[float, float]:
        tracker = MultiDroneTracker(rig)
        sink = make_sink() if callable(make_sink) else None
        t0 = time.perf_counter()
        for frame in frames:
            result = tracker.step(frame)
            if sink is not None:
                sink.log_frame(frame, result)
        loop = time.perf_counter() - t0
        if sink is not None:
            sink.close()
        return loop, time.perf_counter() - t0

    variants = {
        "offline (file)": lambda: RerunSink(rig, mode="file", path=out),
        "live, worker process": lambda: RerunSink(rig, mode="file", path=out, live=True),
        "live, in-process": lambda: RerunSink(rig, mode="file", path=out, live=True, background=False),
    }
    base = min(run(None)[0] for _ in range(3))
    print(f"swarm-50, {len(frames)} frames, tracker alone: {1e3 * base / len(frames):.2f} ms/frame (best of 3)")
    slowdown = {}
    for name, make in variants.items():
        loop, total = min(run(make) for _ in range(2))
        print(
            f"  + {name:22s}: loop {1e3 * loop / len(frames):5.2f} ms/frame ({100 * (loop - base) / base:+5.0f} %), with close {1e3 * total / len(frames):5.2f} ms/frame"
        )
        slowdown[name] = 100.0 * (loop - base) / base
    return slowdown


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller runs (smoke test)")
    parser.add_argument("--json", type=Path, help="also write every figure here (read by benchmarks/figures.py)")
    args = parser.parse_args()
    figures: dict = {
        "benchmark": "bench_rerun",
        "quick": bool(args.quick),
        "provenance": provenance(),
        "file": [],
        "live": [],
    }
    fps = 30.0
    rig = demo_rig(fps=fps)
    scale = 0.1 if args.quick else 1.0
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        for n, secs, bar_s, bar_mb in ((1000, 10.0, 15.0, 200.0), (50, 300.0, 30.0, None)):
            secs *= scale
            wall, mb = bench_file(rig, n, secs, fps, tmpdir / f"b{n}.rrd")
            ok = wall <= bar_s and (bar_mb is None or mb <= bar_mb)
            mb_bar = f" (bar {bar_mb:.0f} MB)" if bar_mb else ""
            print(
                f"file  {n:5d} drones x {secs:6.1f} s @ {fps:.0f} fps: {wall:6.2f} s (bar {bar_s:.0f} s), {mb:7.1f} MB{mb_bar}  {'PASS' if ok else 'FAIL'}"
            )
            figures["file"].append({"drones": n, "seconds_of_flight": secs, "wall_s": wall, "megabytes": mb})
        for n in (50, 200, 1000):
            for background in (True, False):
                per, drain = bench_live(rig, n, 90, fps, tmpdir / f"live{n}.rrd", background=background)
                where = "worker process" if background else "in-process    "
                print(f"live  {n:5d} drones, {where}: caller {per * 1e3:6.2f} ms/frame, close waited {drain:5.2f} s")
                figures["live"].append(
                    {"drones": n, "worker": background, "caller_ms_per_frame": per * 1e3, "close_wait_s": drain}
                )
        figures["tracking_slowdown_pct"] = bench_tracking_overhead(tmpdir / "track.rrd", 90 if args.quick else 600)
    if args.json is not None:
        from swarmtrack.io import write_json_atomic

        write_json_atomic(args.json, figures)


if __name__ == "__main__":
    main()
