"""Every SAPIENT (ASTERIX) sink of a run encodes a frame once and shares the bytes
(``outputs.SapientReports``, ``outputs.Cat062Tracks``): each sink's output equals what the
encoders give a lone sink, and each keeps its own framing, transport and per-consumer state."""

from __future__ import annotations

import socket
from functools import lru_cache

import numpy as np
import pytest

from scenarios.catalog import build_scenario
from swarmtrack.cuas import threat
from swarmtrack.cuas.outputs import AsterixSink, Cat062Tracks, SapientReports, SapientSink, SapientTcpSink
from swarmtrack.cuas.stream import DatagramLink, MessageBuilder
from swarmtrack.geodesy import GeodeticOrigin
from swarmtrack.pipeline import scenario_frames
from tracker.config import TrackerConfig
from tracker.multi_tracker import MultiDroneTracker
from tracker.types import TrackStatus

ORIGIN = GeodeticOrigin(51.5, -1.25, 80.0)
EPOCH_NS = 1_767_225_599_000_000_000


@lru_cache(maxsize=1)
def _results():
    """A short flight then 3 s of empty frames (every track ends): (frames, results, rig, config)."""
    s = build_scenario("swarm-50", seed=1, duration_s=3.0, n_drones=8)
    config = TrackerConfig(pixel_sigma_px=s.meta["params"]["pixel_sigma_px"])
    frames = list(scenario_frames(s))
    fps = s.meta["params"]["fps"]
    frames += [
        type(frames[0])(frame=len(frames) + k, time_s=frames[-1].time_s + (k + 1) / fps, views={}) for k in range(90)
    ]
    tracker = MultiDroneTracker(s.rig, config)
    return frames, [tracker.step(f) for f in frames], s.rig, config


def _builder(rig, config) -> MessageBuilder:
    everywhere = threat.PolygonZone("area", np.array([[-1e4, -1e4], [1e4, -1e4], [1e4, 1e4], [-1e4, 1e4]]), -1e3, 1e4)
    assets = threat.Assets((everywhere, threat.SphereZone("rig", np.zeros(3), 5.0)), 10.0)
    return MessageBuilder(rig, config=config, assets=assets, origin=ORIGIN)


def _sapient_encoder():
    from swarmtrack.cuas.sapient import SapientEncoder

    return SapientEncoder(origin=ORIGIN, epoch_utc_ns=EPOCH_NS, rng=np.random.default_rng(1))


def _alerts(encoder):
    from swarmtrack.cuas.sapient import ZoneAlerts

    return ZoneAlerts(encoder, rng=np.random.default_rng(2))


def _reference_sapient(encoder, alerts, frame) -> bytes:
    """A frame's bytes as one sink with its own encoder writes them: reports, ended, alerts."""
    from swarmtrack.cuas.sapient import frame_bytes

    score = frame.assessment.score if frame.assessment is not None else None
    data = encoder.encode_framed(frame.result, frame.rows, quality=frame.quality, threat_score=score)
    extra = encoder.encode_ended(frame.ended, frame.time_s) + alerts.messages(frame.alerts, frame.result, frame.rows)
    return data + b"".join(map(frame_bytes, extra))


class _Session:
    """Stands in for the SAPIENT session: accepted, records what the sink hands it."""

    def __init__(self, accepted: bool) -> None:
        import threading

        self.accepted = threading.Event()
        if accepted:
            self.accepted.set()
        self.sent: list[bytes] = []
        self.frames_dropped = 0

    def send(self, data: bytes) -> None:
        self.sent.append(bytes(data))

    def close(self) -> None:
        pass


