"""Tests of the SAPIENT output: framing, field mapping, identifiers, geodetic placement."""

from __future__ import annotations

import io
import math
import struct
import uuid

import numpy as np
import pytest
from sapient_msg.bsi_flex_335_v2_0 import location_pb2, sapient_message_pb2

from geometry.builders import parallel_stereo_rig
from geometry.errors import InputError
from swarmtrack import sapient
from swarmtrack.stream import MessageBuilder, SapientSink, open_stream_sinks
from tracker.config import TrackerConfig
from tracker.motion import cv_process_noise, cv_transition
from tracker.types import FrameResult, TrackStatus

ORIGIN = sapient.GeodeticOrigin(51.5, -1.25, 80.0)
EPOCH_NS = 1_700_000_000_123_000_000
CROCKFORD = "0123456789ABCDEFGHJKMNPQRSTVWXYZ"


def _rig():
    return parallel_stereo_rig(baseline_m=1.0, focal_px=800.0, width=640, height=480)


def _result(frame: int, time_s: float, ids, rng: np.random.Generator, status=None) -> FrameResult:
    M = len(ids)
    states = np.concatenate([rng.uniform(-150, 150, (M, 3)), rng.uniform(-8, 8, (M, 3))], axis=1)
    A = rng.normal(size=(M, 6, 6)) * 0.3
    covs = A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(6)
    status = np.full(M, TrackStatus.CONFIRMED, np.int8) if status is None else np.asarray(status, np.int8)
    return FrameResult(frame=frame, time_s=time_s, track_ids=np.asarray(ids, np.int64), status=status,
                       states=states, covariances=covs, age_s=np.full(M, 1.0), time_since_update_s=np.zeros(M),
                       nis=np.full(M, 2.0), nis_dof=np.full(M, 4), camera_masks=np.full(M, 3, np.int64))


def _read_frames_independently(data: bytes) -> list:
    """Parse the 4-byte little-endian length framing with struct, decode with the binding."""
    out, pos = [], 0
    while pos < len(data):
        (size,) = struct.unpack_from("<I", data, pos)
        msg = sapient_message_pb2.SapientMessage()
        msg.ParseFromString(data[pos + 4: pos + 4 + size])
        out.append(msg)
        pos += 4 + size
    assert pos == len(data)
    return out


def _ecef(lat_deg, lon_deg, h):
    a, e2 = sapient.WGS84_A_M, sapient.WGS84_E2
    phi, lam = np.radians(lat_deg), np.radians(lon_deg)
    N = a / np.sqrt(1 - e2 * np.sin(phi) ** 2)
    return np.stack([(N + h) * np.cos(phi) * np.cos(lam), (N + h) * np.cos(phi) * np.sin(lam),
                     (N * (1 - e2) + h) * np.sin(phi)], axis=-1)


def _exact_enu_to_geodetic(enu, origin):
    """Independent reference: ENU -> ECEF (rotation about the origin) -> geodetic (iterated)."""
    phi, lam = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    east = np.array([-math.sin(lam), math.cos(lam), 0.0])
    north = np.array([-math.sin(phi) * math.cos(lam), -math.sin(phi) * math.sin(lam), math.cos(phi)])
    up = np.array([math.cos(phi) * math.cos(lam), math.cos(phi) * math.sin(lam), math.sin(phi)])
    X = _ecef(origin.lat_deg, origin.lon_deg, origin.alt_m) + enu @ np.stack([east, north, up])
    a, e2 = sapient.WGS84_A_M, sapient.WGS84_E2
    lon = np.arctan2(X[:, 1], X[:, 0])
    p = np.hypot(X[:, 0], X[:, 1])
    lat = np.arctan2(X[:, 2], p * (1 - e2))
    for _ in range(10):
        N = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - N
        lat = np.arctan2(X[:, 2], p * (1 - e2 * N / (N + h)))
    return np.degrees(lat), np.degrees(lon), h


def test_tangent_plane_matches_the_exact_ellipsoid_near_the_origin():
    rng = np.random.default_rng(2)
    enu = rng.uniform(-200, 200, size=(200, 3))
    got = sapient.enu_to_geodetic(enu, ORIGIN)
    lat, lon, h = _exact_enu_to_geodetic(enu, ORIGIN)
    m_lat, m_lon = sapient.metres_per_degree(ORIGIN)
    assert np.max(np.abs(got[:, 0] - lat)) * m_lat < 0.02
    assert np.max(np.abs(got[:, 1] - lon)) * m_lon < 0.02
    # the flat plane drops the earth's curvature: d^2 / 2R, about 1 cm at 280 m
    assert np.max(np.abs(got[:, 2] - h)) < 0.015


