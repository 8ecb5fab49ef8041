"""Render a real screenshot of a swarmtrack .rrd recording, headless.

Usage::

    python docs/screenshot.py RECORDING.rrd -o docs/demo_screenshot.png [--frame N | --time-s T]
    python docs/screenshot.py --synthetic -o docs/demo_screenshot.png   # builds a synthetic recording first

It spawns a headless Rerun viewer (``rerun.experimental.ViewerClient``, experimental API of
rerun-sdk 0.41), opens the recording with its default blueprint, moves the time cursor
(default: 80 % of the way through, so trails are full), hides the side panels and saves
the whole viewer as a PNG. Without a GPU it needs a software Vulkan driver:
``apt-get install -y mesa-vulkan-drivers`` (llvmpipe); a shot takes a few seconds.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def synthetic_recording(path: Path, *, n_drones: int = 25, seconds: float = 8.0, fps: float = 30.0) -> Path:
    """A recording of synthetic tracks (benchmarks/bench_rerun.py's generator)."""
    import numpy as np

    sys.path[:0] = [str(REPO), str(REPO / "benchmarks")]
    from bench_rerun import demo_rig, synthetic_frames

    from swarmtrack.rerun import RerunSink

    rig = demo_rig(fps=fps)
    frames = synthetic_frames(
        rig, n_drones=n_drones, n_frames=int(seconds * fps), fps=fps, rng=np.random.default_rng(3)
    )
    with RerunSink(rig, mode="file", path=path) as sink:
        for det, res in frames:
            sink.log_frame(det, res)
    return path


def _wait_loaded(viewer, timeout_s: float) -> object:
    deadline = time.monotonic() + timeout_s
    while True:
        state = viewer.get_state()
        if not state.loading and state.recordings or time.monotonic() > deadline:
            return state
        time.sleep(0.2)


def screenshot(rrd: Path, out: Path, *, frame: int | None, time_s: float | None, port: int, settle_s: float) -> None:
    """Open ``rrd`` in a headless viewer and write the whole viewer to ``out`` (PNG)."""
    from rerun.experimental import ViewerClient

    viewer = ViewerClient.spawn(headless=True, port=port, hide_welcome_screen=True)
    try:
        viewer.open([str(rrd.resolve())])
        state = _wait_loaded(viewer, 30.0)
        if not state.recordings:
            raise SystemExit(f"{rrd}: the viewer loaded no recording")
        timelines = {t.name: t for t in state.recordings[0].timelines}
        if frame is not None:
            viewer.set_time("frame", sequence=frame, play_state="paused")
        elif time_s is not None:
            viewer.set_time("time", duration=time_s, play_state="paused")
        elif "time" in timelines:
            tl = timelines["time"]
            viewer.set_time("time", duration=(tl.start + 0.8 * (tl.end - tl.start)) / 1e9, play_state="paused")
        for command in ("ui.toggle_blueprint_panel", "ui.toggle_selection_panel"):
            viewer.run_command(command)
        viewer.take_screenshot(max_size=480)  # first paint: starts fetching the chunks on screen
        time.sleep(settle_s)  # let chunks arrive and start-up notifications fade
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(viewer.take_screenshot())
    finally:
        viewer.quit()


def main() -> None:
    parser = argparse.ArgumentParser(description="Headless screenshot of a swarmtrack .rrd")
    parser.add_argument("rrd", nargs="?", type=Path, help="recording to render")
    parser.add_argument("-o", "--out", type=Path, default=REPO / "docs" / "demo_screenshot.png")
    parser.add_argument("--synthetic", action="store_true", help="render a synthetic recording (no rrd needed)")
    parser.add_argument("--frame", type=int, help="frame to show")
    parser.add_argument("--time-s", type=float, help="time (s) to show, on the `time` timeline")
    parser.add_argument("--port", type=int, default=9899, help="gRPC port of the spawned viewer")
    parser.add_argument("--settle-s", type=float, default=6.0, help="wait before the final shot")
    args = parser.parse_args()
    if (args.rrd is None) == (not args.synthetic):
        parser.error("give an .rrd path or --synthetic (not both)")
    with tempfile.TemporaryDirectory() as tmp:
        rrd = synthetic_recording(Path(tmp) / "synthetic.rrd") if args.synthetic else args.rrd
        if not rrd.is_file():
            parser.error(f"{rrd}: no such file")
        screenshot(rrd, args.out, frame=args.frame, time_s=args.time_s, port=args.port, settle_s=args.settle_s)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
