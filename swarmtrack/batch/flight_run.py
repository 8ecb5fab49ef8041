"""One flight of a batch, on whichever worker runs it: skip it when its archived key is current,
else track it (the calls of ``swarmtrack track``), evaluate and report it when asked, and swap
its partition into the archive. Every failure becomes the flight's one-line error.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import socket
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from geometry.errors import InputError
from swarmtrack.archive.store import ArchiveStore
from swarmtrack.archive.tables import METRIC_COLUMNS, events_table, summary_table, tracks_table, write_table
from swarmtrack.archive.urls import locate
from swarmtrack.batch.flights import FlightInputs, FlightSpec, fetched_inputs
from swarmtrack.batch.job import BatchJob, EvalOptions, flight_key, input_hashes


@dataclass(frozen=True)
class FlightOutcome:
    """What became of one flight: ``status`` ok (computed now), skipped (archived result current)
    or failed; ``error`` its one line; ``summary`` the row stored in the archive."""

    flight: str
    status: str
    error: str | None = None
    summary: Mapping[str, Any] = field(default_factory=dict)


class _EventLog:
    """An observer of ``track_frames`` that keeps every lifecycle event."""

    def __init__(self) -> None:
        self.events: list[Any] = []

    def add(self, result: Any) -> None:
        self.events.extend(result.events)


def process_flight(spec: FlightSpec, job: BatchJob, root: str) -> FlightOutcome:
    """Run one flight into the archive at ``root`` (a folder or URL); never raises for a problem
    of the flight. Inputs at URLs are copied to a local temporary folder first."""
    start, cpu_start = time.perf_counter(), time.process_time()
    base: dict[str, Any] = {"version": job.version, "worker": f"{socket.gethostname()}:{os.getpid()}"}
    sources: dict[str, str] = {}
    try:
        store = ArchiveStore(locate(root))
        with fetched_inputs(spec) as inputs:
            sources = inputs.sources
            hashes = input_hashes(inputs.files(), inputs.images)
            settings = job.settings(inputs.kind)
            key = flight_key(hashes, settings, job.version)
            base.update(kind=inputs.kind, settings_json=settings, input_hashes_json=hashes, key=key)
            stored = store.read_summary_row(spec.flight)
            if not job.force and stored is not None and stored.get("status") == "ok" and stored.get("key") == key:
                return FlightOutcome(spec.flight, "skipped", summary=stored)
            with store.staged_partition(spec.flight) as staging:
                row = _track_flight(inputs, job, staging)
                row.update(base, status="ok", finished_utc=_now(), **_elapsed(start, cpu_start))
                write_table(summary_table(row), staging / "summary.parquet")  # last: the flight is complete
        return FlightOutcome(spec.flight, "ok", summary=row)
    except Exception as err:
        message = _named_by_source(one_line_error(err), sources)
        row = dict(base, status="failed", error=message, finished_utc=_now(), **_elapsed(start, cpu_start))
        return FlightOutcome(spec.flight, "failed", message, record_failure(root, spec.flight, row))


def _named_by_source(message: str, sources: Mapping[str, str]) -> str:
    """``message`` with the local copies of URL inputs named by their URLs."""
    for local, url in sorted(sources.items(), key=lambda item: -len(item[0])):
        message = message.replace(local, url)
    return message


def one_line_error(err: BaseException) -> str:
    """The user's line for ``err``: an ``InputError`` as it is, anything else with its type."""
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    if isinstance(err, InputError):
        return text
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def record_failure(root: str, flight: str, row: dict[str, Any]) -> dict[str, Any]:
    """Store a failed flight's summary row (replacing its folder); returns the row.

    A failure to write it is left to the caller's report: the flight is simply absent.
    """
    try:
        with ArchiveStore(locate(root)).staged_partition(flight) as staging:
            write_table(summary_table(row), staging / "summary.parquet")
    except Exception:
        pass
    return row


