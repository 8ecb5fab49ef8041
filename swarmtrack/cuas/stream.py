"""The live track stream: one message per frame, and the sinks that send it.

A message (``swarmtrack/schema/track_message.schema.json``, docs/stream.md) holds the frame's time
and number, every reported track (id, status, position, velocity, position covariance, age,
time since update, cameras, quality, threat figures when assets are given) and the alerts.
``MessageBuilder`` turns a ``FrameResult`` into a ``StreamFrame``; the sinks (JSON lines to a
file or stdout, UDP datagrams here; SAPIENT and ASTERIX in ``outputs``, which also opens the
``--stream`` specs) observe the pipeline as ``FrameSink``\\ s. ``track_stream`` is the same in
Python: ``for f in track_stream(...)``.

A consumer that goes away (closed pipe, a write error) disables its sink with one line on
stderr; tracking and the other outputs go on. Network consumers may come back: a refused UDP
port (a consumer restarting) backs off and retries, never turns the stream off. Files are
flushed every frame.
"""

from __future__ import annotations

import io
import json
import os
import socket
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, cast

import numpy as np

from geometry.errors import InputError
from geometry.rig import Rig
from swarmtrack.cuas import threat
from swarmtrack.geodesy import GeodeticOrigin, enu_to_geodetic
from tracker.chi_square import chi2_quantile
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import STATUS_NAMES, FrameDetections, FrameResult

SCHEMA_VERSION = "1.0"
SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schema" / "track_message.schema.json"
MAX_DATAGRAM_BYTES = 60_000

try:  # orjson (optional) encodes a 1000-track frame ~10x faster than json; the output is the same JSON
    import orjson as _orjson
except ImportError:  # pragma: no cover - depends on the environment
    _orjson = None  # type: ignore[assignment]


def dumps(obj: object) -> bytes:
    """Compact UTF-8 JSON of ``obj`` (plain dicts, lists, str, int, finite float, None)."""
    if _orjson is not None:
        return _orjson.dumps(obj)
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


_CONSISTENCY_QUANTILE = 0.99


@dataclass(frozen=True)
class EndedTrack:
    """A reported track that ended this frame: ``kind`` "lost" (retired, may be re-acquired under
    its ID) or "deleted" (gone for good); its last reported state (6,), covariance (6, 6) and time (s)."""

    track_id: int
    kind: str
    state: np.ndarray
    covariance: np.ndarray
    last_time_s: float


@dataclass(frozen=True)
class StreamFrame:
    """One frame of the stream.

    Attributes
    ----------
    frame, time_s : the frame number and its time (s).
    tracks : per reported track, the message's track objects (plain dicts, JSON-ready).
    alerts : the frame's zone alerts (dicts; empty without assets).
    result : the tracker's ``FrameResult``.
    rows : (K,) indices into ``result``'s arrays of the tracks in ``tracks``, same order.
    quality : (K,) the tracks' quality figures.
    assessment : the threat figures of those K tracks, or None without assets.
    ended : tracks reported before that ended this frame (lost or deleted), with their last state.
    geodetic : (K, 3) ``[lat_deg, lon_deg, alt_m]`` of the tracks when the builder has an origin.
    origin : that origin.
    """

    frame: int
    time_s: float
    tracks: list[dict]
    alerts: list[dict]
    result: FrameResult
    rows: np.ndarray
    quality: np.ndarray
    assessment: threat.ThreatAssessment | None = None
    ended: tuple[EndedTrack, ...] = ()
    geodetic: np.ndarray | None = None
    origin: GeodeticOrigin | None = None

    def message(self) -> dict:
        """The frame as a schema message (a dict ready for ``json.dumps``)."""
        return {
            "schema_version": SCHEMA_VERSION,
            "frame": self.frame,
            "time_s": self.time_s,
            "tracks": self.tracks,
            "alerts": self.alerts,
        }