def test_sapient_sinks_encode_a_frame_once_and_write_a_lone_sinks_bytes(tmp_path, monkeypatch):
    pytest.importorskip("sapient_msg")
    frames, results, rig, config = _results()
    builder = _builder(rig, config)
    encoder = _sapient_encoder()
    reports = SapientReports(encoder)
    calls = []
    encode = encoder.encode_framed
    monkeypatch.setattr(encoder, "encode_framed", lambda *a, **k: calls.append(1) or encode(*a, **k))
    paths = [tmp_path / "a.sapient", tmp_path / "b.sapient"]
    files = [SapientSink(f"sapient:{p}", builder, str(p), encoder, reports=reports) for p in paths]
    tcp = SapientTcpSink(
        "sapient-tcp-listen:127.0.0.1:0", builder, encoder, "127.0.0.1", 0, listen=True, reports=reports
    )
    tcp.session.close()
    late = _Session(accepted=False)  # a fusion node that connects at frame 40
    tcp.session = late  # type: ignore[assignment]
    for sink in (*files, tcp):
        sink.alerts = _alerts(encoder)
    ref = _sapient_encoder()
    ref_alerts, tcp_alerts = _alerts(ref), _alerts(encoder)
    expected = b""
    tcp_expected = []
    n_alerts = 0
    for k, (f, r) in enumerate(zip(frames, results)):
        if k == 40:
            late.accepted.set()
        for sink in (*files, tcp):
            sink.log_frame(f, r)
        frame = builder.build(r)
        n_alerts += len(frame.alerts)
        expected += _reference_sapient(ref, ref_alerts, frame)
        if k >= 40:  # the session's alerts follow what it was sent; its reports are the run's
            extra = tcp_alerts.messages(frame.alerts, frame.result, frame.rows)
            tcp_expected.append(reports.frame_bytes(frame) + b"".join(map(_frame, extra)))
    for sink in (*files, tcp):
        sink.close()
    assert n_alerts > 0 and len(frames) > 100
    assert len(calls) == len(frames)  # once per frame for three sinks
    assert paths[0].read_bytes() == paths[1].read_bytes() == expected
    assert late.frames_dropped == 40 and late.sent == tcp_expected


def _frame(message) -> bytes:
    from swarmtrack.cuas.sapient import frame_bytes

    return frame_bytes(message)


def _reference_asterix_blocks(encoder, ended_ids: set[int], frame, max_bytes: int) -> list[bytes]:
    """A frame's CAT062 datablocks as one sink with its own encoder builds them."""
    from swarmtrack.cuas import asterix

    r, rows = frame.result, frame.rows
    records = encoder.encode_records(
        encoder.columns(
            r.time_s,
            r.track_ids[rows],
            r.states[rows],
            r.covariances[rows],
            coasting=r.status[rows] == int(TrackStatus.COASTING),
        )
    )
    ended_ids.difference_update(r.track_ids[rows].tolist())
    ended = [e for e in frame.ended if e.track_id not in ended_ids]
    if ended:
        ended_ids.update(e.track_id for e in ended)
        n = len(ended)
        records += encoder.encode_records(
            encoder.columns(
                r.time_s,
                np.array([e.track_id for e in ended]),
                np.array([e.state for e in ended]),
                np.array([e.covariance for e in ended]),
                coasting=np.ones(n, bool),
                last=np.ones(n, bool),
            )
        )
    return asterix.datablocks(records, max_bytes=max_bytes)


def test_asterix_sinks_pack_a_frame_once_and_keep_their_own_framing_and_first_records(tmp_path, monkeypatch):
    A = pytest.importorskip("swarmtrack.cuas.asterix")
    A._spec()  # skips below when libasterix is missing
    frames, results, rig, config = _results()
    builder = _builder(rig, config)
    source = A.DataSource(25, 113, 4)

    def cat062():
        return A.Cat062Encoder(origin=ORIGIN, source=source, epoch_utc_ns=EPOCH_NS)

    encoder = cat062()
    tracks = Cat062Tracks(encoder)
    packs = []
    columns = encoder.columns  # the reported tracks' columns (``first`` given: TSB is set per consumer)
    monkeypatch.setattr(encoder, "columns", lambda *a, **k: packs.append("first" in k) or columns(*a, **k))
    reader = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    reader.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    reader.bind(("127.0.0.1", 0))
    reader.settimeout(2.0)
    port = reader.getsockname()[1]
    path = tmp_path / "t.ast"
    late_path = tmp_path / "late.ast"
    udp = AsterixSink(
        "asterix:udp", builder, encoder, udp=DatagramLink("asterix:udp", "127.0.0.1", port), tracks=tracks
    )
    file = AsterixSink(f"asterix:{path}", builder, encoder, path=str(path), tracks=tracks)
    late = AsterixSink(f"asterix:{late_path}", builder, encoder, path=str(late_path), tracks=tracks)
    ref_udp, ref_file, ref_late = cat062(), cat062(), cat062()
    ended = [set(), set(), set()]
    want_file, want_late, got_udp, want_udp = b"", b"", [], []
    start = 60  # the late consumer starts with tracks already running: its first records carry TSB
    for k, (f, r) in enumerate(zip(frames, results)):
        for sink in (udp, file) if k < start else (udp, file, late):
            sink.log_frame(f, r)
        frame = builder.build(r)
        blocks = _reference_asterix_blocks(ref_udp, ended[0], frame, A.UDP_MAX_BYTES)
        want_udp += blocks
        got_udp += [reader.recv(65536) for _ in blocks]
        want_file += b"".join(_reference_asterix_blocks(ref_file, ended[1], frame, 65_535))
        if k >= start:
            want_late += b"".join(_reference_asterix_blocks(ref_late, ended[2], frame, 65_535))
    for sink in (udp, file, late):
        sink.close()
    reader.close()
    assert sum(packs) == len(frames)  # once per frame for three sinks
    assert got_udp == want_udp and max(map(len, got_udp)) <= A.UDP_MAX_BYTES
    assert path.read_bytes() == want_file and want_file
    assert late_path.read_bytes() == want_late
    status = _status_octet(want_late, encoder)
    first_frame = builder.build(results[start]).rows.size
    assert first_frame > 0 and np.all(status[:first_frame] & 0x20)  # TSB: its first record of each track
    assert not want_file.endswith(want_late)  # the file, sent those tracks before, has no TSB there


