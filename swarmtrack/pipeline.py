"""The pipeline of ``swarmtrack track``: detections in, tracks.csv (and sinks) out.

The tracker core never sees files or sinks: this module reads frames, steps the
tracker, and hands every result to the writer and to any observers (Rerun, streams).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Iterable, Protocol, Sequence

from geometry.rig import Rig
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import FrameDetections, FrameResult


class FrameSink(Protocol):
    """Anything that observes tracker output frame by frame."""

    def log_frame(self, detections: FrameDetections, result: FrameResult) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class RunStats:
    """What a run did: frames, rows written, tracker-only and total wall time (s)."""

    frames: int
    rows_written: int
    track_ids: int
    tracker_secs: float
    total_secs: float

    @property
    def tracker_fps(self) -> float:
        return self.frames / self.tracker_secs if self.tracker_secs > 0 else float("inf")


class Progress:
    """A one-line progress report on stderr (frames, frames/s), refreshed a few times a second."""

    def __init__(self, total: int | None, *, enabled: bool, label: str = "track") -> None:
        self.total, self.enabled, self.label = total, enabled, label
        self._start = time.perf_counter()
        self._last = 0.0
        self.count = 0

    def advance(self, n: int = 1) -> None:
        self.count += n
        now = time.perf_counter()
        if self.enabled and now - self._last > 0.25:
            self._last = now
            self._print(now)

    def finish(self) -> None:
        if self.enabled:
            self._print(time.perf_counter())
            sys.stderr.write("\n")
            sys.stderr.flush()

    def _print(self, now: float) -> None:
        rate = self.count / max(now - self._start, 1e-9)
        of = f"/{self.total}" if self.total else ""
        pct = f" {100.0 * self.count / self.total:5.1f}%" if self.total else ""
        sys.stderr.write(f"\r{self.label}: frame {self.count}{of}{pct}  {rate:8.1f} frames/s")
        sys.stderr.flush()


def track_frames(
    rig: Rig,
    frames: Iterable[FrameDetections],
    *,
    config: TrackerConfig,
    writer=None,
    sinks: Sequence[FrameSink] = (),
    progress: Progress | None = None,
) -> RunStats:
    """Run the tracker over ``frames``; write each result (``writer.write_frame``) and log it to ``sinks``."""
    start = time.perf_counter()
    tracker = MultiDroneTracker(rig, config, report_measurements=bool(sinks))
    tracker_secs = 0.0
    n_frames = 0
    ids: set[int] = set()
    for frame in frames:
        t0 = time.perf_counter()
        result = tracker.step(frame)
        tracker_secs += time.perf_counter() - t0
        n_frames += 1
        if writer is not None:
            writer.write_frame(result)
        reported = result.reported()
        ids.update(result.track_ids[reported].tolist())
        for sink in sinks:
            sink.log_frame(frame, result)
        if progress is not None:
            progress.advance()
    if progress is not None:
        progress.finish()
    rows = writer.rows_written if writer is not None else 0
    return RunStats(n_frames, rows, len(ids), tracker_secs, time.perf_counter() - start)