def track_quality(result: FrameResult, rows: np.ndarray, *, max_coast_secs: float) -> np.ndarray:
    """Quality figure in [0, 1] of tracks ``rows``: freshness × consistency.

    freshness ``= max(0, 1 − time_since_update_s / max_coast_secs)`` (1 just updated, 0 when
    about to be retired); consistency ``= 1`` when the frame's NIS is within its 99 %
    chi-square quantile (or there was no update), else ``quantile / NIS``.
    """
    fresh = np.clip(1.0 - result.time_since_update_s[rows] / max_coast_secs, 0.0, 1.0)
    dof = result.nis_dof[rows].astype(int)
    nis = result.nis[rows]
    limit = np.array([_nis_limit(d) for d in dof.tolist()]) if dof.size else np.zeros(0)
    bad = (dof > 0) & np.isfinite(nis) & (nis > limit)
    consistency = np.where(bad, limit / np.where(bad, nis, 1.0), 1.0)
    return fresh * consistency


_NIS_LIMITS: dict[int, float] = {}


def _nis_limit(dof: int) -> float:
    if dof not in _NIS_LIMITS:
        _NIS_LIMITS[dof] = chi2_quantile(_CONSISTENCY_QUANTILE, dof) if dof > 0 else np.inf
    return _NIS_LIMITS[dof]


class MessageBuilder:
    """Turns tracker results into ``StreamFrame``\\ s (stateful only for "entered" alerts).

    Sinks of one run share a builder: ``build`` returns the cached frame when called again
    with the same ``FrameResult`` object, so each frame is assessed once.
    """

    def __init__(
        self,
        rig: Rig,
        *,
        config: TrackerConfig,
        assets: threat.Assets | None = None,
        include_tentative: bool = False,
        origin: GeodeticOrigin | None = None,
    ) -> None:
        self.rig_names = tuple(rig.names)
        self.origin = origin
        self._previous: tuple[FrameResult, np.ndarray] | None = None
        self._dormant: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        self.config = config
        self.assets = assets if assets is not None and assets.zones else None
        self.include_tentative = include_tentative
        self._inside: frozenset[tuple[int, str]] = frozenset()
        self._last: tuple[FrameResult, StreamFrame] | None = None
        self._cameras: dict[int, list[str]] = {}

    def build(self, result: FrameResult) -> StreamFrame:
        if self._last is not None and self._last[0] is result:
            return self._last[1]
        keep = np.ones(result.track_ids.shape, bool) if self.include_tentative else result.reported()
        rows = np.flatnonzero(keep)
        quality = track_quality(result, rows, max_coast_secs=self.config.max_coast_secs)
        tracks = self._track_dicts(result, rows, quality)
        alerts: list[dict] = []
        assessment = None
        if self.assets is not None:
            # TrackerConfig resolves accel_std_mps2 (None: the model's default) to a number at construction
            levels = (
                cast(float, self.config.accel_std_mps2)
                if result.accel_level_mps2 is None
                else result.accel_level_mps2[rows]
            )
            assessment = threat.assess(
                result.states[rows], result.covariances[rows], self.assets, accel_std_mps2=levels
            )
            _attach_threat(tracks, assessment)
            alerts, self._inside = threat.zone_alerts(
                result.track_ids[rows], assessment, previously_inside=self._inside
            )
        geodetic = None
        if self.origin is not None:
            geodetic = enu_to_geodetic(result.states[rows, :3], self.origin)
            for track, g in zip(tracks, geodetic.tolist()):
                track["position_geo"] = {"lat_deg": g[0], "lon_deg": g[1], "alt_m": g[2]}
        ended = self._ended(result)
        self._previous = (result, rows)
        frame = StreamFrame(
            int(result.frame),
            float(result.time_s),
            tracks,
            alerts,
            result,
            rows,
            quality,
            assessment,
            ended,
            geodetic,
            self.origin,
        )
        self._last = (result, frame)
        return frame

    def _ended(self, result: FrameResult) -> tuple[EndedTrack, ...]:
        """The reported tracks that this frame's events end (lost, deleted), with their last states."""
        out = []
        for event in result.events:
            if event.kind == "reacquired":
                self._dormant.pop(event.track_id, None)
                continue
            if event.kind not in ("lost", "deleted"):
                continue
            snapshot = self._dormant.pop(event.track_id, None) or self._last_report(event.track_id)
            if snapshot is None:  # never reported (tentative)
                continue
            if event.kind == "lost":
                self._dormant[event.track_id] = snapshot
            out.append(EndedTrack(event.track_id, event.kind, *snapshot))
        return tuple(out)

    def _last_report(self, track_id: int) -> tuple[np.ndarray, np.ndarray, float] | None:
        if self._previous is None:
            return None
        result, rows = self._previous
        hit = np.flatnonzero(result.track_ids[rows] == track_id)
        if hit.size == 0:
            return None
        k = int(rows[hit[0]])
        return result.states[k].copy(), result.covariances[k].copy(), float(result.time_s)

    def _track_dicts(self, result: FrameResult, rows: np.ndarray, quality: np.ndarray) -> list[dict]:
        ids = result.track_ids[rows].tolist()
        status = result.status[rows].tolist()
        pos = result.states[rows, :3].tolist()
        vel = result.states[rows, 3:].tolist()
        cov = result.covariances[rows, :3, :3].tolist()
        age = result.age_s[rows].tolist()
        since = result.time_since_update_s[rows].tolist()
        masks = result.camera_masks[rows].tolist()
        q = quality.tolist()
        return [
            {
                "id": ids[k],
                "status": _STATUS_TEXT[status[k]],
                "position_m": pos[k],
                "velocity_mps": vel[k],
                "position_cov_m2": cov[k],
                "age_s": age[k],
                "time_since_update_s": since[k],
                "cameras": self._camera_names(masks[k]),
                "quality": q[k],
            }
            for k in range(len(ids))
        ]

    def _camera_names(self, mask: int) -> list[str]:
        if mask not in self._cameras:
            self._cameras[mask] = [n for b, n in enumerate(self.rig_names) if mask >> b & 1]
        return list(self._cameras[mask])