def test_metres_per_degree_agrees_with_a_numerical_derivative():
    d = 1e-6
    a = _ecef(ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)
    m_lat, m_lon = sapient.metres_per_degree(ORIGIN)
    assert np.linalg.norm(_ecef(ORIGIN.lat_deg + d, ORIGIN.lon_deg, ORIGIN.alt_m) - a) / d == pytest.approx(m_lat, rel=1e-6)
    assert np.linalg.norm(_ecef(ORIGIN.lat_deg, ORIGIN.lon_deg + d, ORIGIN.alt_m) - a) / d == pytest.approx(m_lon, rel=1e-6)


def _decode_ulid(text: str) -> int:
    assert len(text) == 26 and set(text) <= set(CROCKFORD)
    value = 0
    for ch in text:
        value = value * 32 + CROCKFORD.index(ch)
    assert value < 2**128
    return value


def test_ulid_layout():
    text = sapient.make_ulid(1_700_000_000_123, 0xABCDEF)
    value = _decode_ulid(text)
    assert value >> 80 == 1_700_000_000_123 and value & (2**80 - 1) == 0xABCDEF


def test_detection_reports_decode_to_the_tracks(tmp_path):
    rng = np.random.default_rng(4)
    config = TrackerConfig(accel_std_mps2=2.0)
    builder = MessageBuilder(_rig(), config=config)
    encoder = sapient.SapientEncoder(origin=ORIGIN, node_id="550e8400-e29b-41d4-a716-446655440000", prediction_s=0.5,
                                     accel_std_mps2=2.0, epoch_utc_ns=EPOCH_NS, rng=np.random.default_rng(1))
    path = tmp_path / "tracks.sapient"
    sink = SapientSink(f"sapient:{path}", builder, str(path), encoder)
    results = [_result(0, 0.0, [3, 5, 8], rng),
               _result(1, 1 / 30, [3, 5, 8, 9], rng, status=[1, 2, 1, 0])]  # 5 coasting, 9 tentative
    for r in results:
        sink.log_frame(None, r)
    sink.close()
    messages = _read_frames_independently(path.read_bytes())
    assert len(messages) == 3 + 3  # tentative tracks are not reported
    m_lat, m_lon = sapient.metres_per_degree(ORIGIN)
    object_ids: dict[int, str] = {}
    report_ids = set()
    k = 0
    for r in results:
        for i in np.flatnonzero(r.status != TrackStatus.TENTATIVE):
            msg = messages[k]
            k += 1
            assert msg.WhichOneof("content") == "detection_report"
            assert msg.node_id == "550e8400-e29b-41d4-a716-446655440000"
            stamp = EPOCH_NS + round(r.time_s * 1e9)
            assert msg.timestamp.ToNanoseconds() == stamp
            rep = msg.detection_report
            tid = int(r.track_ids[i])
            assert object_ids.setdefault(tid, rep.object_id) == rep.object_id
            _decode_ulid(rep.object_id)
            assert _decode_ulid(rep.report_id) >> 80 == stamp // 1_000_000
            report_ids.add(rep.report_id)
            x, P = r.states[i], r.covariances[i]
            lat, lon, h = _exact_enu_to_geodetic(x[None, :3], ORIGIN)
            loc = rep.location
            assert loc.coordinate_system == location_pb2.LOCATION_COORDINATE_SYSTEM_LAT_LNG_DEG_M
            assert loc.datum == location_pb2.LOCATION_DATUM_WGS84_E
            assert (loc.y - lat[0]) * m_lat == pytest.approx(0, abs=0.02)
            assert (loc.x - lon[0]) * m_lon == pytest.approx(0, abs=0.02)
            assert loc.z == pytest.approx(h[0], abs=0.01)
            assert loc.x_error * m_lon == pytest.approx(math.sqrt(P[0, 0]), rel=1e-9)
            assert loc.y_error * m_lat == pytest.approx(math.sqrt(P[1, 1]), rel=1e-9)
            assert loc.z_error == pytest.approx(math.sqrt(P[2, 2]), rel=1e-9)
            v = rep.enu_velocity
            np.testing.assert_allclose([v.east_rate, v.north_rate, v.up_rate], x[3:], rtol=1e-12)
            np.testing.assert_allclose([v.east_rate_error, v.north_rate_error, v.up_rate_error],
                                       np.sqrt(np.diag(P)[3:]), rtol=1e-12)
            pred = rep.prediction_location
            assert pred.predicted_timestamp.ToNanoseconds() == stamp + 500_000_000
            x_pred = x[:3] + 0.5 * x[3:]
            plat, plon, _ = _exact_enu_to_geodetic(x_pred[None], ORIGIN)
            assert (pred.location.y - plat[0]) * m_lat == pytest.approx(0, abs=0.02)
            assert (pred.location.x - plon[0]) * m_lon == pytest.approx(0, abs=0.02)
            F = cv_transition(0.5)
            P_pred = F @ P @ F.T + cv_process_noise(0.5, 2.0)
            assert pred.location.z_error == pytest.approx(math.sqrt(P_pred[2, 2]), rel=1e-9)
            assert pred.location.x_error * m_lon == pytest.approx(math.sqrt(P_pred[0, 0]), rel=1e-9)
            assert [c.type for c in rep.classification] == ["UAV"]
            assert rep.state == ("coasting" if r.status[i] == TrackStatus.COASTING else "")
            info = {t.type: t.value for t in rep.track_info}
            assert info["track_id"] == str(tid)
            assert 0.0 <= rep.detection_confidence <= 1.0
    assert len(set(object_ids.values())) == 3 and len(report_ids) == 6


