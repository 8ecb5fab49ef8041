"""The counter-drone stream sinks — SAPIENT to a file or in a TCP session, ASTERIX CAT062 over
UDP or to a file — and the ``--stream`` specs: parsing them and opening every sink of a run on
one shared ``stream.MessageBuilder``."""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from geometry.errors import InputError
from geometry.rig import Rig
from swarmtrack.cuas.stream import (
    ByteOutput,
    DatagramLink,
    JsonlSink,
    MessageBuilder,
    StreamFrame,
    StreamSink,
    UdpSink,
)
from swarmtrack.geodesy import GeodeticOrigin, parse_origin
from swarmtrack.geodesy import require as require_geodesy
from swarmtrack.io.assets import load_assets
from tracker.config import TrackerConfig
from tracker.types import FrameDetections, FrameResult, TrackStatus

_COASTING = int(TrackStatus.COASTING)


class SapientReports:
    """A stream frame's framed SAPIENT DetectionReports (the tracks', then lost/deleted ones),
    encoded once per frame for every SAPIENT sink of a run.

    The sinks of a run are one sensor node: they share one ``sapient.SapientEncoder`` (node id,
    object ids, report ids, epoch), so a frame's reports are the same bytes in each; each sink
    adds its own Alerts (``ZoneAlerts``, which follow what that sink has sent) and transport.
    """

    def __init__(self, encoder) -> None:
        self.encoder = encoder
        self._last: tuple[StreamFrame, bytes] | None = None

    def frame_bytes(self, frame: StreamFrame) -> bytes:
        """The reports of ``frame`` (encoded at the first call for that frame object)."""
        if self._last is not None and self._last[0] is frame:
            return self._last[1]
        data = _report_bytes(self.encoder, frame)
        self._last = (frame, data)
        return data


class SapientSink(StreamSink):
    """``sapient:PATH`` (or ``sapient:-``): length-prefixed SAPIENT messages: DetectionReports, one per
    reported track per frame, a lost/deleted report when a track ends, and zone Alerts (see
    ``swarmtrack.cuas.sapient``; a file has no fusion node, so no Registration).

    ``reports``: the run's shared ``SapientReports`` (of ``encoder``); a private one when omitted."""

    def __init__(self, spec: str, builder: MessageBuilder, target: str, encoder, *, reports=None) -> None:
        super().__init__(spec, builder)
        self.encoder = encoder
        self.reports = reports if reports is not None else SapientReports(encoder)
        self.alerts: Any = None  # a sapient.ZoneAlerts from the first frame
        self.out = ByteOutput(spec, target)

    def _send(self, frame: StreamFrame) -> None:
        if self.alerts is None:
            from swarmtrack.cuas.sapient import ZoneAlerts

            self.alerts = ZoneAlerts(self.encoder)
        self.out.write(_with_alerts(self.reports.frame_bytes(frame), frame, self.alerts))

    def _close(self) -> None:
        self.out.close()

    def _after_disable(self) -> None:
        self.out.detach_stdout()


def sapient_frame_bytes(encoder, frame: StreamFrame, alerts=None) -> bytes:
    """A frame's framed SAPIENT messages: the tracks' DetectionReports, reports with state
    lost/deleted for the tracks that ended, and (given ``alerts``, a ``sapient.ZoneAlerts``) Alerts."""
    return _with_alerts(_report_bytes(encoder, frame), frame, alerts)


def _report_bytes(encoder, frame: StreamFrame) -> bytes:
    from swarmtrack.cuas.sapient import frame_bytes

    score = frame.assessment.score if frame.assessment is not None else None
    geo = frame.geodetic if frame.origin == encoder.origin else None  # computed once per frame
    data = encoder.encode_framed(frame.result, frame.rows, quality=frame.quality, threat_score=score, geodetic=geo)
    ended = encoder.encode_ended(frame.ended, frame.time_s)
    return data + b"".join(map(frame_bytes, ended)) if ended else data


def _with_alerts(data: bytes, frame: StreamFrame, alerts) -> bytes:
    if alerts is None:
        return data
    from swarmtrack.cuas.sapient import frame_bytes

    extra = alerts.messages(frame.alerts, frame.result, frame.rows)
    return data + b"".join(map(frame_bytes, extra)) if extra else data