_STATUS_TEXT = {int(k): v for k, v in STATUS_NAMES.items()}  # plain ints: no enum call per track


def _attach_threat(tracks: list[dict], a: threat.ThreatAssessment) -> None:
    per_zone = []
    for z, kind in enumerate(a.zone_kinds):
        entry = [t if t != np.inf else None for t in a.entry_time_s[:, z].tolist()]
        if kind == "sphere":
            per_zone.append(
                [
                    {"time_to_entry_s": e, "cpa_m": c, "tcpa_s": t, "cpa_sigma_m": s}
                    for e, c, t, s in zip(
                        entry, a.cpa_m[:, z].tolist(), a.tcpa_s[:, z].tolist(), a.cpa_sigma_m[:, z].tolist()
                    )
                ]
            )
        else:
            per_zone.append([{"time_to_entry_s": e} for e in entry])
    names = a.zone_names
    for track, score, items in zip(tracks, a.score.tolist(), zip(*per_zone)):
        track["threat"] = {"score": score, "zones": dict(zip(names, items))}


def track_stream(
    rig: Rig,
    frames: Iterable[FrameDetections],
    *,
    config: TrackerConfig,
    assets: threat.Assets | None = None,
    include_tentative: bool = False,
) -> Iterator[StreamFrame]:
    """Track ``frames`` live and yield one ``StreamFrame`` per frame.

    >>> for frame in track_stream(rig, frames, config=TrackerConfig()):  # doctest: +SKIP
    ...     consume(frame.tracks, frame.alerts)
    """
    tracker = MultiDroneTracker(rig, config)
    builder = MessageBuilder(rig, config=config, assets=assets, include_tentative=include_tentative)
    for frame in frames:
        yield builder.build(tracker.step(frame))


def encode_json(frame: StreamFrame) -> bytes:
    """One compact JSON line (UTF-8, ending in a newline) for ``frame``."""
    return dumps(frame.message()) + b"\n"