def _status_octet(data: bytes, encoder) -> np.ndarray:
    """I062/080's second octet (SIM TSE TSB ...) of every record of raw CAT062 datablocks."""
    out = []
    while data:
        n = int.from_bytes(data[1:3], "big")
        out.append(np.frombuffer(data[3:n], encoder._dtype)["status"][:, 1])
        data = data[n:]
    return np.concatenate(out)


def test_tracks_csv_converts_the_stream_messages_points_once_and_writes_the_same_text(tmp_path, monkeypatch):
    """tracks.csv's lat/lon/alt come from the conversion the message builder made (the same points,
    in the tracker's order, then sorted by id): one pymap3d call per frame for both, same text."""
    pymap3d = pytest.importorskip("pymap3d")
    import swarmtrack.geodesy as geodesy
    from swarmtrack.io import TracksWriter
    from swarmtrack.io.tracks import FMT_DEGREE, FMT_METRE

    frames, results, rig, config = _results()
    results = [_reversed_rows(r) for r in results]  # the tracker's rows not in id order
    builder = MessageBuilder(rig, config=config, origin=ORIGIN)
    path = tmp_path / "tracks.csv"
    writer = TracksWriter(path, origin=ORIGIN)
    calls = []
    real = geodesy._pymap3d
    monkeypatch.setattr(geodesy, "_pymap3d", lambda: calls.append(1) or real())
    alone = MessageBuilder(rig, config=config, origin=ORIGIN)
    geodesy._RECENT.clear()
    for r in results:
        alone.build(r)
    builder_alone = len(calls)
    calls.clear()
    geodesy._RECENT.clear()
    expected = []
    for r in results:
        builder.build(r)
        writer.write_frame(r)
        keep = np.flatnonzero(r.reported())
        keep = keep[np.argsort(r.track_ids[keep], kind="stable")]
        p = r.states[keep, :3]
        lat, lon, alt = pymap3d.enu2geodetic(p[:, 0], p[:, 1], p[:, 2], ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)
        fmt = f"{FMT_DEGREE},{FMT_DEGREE},{FMT_METRE}"
        expected += [fmt % (a, b, c) for a, b, c in zip(np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt))]
    writer.close()
    assert len(calls) == builder_alone > 100  # tracks.csv adds no conversion
    rows = path.read_text().splitlines()[1:]
    assert len(rows) == len(expected) > 100
    assert [",".join(row.split(",")[-3:]) for row in rows] == expected


def _reversed_rows(result):
    """``result`` with its tracks' rows in reverse order (every per-track array)."""
    import dataclasses

    n = result.track_ids.size
    changes = {
        f.name: getattr(result, f.name)[::-1].copy()
        for f in dataclasses.fields(result)
        if isinstance(getattr(result, f.name), np.ndarray) and getattr(result, f.name).shape[:1] == (n,)
    }
    return dataclasses.replace(result, **changes)