class SapientTcpSink(StreamSink):
    """``sapient-tcp:HOST:PORT`` (connect to a fusion node) or ``sapient-tcp-listen:HOST:PORT``
    (wait for one): a SAPIENT session (``sapient_session.SapientSession``): Registration, its
    Ack, then each frame's reports and alerts. The network never stops tracking or this sink."""

    def __init__(
        self, spec: str, builder: MessageBuilder, encoder, host: str, port: int, *, listen: bool, reports=None
    ) -> None:
        from swarmtrack.cuas.sapient import ZoneAlerts
        from swarmtrack.cuas.sapient_session import SapientSession, registration_message

        super().__init__(spec, builder)
        self.encoder = encoder
        self.reports = reports if reports is not None else SapientReports(encoder)
        self.alerts = ZoneAlerts(encoder)
        try:
            self.session = SapientSession(
                spec, host, port, registration=lambda: registration_message(encoder), listen=listen
            )
        except OSError as err:  # listen: the address is taken or not ours
            raise InputError(f"{spec}: cannot listen on {host}:{port}: {err.strerror or err}") from None

    def log_frame(self, detections: FrameDetections | None, result: FrameResult) -> None:
        if not self.session.accepted.is_set():  # nobody to send to: no encoding either
            self.session.frames_dropped += 1
            return
        frame = self.builder.build(result)
        self.session.send(_with_alerts(self.reports.frame_bytes(frame), frame, self.alerts))
        self.frames_sent += 1

    def _close(self) -> None:
        self.session.close()


class Cat062Tracks:
    """A stream frame's CAT062 records of its reported tracks, packed once per frame for every
    ASTERIX sink of a run (one ``asterix.Cat062Encoder``: data source, origin, epoch).

    What differs per consumer is which tracks it has been sent before (I062/080 TSB marks a
    track's first record): ``records`` sets TSB from the caller's ``seen`` on a copy."""

    def __init__(self, encoder) -> None:
        self.encoder = encoder
        self._last: tuple[StreamFrame, np.ndarray, list[int]] | None = None

    def records(self, frame: StreamFrame, seen: set[int]) -> list[bytes]:
        """The records of ``frame``'s reported tracks for a consumer that was sent the tracks in
        ``seen`` (updated with these)."""
        if self._last is None or self._last[0] is not frame:
            r, rows, enc = frame.result, frame.rows, self.encoder
            ids = r.track_ids[rows]
            packed = enc.pack(
                enc.columns(
                    r.time_s,
                    ids,
                    r.states[rows],
                    r.covariances[rows],
                    coasting=r.status[rows] == _COASTING,
                    geodetic=frame.geodetic if frame.origin == enc.origin else None,
                    first=np.zeros(ids.size, bool),
                )
            )
            self._last = (frame, packed, ids.tolist())
        _, packed, id_list = self._last
        if not id_list:
            return []
        first = [i not in seen for i in id_list]
        seen.update(id_list)
        return self.encoder.record_bytes(self.encoder.set_first(packed, first) if any(first) else packed)