def encode_datagrams(frame: StreamFrame, *, max_bytes: int = MAX_DATAGRAM_BYTES) -> list[bytes]:
    """``frame`` as UDP payloads of at most ``max_bytes`` each (one, unless the frame is big).

    Every payload is a complete message with ``part`` and ``parts`` added; tracks and alerts
    are spread over the parts in order, and the union of the parts is the frame. A single
    track or alert larger than ``max_bytes`` still goes in a part of its own.
    """
    head = dumps({"schema_version": SCHEMA_VERSION, "frame": frame.frame, "time_s": frame.time_s})[:-1]
    items = [("t", dumps(t)) for t in frame.tracks] + [("a", dumps(a)) for a in frame.alerts]
    overhead = len(head) + 64
    groups: list[list[tuple[str, bytes]]] = [[]]
    size = overhead
    for item in items:
        if groups[-1] and size + len(item[1]) + 1 > max_bytes:
            groups.append([])
            size = overhead
        groups[-1].append(item)
        size += len(item[1]) + 1
    n = len(groups)
    out = []
    for i, g in enumerate(groups):
        tracks = b",".join(s for kind, s in g if kind == "t")
        alerts = b",".join(s for kind, s in g if kind == "a")
        out.append(b'%s,"part":%d,"parts":%d,"tracks":[%s],"alerts":[%s]}' % (head, i, n, tracks, alerts))
    return out


# ----------------------------------------------------------------------------- sinks