def _elapsed(start: float, cpu_start: float) -> dict[str, float]:
    """Wall and CPU seconds since ``perf_counter() == start`` and ``process_time() == cpu_start``."""
    return {"wall_s": time.perf_counter() - start, "cpu_s": time.process_time() - cpu_start}


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def _track_flight(inputs: FlightInputs, job: BatchJob, staging: Path) -> dict[str, Any]:
    """Track, evaluate and report one flight into ``staging``; returns the summary figures."""
    from geometry.rig import load_rig
    from swarmtrack.io import TracksWriter, read_tracks, read_truth
    from swarmtrack.pipeline import track_frames

    rig = load_rig(inputs.rig)
    frames = _frames(inputs, job, rig)
    log = _EventLog()
    # the tracks go through tracks.csv as with swarmtrack track: the archive holds its values
    with tempfile.TemporaryDirectory(dir=staging) as tmp:
        csv_path = Path(tmp) / "tracks.csv"
        with TracksWriter(csv_path, with_covariance=True) as writer:
            stats = track_frames(rig, frames, config=job.tracker_for(inputs.kind), writer=writer, observers=[log])
        tracks = read_tracks(csv_path)
    write_table(tracks_table(tracks), staging / "tracks.parquet")
    write_table(events_table(log.events), staging / "events.parquet")
    truth = read_truth(inputs.truth) if inputs.truth is not None else None
    row: dict[str, Any] = {
        "frames": stats.frames,
        "cameras": len(rig.cameras),
        "duration_s": frames.span_s(),
        "tracks": int(np.unique(tracks["track_id"]).size),
        "track_rows": int(tracks["frame"].size),
        "events": len(log.events),
    }
    if truth is not None:
        row["drones"] = int(np.unique(truth["drone_id"]).size)
        if job.evaluate is not None:
            row.update(_metrics(truth, tracks, rig, job.evaluate))
    if job.report:
        from swarmtrack.analysis.report import write_report

        write_report(tracks, rig, staging / "report", truth=truth)
    return row


def _frames(inputs: FlightInputs, job: BatchJob, rig: Any) -> _Timed:
    """The flight's frames as ``swarmtrack track`` reads them (gaps filled), or detected from video."""
    if inputs.detections is not None:
        from swarmtrack.io import read_detections

        return _Timed(read_detections(inputs.detections, rig).frames(rig, fill_gaps=True))
    if job.video_frames is None:
        raise InputError(f"{inputs.rig.parent}: a video flight, and this batch has no detector to run")
    return _Timed(job.video_frames(rig, dict(inputs.videos), dict(inputs.images)))


class _Timed:
    """Frames passed through, remembering the first and last frame time (s)."""

    def __init__(self, frames: Any) -> None:
        self._frames = frames
        self.first_s: float | None = None
        self.last_s: float | None = None

    def __iter__(self) -> Any:
        for fd in self._frames:
            if self.first_s is None:
                self.first_s = float(fd.time_s)
            self.last_s = float(fd.time_s)
            yield fd

    def span_s(self) -> float:
        """Last frame time minus first, s (0 without frames)."""
        if self.first_s is None or self.last_s is None:
            return 0.0
        return self.last_s - self.first_s


def _metrics(truth: Mapping[str, np.ndarray], tracks: Mapping[str, np.ndarray], rig: Any, options: EvalOptions) -> dict:
    """``swarmtrack eval --rig`` figures: ranges from the mean camera centre."""
    from scenarios.metrics import evaluate

    origin = np.mean([c.center_world for c in rig.cameras], axis=0)
    result = evaluate(
        truth, tracks, match_dist_m=options.match_dist_m, origin_world=origin, min_views=options.min_views
    )
    summary = result.summary()
    row: dict[str, Any] = {column: summary.get(key) for key, column in METRIC_COLUMNS.items()}
    row["metrics_json"] = json.dumps(summary, sort_keys=True)
    return row