class AsterixSink(StreamSink):
    """``asterix:udp:HOST:PORT`` or ``asterix:PATH``: CAT062 system tracks (``swarmtrack.cuas.asterix``),
    one record per reported track, plus a last record (TSE) for each track that ended.

    UDP: one datablock of at most 1400 bytes per datagram, the back-off of ``UdpSink`` when
    the consumer is away. A file: the datablocks back to back (the "raw" ASTERIX format),
    flushed per frame. ``tracks``: the run's shared ``Cat062Tracks`` (of ``encoder``); a
    private one when omitted. The sink keeps which tracks it has sent (TSB) and ended (TSE)."""

    def __init__(
        self, spec: str, builder: MessageBuilder, encoder, *, path: str | None = None, udp=None, tracks=None
    ) -> None:
        from swarmtrack.cuas import asterix

        super().__init__(spec, builder)
        self.encoder = encoder
        self.tracks = tracks if tracks is not None else Cat062Tracks(encoder)
        self._asterix = asterix
        self.out = ByteOutput(spec, path) if path is not None else None
        self.udp = udp
        self.max_bytes = asterix.UDP_MAX_BYTES if udp is not None else 65_535
        self._ended_ids: set[int] = set()
        self._seen: set[int] = set()

    def log_frame(self, detections: FrameDetections | None, result: FrameResult) -> None:
        if not self.enabled:
            return
        if self.udp is not None:
            self.udp.send_frame(lambda: self._blocks(self.builder.build(result)))
            self.frames_sent = self.udp.frames_sent
            return
        super().log_frame(detections, result)

    def _blocks(self, frame: StreamFrame) -> list[bytes]:
        r, rows = frame.result, frame.rows
        enc = self.encoder
        records = self.tracks.records(frame, self._seen)
        if self._ended_ids:
            self._ended_ids.difference_update(r.track_ids[rows].tolist())
        ended = [e for e in frame.ended if e.track_id not in self._ended_ids]
        if ended:
            self._ended_ids.update(e.track_id for e in ended)
            n = len(ended)
            records += enc.encode_records(
                enc.columns(
                    r.time_s,
                    np.array([e.track_id for e in ended]),
                    np.array([e.state for e in ended]),
                    np.array([e.covariance for e in ended]),
                    coasting=np.ones(n, bool),
                    last=np.ones(n, bool),
                    seen=self._seen,
                )
            )
        return self._asterix.datablocks(records, max_bytes=self.max_bytes)

    def _send(self, frame: StreamFrame) -> None:
        assert self.out is not None
        self.out.write(b"".join(self._blocks(frame)))

    def _close(self) -> None:
        if self.out is not None:
            self.out.close()
        if self.udp is not None:
            self.udp.close()

    def _after_disable(self) -> None:
        if self.out is not None:
            self.out.detach_stdout()


# ----------------------------------------------------------------------------- specs


STREAM_FORMS = (
    "jsonl:PATH, jsonl:-, udp:HOST:PORT, sapient:PATH, sapient-tcp:HOST:PORT, sapient-tcp-listen:HOST:PORT, "
    "asterix:udp:HOST:PORT, asterix:PATH"
)
_NETWORK_KINDS = ("udp", "sapient-tcp", "sapient-tcp-listen", "asterix-udp")
#: kinds whose messages are geodetic: they need an origin
GEODETIC_KINDS = ("sapient", "sapient-tcp", "sapient-tcp-listen", "asterix-udp", "asterix-file")


def parse_stream_spec(spec: str) -> tuple[str, str, int | None]:
    """``"udp:127.0.0.1:5005"`` -> ``("udp", "127.0.0.1", 5005)``; ``"jsonl:-"`` -> ``("jsonl", "-", None)``;
    ``"asterix:udp:H:P"`` -> ``("asterix-udp", H, P)``, ``"asterix:out.ast"`` -> ``("asterix-file", "out.ast", None)``.

    Raises ``InputError`` naming the spec for an unknown kind, an empty target or a bad port.
    """
    kind, sep, target = spec.partition(":")
    known = ("jsonl", "udp", "sapient", "sapient-tcp", "sapient-tcp-listen", "asterix")
    if not sep or kind not in known or not target:
        raise InputError(f"--stream {spec!r}: expected one of {STREAM_FORMS}")
    if kind == "asterix":
        if target.startswith("udp:"):
            kind, target = "asterix-udp", target[4:]
        else:
            return "asterix-file", target, None
    if kind not in _NETWORK_KINDS:
        return kind, target, None
    host, sep, port_text = target.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    low = 0 if kind == "sapient-tcp-listen" else 1  # listen on port 0: any free port
    if not sep or not host or not low <= port <= 65535:
        form = spec.split(":")[0] + (":udp" if kind == "asterix-udp" else "")
        raise InputError(f"--stream {spec!r}: expected {form}:HOST:PORT with a port in {low}..65535")
    return kind, host, port