class StreamSink:
    """Base of the stream sinks: builds (via the shared builder), sends, survives its consumer.

    Subclasses implement ``_send(frame)`` and ``_close()``. Any ``OSError`` while sending
    (``BrokenPipeError``, ``ConnectionRefusedError``, a full disk) disables the sink with one
    line on stderr; later frames are dropped for this sink only.
    """

    wants_measurements = False  # streams do not need the per-frame display points

    def __init__(self, spec: str, builder: MessageBuilder) -> None:
        self.spec = spec
        self.builder = builder
        self.enabled = True
        self.frames_sent = 0

    def log_frame(self, detections: FrameDetections | None, result: FrameResult) -> None:
        if not self.enabled:
            return
        frame = self.builder.build(result)
        try:
            self._send(frame)
        except OSError as err:
            self._disable(err)
            return
        self.frames_sent += 1

    def close(self) -> None:
        try:
            self._close()
        except OSError as err:
            if self.enabled:
                self._disable(err)

    def _disable(self, err: OSError) -> None:
        self.enabled = False
        reasons: dict[type[OSError], str] = {
            BrokenPipeError: "the reader closed the pipe",
            ConnectionRefusedError: "nobody is listening",
        }
        reason = reasons.get(type(err), err.strerror or str(err))
        sys.stderr.write(
            f"swarmtrack: warning: stream {self.spec}: {reason} ({type(err).__name__}); "
            f"this stream is off after {self.frames_sent} frames, tracking goes on\n"
        )
        sys.stderr.flush()
        self._after_disable()

    def _send(self, frame: StreamFrame) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _close(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _after_disable(self) -> None:
        pass


class ByteOutput:
    """A binary destination: a file (owned, closed at the end) or stdout (borrowed)."""

    def __init__(self, spec: str, target: str) -> None:
        self.is_stdout = target == "-"
        if self.is_stdout:
            self.stream: IO[bytes] = getattr(sys.stdout, "buffer", None) or sys.stdout  # type: ignore[assignment]
        else:
            try:
                self.stream = open(target, "wb")
            except OSError as err:
                raise InputError(f"{spec}: cannot open {target}: {err.strerror or err}") from None

    def write(self, data: bytes) -> None:
        self.stream.write(data.decode() if isinstance(self.stream, io.TextIOBase) else data)
        self.stream.flush()

    def close(self) -> None:
        if self.is_stdout:
            self.stream.flush()
        else:
            self.stream.close()

    def detach_stdout(self) -> None:
        """After a broken pipe, point fd 1 at /dev/null so the interpreter's exit flush (and the
        CLI's summary line) do not raise again."""
        if not self.is_stdout:
            return
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass


class JsonlSink(StreamSink):
    """``jsonl:PATH`` or ``jsonl:-``: one JSON line per frame, flushed at once."""

    def __init__(self, spec: str, builder: MessageBuilder, target: str) -> None:
        super().__init__(spec, builder)
        self.out = ByteOutput(spec, target)

    def _send(self, frame: StreamFrame) -> None:
        self.out.write(encode_json(frame))

    def _close(self) -> None:
        self.out.close()

    def _after_disable(self) -> None:
        self.out.detach_stdout()


class Backoff:
    """When a consumer is unreachable: wait ``initial_s``, doubling per failure up to ``max_s``,
    before trying again; ``reset`` after a success. Times are ``clock()`` seconds."""

    def __init__(self, *, initial_s: float = 0.1, max_s: float = 5.0, clock=time.monotonic) -> None:
        self.initial_s, self.max_s, self.clock = initial_s, max_s, clock
        self.delay_s = 0.0
        self.next_try_s = -np.inf

    def ready(self) -> bool:
        return self.clock() >= self.next_try_s

    def failed(self) -> float:
        """Records a failure; returns the wait before the next try (s)."""
        self.delay_s = min(self.max_s, max(self.initial_s, 2.0 * self.delay_s))
        self.next_try_s = self.clock() + self.delay_s
        return self.delay_s

    def reset(self) -> None:
        self.delay_s, self.next_try_s = 0.0, -np.inf


class UdpSink(StreamSink):
    """``udp:HOST:PORT``: the message as UDP datagram(s) (``encode_datagrams``).

    The socket is connected, so the kernel reports an unreachable port (an ICMP "port
    unreachable" comes back as ``ConnectionRefusedError`` on a later send). A consumer that
    restarts must get the stream back: such an error never turns the sink off; it drops frames
    for a back-off (0.1 s doubling to 5 s, by ``clock``) and tries again, with one warning when
    the consumer goes and one line when it is back (``DatagramLink``). A full send buffer drops the frame.
    """

    def __init__(
        self,
        spec: str,
        builder: MessageBuilder,
        host: str,
        port: int,
        *,
        max_bytes: int = MAX_DATAGRAM_BYTES,
        clock=time.monotonic,
    ) -> None:
        super().__init__(spec, builder)
        self.link = DatagramLink(spec, host, port, clock=clock)
        self.max_bytes = max_bytes

    @property
    def frames_dropped(self) -> int:
        return self.link.frames_dropped

    @property
    def unreachable(self) -> bool:
        return self.link.unreachable

    def log_frame(self, detections: FrameDetections | None, result: FrameResult) -> None:
        self.link.send_frame(lambda: encode_datagrams(self.builder.build(result), max_bytes=self.max_bytes))
        self.frames_sent = self.link.frames_sent

    def _close(self) -> None:
        self.link.close()


def _warn(text: str) -> None:
    sys.stderr.write(f"swarmtrack: warning: {text}\n")
    sys.stderr.flush()


class DatagramLink:
    """A connected UDP socket that survives its consumer: the back-off of ``UdpSink`` for any sink
    that sends datagrams."""

    def __init__(self, spec: str, host: str, port: int, *, clock=time.monotonic) -> None:
        try:
            family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
            self.sock = socket.socket(family, kind, proto)
            self.sock.connect(addr)
        except OSError as err:
            raise InputError(f"{spec}: cannot reach {host}:{port}: {err.strerror or err}") from None
        self.sock.setblocking(False)
        self.spec = spec
        self.backoff = Backoff(clock=clock)
        self.unreachable = False
        self.frames_sent = self.frames_dropped = 0
        self._clean_sends = 0

    def send_frame(self, payloads) -> None:
        """Sends the datagrams ``payloads()`` gives (called only when a send is due)."""
        if not self.backoff.ready():
            self.frames_dropped += 1
            return
        try:
            for payload in payloads():
                try:
                    self.sock.send(payload)
                except BlockingIOError:  # full send buffer: this frame is dropped
                    self.frames_dropped += 1
                    break
        except OSError as err:
            self.frames_dropped += 1
            wait_s = self.backoff.failed()
            self._clean_sends = 0
            if not self.unreachable:
                self.unreachable = True
                _warn(
                    f"stream {self.spec}: consumer unreachable ({type(err).__name__}: {err.strerror or err}); "
                    f"retrying with back-off (first in {wait_s:g} s), tracking goes on"
                )
            return
        self.frames_sent += 1
        self._clean_sends += 1
        # connected UDP reports an ICMP error on the send after it: two clean sends in a row
        # mean the consumer is there again
        if self.unreachable and self._clean_sends >= 2:
            self.unreachable = False
            self.backoff.reset()
            _warn(f"stream {self.spec}: consumer reachable again, sending")

    def close(self) -> None:
        self.sock.close()