def test_read_messages_round_trip_and_truncation():
    enc = sapient.SapientEncoder(origin=ORIGIN, epoch_utc_ns=EPOCH_NS, rng=np.random.default_rng(0))
    r = _result(0, 0.0, [1, 2], np.random.default_rng(0))
    data = b"".join(sapient.frame_bytes(m) for m in enc.encode(r, np.arange(2)))
    back = list(sapient.read_messages(io.BytesIO(data)))
    assert [m.detection_report.object_id for m in back] == [enc.object_id(1), enc.object_id(2)]
    uuid.UUID(back[0].node_id)
    with pytest.raises(InputError, match="truncated"):
        list(sapient.read_messages(io.BytesIO(data[:-3])))


def test_object_ids_are_stable_per_track_and_differ_between_runs():
    a = sapient.SapientEncoder(origin=ORIGIN, epoch_utc_ns=EPOCH_NS, rng=np.random.default_rng(1))
    b = sapient.SapientEncoder(origin=ORIGIN, epoch_utc_ns=EPOCH_NS, rng=np.random.default_rng(2))
    assert a.object_id(4) == a.object_id(4) != a.object_id(5)
    assert a.object_id(4) != b.object_id(4)


@pytest.mark.parametrize("text", ["51.5", "a,b", "91,0,0", "51,181", "1,2,3,4", "nan,0"])
def test_bad_origin_is_a_one_line_input_error(text):
    with pytest.raises(InputError, match="origin"):
        sapient.parse_origin(text)


def test_sapient_stream_needs_an_origin(tmp_path):
    with pytest.raises(InputError, match="--origin"):
        open_stream_sinks([f"sapient:{tmp_path / 'x.sapient'}"], _rig(), config=TrackerConfig())
    sinks = open_stream_sinks([f"sapient:{tmp_path / 'x.sapient'}"], _rig(), config=TrackerConfig(), origin="51.5,-1.25,80")
    assert isinstance(sinks[0], SapientSink)
    sinks[0].close()


def test_batched_report_ids_equal_make_ulid_per_message():
    import numpy as np

    from swarmtrack.sapient import SapientEncoder, make_ulid, parse_origin

    enc = SapientEncoder(origin=parse_origin("51.5,-0.1,10"), rng=np.random.default_rng(3))
    start = 0xFFFFFFF0  # crosses the 32-bit counter wrap
    enc._reports = start
    ids = enc._report_ids(1_700_000_000_123_456_789, 40)
    expected = [make_ulid(1_700_000_000_123, (enc._report_salt << 32) | ((start + 1 + k) & 0xFFFFFFFF)) for k in range(40)]
    assert ids == expected and len(set(ids)) == 40