def open_stream_sinks(
    specs: Sequence[str],
    rig: Rig,
    *,
    config: TrackerConfig,
    assets_path: str | Path | None = None,
    origin: str | GeodeticOrigin | None = None,
    node_id: str | None = None,
    prediction_s: float = 1.0,
    epoch_utc_ns: int | None = None,
    data_source=None,
) -> list[StreamSink]:
    """Open one sink per ``--stream`` spec, all sharing one ``MessageBuilder``.

    Parameters
    ----------
    specs : see ``STREAM_FORMS``.
    assets_path : ``assets.json``; adds threat figures and alerts to every stream.
    origin : ``"LAT,LON[,ALT]"`` (or a ``GeodeticOrigin``) of the world origin; required by the
        SAPIENT and ASTERIX streams; with it the JSON messages carry each track's ``position_geo``.
    node_id : the SAPIENT node UUID (random per run when omitted).
    prediction_s : look-ahead of SAPIENT's predicted location (s).
    epoch_utc_ns : UTC (ns since the Unix epoch) of frame time 0 for SAPIENT and ASTERIX times;
        when omitted, the wall clock at the first frame.
    data_source : ``asterix.DataSource`` (SAC, SIC, service id); required by ASTERIX streams.

    Raises
    ------
    InputError
        One line naming the spec, the assets file and field, or the origin. Sinks opened
        before the failing one are closed again.
    """
    parsed = [parse_stream_spec(s) for s in specs]
    if sum(1 for _, target, _ in parsed if target == "-") > 1:
        raise InputError("--stream: only one stream can write to stdout ('-')")
    assets = load_assets(assets_path) if assets_path is not None else None
    if node_id is not None:
        try:
            node_id = str(uuid.UUID(node_id))
        except ValueError:
            raise InputError(f"--node-id: must be a UUID, got {node_id!r}") from None
    geo = parse_origin(origin) if isinstance(origin, str) else origin
    geodetic = [s for s, (kind, _, _) in zip(specs, parsed) if kind in GEODETIC_KINDS]
    if geodetic and geo is None:
        raise InputError(
            f"--stream {geodetic[0]}: SAPIENT and ASTERIX locations are geodetic; give --origin LAT,LON[,ALT] "
            "of the world origin (or an origin in rig.json)"
        )
    if any(kind.startswith("asterix") for kind, _, _ in parsed) and data_source is None:
        raise InputError(
            "--stream asterix:...: give --sac-sic SAC,SIC, the data source identifier assigned to this system"
        )
    if geo is not None:
        require_geodesy()
    builder = MessageBuilder(rig, config=config, assets=assets, origin=geo)
    sinks: list[StreamSink] = []
    shared: dict[str, Any] = {}  # one encoder per format: every SAPIENT (ASTERIX) sink is the same node (source)
    try:
        for spec, (kind, target, port) in zip(specs, parsed):
            sinks.append(
                _open_one(
                    spec,
                    kind,
                    target,
                    port,
                    builder,
                    shared,
                    geo,
                    config,
                    node_id,
                    prediction_s,
                    epoch_utc_ns,
                    data_source,
                )
            )
    except InputError:
        for s in sinks:
            s.close()
        raise
    return sinks


def _open_one(
    spec, kind, target, port, builder, shared, geo, config, node_id, prediction_s, epoch_utc_ns, data_source
) -> StreamSink:
    if kind == "jsonl":
        return JsonlSink(spec, builder, target)
    if kind == "udp":
        return UdpSink(spec, builder, target, port)
    if kind.startswith("asterix"):
        if "asterix" not in shared:
            from swarmtrack.cuas.asterix import Cat062Encoder

            shared["asterix"] = Cat062Tracks(Cat062Encoder(origin=geo, source=data_source, epoch_utc_ns=epoch_utc_ns))
        tracks = shared["asterix"]
        if kind == "asterix-udp":
            return AsterixSink(spec, builder, tracks.encoder, udp=DatagramLink(spec, target, port), tracks=tracks)
        return AsterixSink(spec, builder, tracks.encoder, path=target, tracks=tracks)
    if "sapient" not in shared:
        from swarmtrack.cuas.sapient import SapientEncoder

        encoder = SapientEncoder(
            origin=geo,
            node_id=node_id,
            prediction_s=prediction_s,
            accel_std_mps2=config.accel_std_mps2,
            epoch_utc_ns=epoch_utc_ns,
        )
        shared["sapient"] = SapientReports(encoder)
    reports = shared["sapient"]
    if kind == "sapient":
        return SapientSink(spec, builder, target, reports.encoder, reports=reports)
    return SapientTcpSink(
        spec, builder, reports.encoder, target, port, listen=kind == "sapient-tcp-listen", reports=reports
    )
