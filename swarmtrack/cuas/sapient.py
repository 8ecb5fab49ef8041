"""SAPIENT (BSI Flex 335 v2.0) detection reports from tracker output.

Each reported track becomes one ``SapientMessage`` holding a ``DetectionReport``, framed for
a byte stream as the SAPIENT middleware expects: a 4-byte unsigned little-endian length,
then the serialized message. Messages come from the ``sapient-proto`` binding (module
``sapient_msg.bsi_flex_335_v2_0``); docs/stream.md says why that one.

Locations: SAPIENT's ``Location`` is geodetic or UTM only, so world points (x east, y north,
z up, m) are placed on the WGS84 ellipsoid around a configured origin by ``swarmtrack.geodesy``
(pymap3d's exact ENU -> geodetic conversion).

Per-axis errors: the marginal 1-σ of the position covariance along east, north and up
(``sqrt(diag(P_pos))``, correlations dropped), east/north converted to degrees of longitude
and latitude (the units of ``x`` and ``y``) with the radii of curvature at the origin
(``geodesy.metres_per_degree``), up in metres.
"""

from __future__ import annotations

import base64
import math
import time
import uuid
from collections.abc import Iterator
from typing import BinaryIO

import numpy as np

from geometry.errors import InputError
from swarmtrack.cuas.sapient_binding import DetectionReport, SapientMessage, location_pb2, velocity_pb2
from swarmtrack.cuas.sapient_wire import CLASSIFICATION, Columns, wire_frames
from swarmtrack.geodesy import (  # noqa: F401 - re-exported: the SAPIENT API has always offered them
    WGS84_A_M,
    WGS84_E2,
    WGS84_F,
    GeodeticOrigin,
    enu_to_geodetic,
    metres_per_degree,
    parse_origin,
)
from tracker.motion import cv_predicted_position_covariance
from tracker.types import FrameResult, TrackStatus

HEADER_BYTES = 4
_CROCKFORD_CODES = np.frombuffer(b"0123456789ABCDEFGHJKMNPQRSTVWXYZ", dtype=np.uint8)
_ULID_TAIL_SHIFTS = np.arange(30, -1, -5)
_TO_CROCKFORD = bytes.maketrans(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ234567", b"0123456789ABCDEFGHJKMNPQRSTVWXYZ")


# ----------------------------------------------------------------------------- identifiers


_COASTING, _TENTATIVE = int(TrackStatus.COASTING), int(TrackStatus.TENTATIVE)


def ulid_string(value: int) -> str:
    """The 26-character Crockford base-32 text of a 128-bit ULID value.

    26 characters hold 130 bits, the value right-aligned: shifting it left by 6 fills 17
    bytes whose first 26 RFC 4648 base-32 characters are those 130 bits."""
    return base64.b32encode((value << 6).to_bytes(17, "big"))[:26].translate(_TO_CROCKFORD).decode()


def make_ulid(timestamp_ms: int, randomness: int) -> str:
    """ULID from a 48-bit Unix time (ms) and 80 bits of randomness."""
    return ulid_string(((timestamp_ms & (2**48 - 1)) << 80) | (randomness & (2**80 - 1)))


# ----------------------------------------------------------------------------- framing


def frame_bytes(message: SapientMessage) -> bytes:
    """Serialized ``message`` behind its 4-byte little-endian length."""
    payload = message.SerializeToString()
    return len(payload).to_bytes(HEADER_BYTES, "little") + payload


def read_messages(stream: BinaryIO) -> Iterator[SapientMessage]:
    """Framed ``SapientMessage`` values from a binary stream until its end.

    Raises ``InputError`` on a truncated frame (a writer stopped mid-message)."""
    while True:
        header = stream.read(HEADER_BYTES)
        if not header:
            return
        if len(header) < HEADER_BYTES:
            raise InputError("SAPIENT stream: truncated length header")
        size = int.from_bytes(header, "little")
        payload = stream.read(size)
        if len(payload) < size:
            raise InputError(f"SAPIENT stream: frame of {size} bytes truncated at {len(payload)}")
        message = SapientMessage()
        message.ParseFromString(payload)
        yield message


# ----------------------------------------------------------------------------- encoder


class SapientEncoder:
    """Builds one ``SapientMessage``/``DetectionReport`` per track of a frame.

    Parameters
    ----------
    origin : geodetic position of the world origin.
    node_id : this sensor node's UUID (text); a fresh random UUID when omitted.
    prediction_s : how far ahead ``prediction_location`` is (s), with the filter's CV model.
    accel_std_mps2 : the tracker's process noise, for the predicted location's errors of frames without
        per-track levels (``FrameResult.accel_level_mps2``).
    epoch_utc_ns : UTC time (ns since the Unix epoch) of frame time 0; when omitted it is fixed
        at the first frame so that frame's messages carry the current time.
    rng : source of the random parts of the ULIDs (object and report ids).

    ``object_id`` is a ULID fixed per track id for the encoder's life: its time part is the
    encoder's creation time (or ``epoch_utc_ns``), its random part 48 random bits per run followed by the 32-bit track id.
    """

    def __init__(
        self,
        *,
        origin: GeodeticOrigin,
        node_id: str | None = None,
        prediction_s: float = 1.0,
        accel_std_mps2: float = 3.0,
        epoch_utc_ns: int | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        if not (math.isfinite(prediction_s) and prediction_s > 0):
            raise InputError(f"SAPIENT prediction_s: must be finite and > 0, got {prediction_s}")
        self.origin = origin
        self.node_id = (
            str(uuid.UUID(node_id)) if node_id is not None else str(uuid.UUID(int=_bits(rng, 128), version=4))
        )
        self.prediction_s = float(prediction_s)
        self.accel_std_mps2 = float(accel_std_mps2)
        self.epoch_utc_ns = epoch_utc_ns
        rng = rng if rng is not None else np.random.default_rng()
        self._object_salt = _bits(rng, 48)
        self._report_salt = _bits(rng, 48)
        self._reports = 0
        self._object_ids: dict[int, str] = {}
        self._id_time_ms = (epoch_utc_ns if epoch_utc_ns is not None else time.time_ns()) // 1_000_000
        self._m_lat, self._m_lon = metres_per_degree(origin)

    def object_id(self, track_id: int) -> str:
        """The stable ULID of track ``track_id``."""
        text = self._object_ids.get(track_id)
        if text is None:
            text = make_ulid(self._id_time_ms, (self._object_salt << 32) | (int(track_id) & 0xFFFFFFFF))
            self._object_ids[int(track_id)] = text
        return text

    def encode(
        self,
        result: FrameResult,
        rows: np.ndarray,
        *,
        quality: np.ndarray | None = None,
        threat_score: np.ndarray | None = None,
    ) -> list[SapientMessage]:
        """Messages for ``result``'s tracks at indices ``rows`` (K,), with optional per-row
        ``quality`` (K,) in [0, 1] (sent as ``detection_confidence``) and ``threat_score`` (K,)."""
        return list(self._messages(result, rows, quality, threat_score))

    def encode_framed(
        self,
        result: FrameResult,
        rows: np.ndarray,
        *,
        quality: np.ndarray | None = None,
        threat_score: np.ndarray | None = None,
        geodetic: np.ndarray | None = None,
    ) -> bytes:
        """Same as :meth:`encode`, serialized and framed (``frame_bytes``) back to back.

        Writes the protobuf wire format directly (``wire_frames``), several times faster than
        building the messages; the bytes equal ``frame_bytes`` of :meth:`encode`'s messages
        (a test checks it), and parse to equal messages. ``geodetic``: the tracks' (K, 3)
        ``[lat, lon, alt]`` about this encoder's origin when already at hand (the stream frame's)."""
        return wire_frames(self._columns(result, rows, quality, threat_score, geodetic), self.node_id)

    def _columns(
        self,
        result: FrameResult,
        rows: np.ndarray,
        quality: np.ndarray | None,
        threat_score: np.ndarray | None,
        geodetic: np.ndarray | None = None,
    ) -> Columns:
        """The values of the reports of ``result``'s tracks at ``rows``, for both encoders; fixes
        the epoch at the first frame and takes ``len(rows)`` report ids."""
        stamp_ns = self.stamp_ns(float(result.time_s))
        rows = np.asarray(rows, dtype=np.int64)
        states, covs = result.states[rows], result.covariances[rows]
        level = self.accel_std_mps2 if result.accel_level_mps2 is None else result.accel_level_mps2[rows]
        ahead_P = cv_predicted_position_covariance(covs, np.full(rows.size, self.prediction_s), level)
        pred_var = np.diagonal(ahead_P, axis1=1, axis2=2)  # position diagonal of P = FPF' + Q
        sigma = np.sqrt(np.diagonal(covs, axis1=1, axis2=2))
        ids = result.track_ids[rows]
        return Columns(
            stamp_ns=stamp_ns,
            ahead_ns=stamp_ns + int(round(self.prediction_s * 1e9)),
            track_ids=ids.tolist(),
            status=result.status[rows].tolist(),
            here=self._location_columns(states[:, :3], sigma[:, :3], geodetic),
            ahead=self._location_columns(states[:, :3] + self.prediction_s * states[:, 3:], np.sqrt(pred_var)),
            velocity=np.concatenate([states[:, 3:], sigma[:, 3:]], axis=1),
            quality=quality.tolist() if quality is not None else None,
            threat_text=_texts("%.4f", threat_score) if threat_score is not None else None,
            std_text=_texts("%.4f,%.4f,%.4f", sigma[:, :3]),
            report_codes=self._report_codes(stamp_ns, len(ids)),
            object_codes=_ulid_codes(self._id_time_ms, self._object_salt, ids),
        )

    def _messages(
        self, result: FrameResult, rows: np.ndarray, quality: np.ndarray | None, threat_score: np.ndarray | None
    ) -> Iterator[SapientMessage]:
        c = self._columns(result, rows, quality, threat_score)
        here, ahead, velocity = c.here.tolist(), c.ahead.tolist(), c.velocity.tolist()
        stamp_s, stamp_rem = divmod(c.stamp_ns, 1_000_000_000)
        ahead_s, ahead_rem = divmod(c.ahead_ns, 1_000_000_000)
        report_ids = _ulid_texts(c.report_codes)
        for k, tid in enumerate(c.track_ids):
            msg = SapientMessage(node_id=self.node_id)
            msg.timestamp.seconds, msg.timestamp.nanos = stamp_s, stamp_rem  # = FromNanoseconds, cheaper
            report = msg.detection_report
            self._fill_report(report, tid, c.status[k], report_ids[k])
            _fill_location(report.location, here[k])
            _fill_velocity(report.enu_velocity, velocity[k])
            _fill_location(report.prediction_location.location, ahead[k])
            stamp = report.prediction_location.predicted_timestamp
            stamp.seconds, stamp.nanos = ahead_s, ahead_rem
            if c.quality is not None:
                report.detection_confidence = c.quality[k]
            if c.threat_text is not None:
                report.track_info.add(type="threat_score", value=c.threat_text[k])
            report.track_info.add(type="position_std_enu_m", value=c.std_text[k])
            yield msg

    def _location_columns(self, points_m: np.ndarray, sigma_m: np.ndarray, geo: np.ndarray | None = None) -> np.ndarray:
        """(K, 6) ``[lon_deg, lat_deg, alt_m, lon_err_deg, lat_err_deg, alt_err_m]`` (``geo``: the
        points' ``enu_to_geodetic``, when already computed)."""
        geo = enu_to_geodetic(points_m, self.origin) if geo is None else geo
        return np.column_stack(
            [geo[:, 1], geo[:, 0], geo[:, 2], sigma_m[:, 0] / self._m_lon, sigma_m[:, 1] / self._m_lat, sigma_m[:, 2]]
        )

    def _report_codes(self, stamp_ns: int, count: int) -> np.ndarray:
        """(count, 26) ASCII codes of ``count`` consecutive report ULIDs: time + this encoder's
        salt + a running counter, ``make_ulid(stamp_ms, salt << 32 | counter)`` for each."""
        counters = self._reports + 1 + np.arange(count, dtype=np.int64)
        self._reports += count
        return _ulid_codes(stamp_ns // 1_000_000, self._report_salt, counters)

    def _report_ids(self, stamp_ns: int, count: int) -> list[str]:
        """``_report_codes`` as text (a test checks them against ``make_ulid``)."""
        return _ulid_texts(self._report_codes(stamp_ns, count))

    def _fill_report(self, report: DetectionReport, track_id: int, status: int, report_id: str) -> None:
        report.report_id = report_id
        report.object_id = self.object_id(track_id)
        if status == _COASTING:
            report.state = "coasting"
        elif status == _TENTATIVE:
            report.state = "tentative"
        report.classification.add(type=CLASSIFICATION)
        report.track_info.add(type="track_id", value=str(track_id))

    def stamp_ns(self, time_s: float) -> int:
        """UTC ns since the Unix epoch of frame time ``time_s`` (fixes the epoch at the first call
        when none was given)."""
        if self.epoch_utc_ns is None:
            self.epoch_utc_ns = time.time_ns() - int(round(time_s * 1e9))
        return self.epoch_utc_ns + int(round(time_s * 1e9))

    def encode_ended(self, ended, time_s: float) -> list[SapientMessage]:
        """One report per ended track (``stream.EndedTrack``): ``state`` "lost" or "deleted", its last
        location, velocity and errors, timestamped now (frame time ``time_s``)."""
        if not ended:
            return []
        stamp_ns = self.stamp_ns(time_s)
        states = np.array([e.state for e in ended], dtype=float)
        sigma = np.sqrt(np.array([np.diagonal(e.covariance) for e in ended], dtype=float))
        here = self._location_columns(states[:, :3], sigma[:, :3]).tolist()
        velocity = np.concatenate([states[:, 3:], sigma[:, 3:]], axis=1).tolist()
        report_ids = self._report_ids(stamp_ns, len(ended))
        out = []
        for k, e in enumerate(ended):
            msg = SapientMessage(node_id=self.node_id)
            msg.timestamp.FromNanoseconds(stamp_ns)
            report = msg.detection_report
            report.report_id = report_ids[k]
            report.object_id = self.object_id(e.track_id)
            report.state = e.kind
            _fill_location(report.location, here[k])
            _fill_velocity(report.enu_velocity, velocity[k])
            report.classification.add(type=CLASSIFICATION)
            report.track_info.add(type="track_id", value=str(e.track_id))
            out.append(msg)
        return out


class ZoneAlerts:
    """The stream's zone alerts as SAPIENT ``Alert`` messages, one per change.

    A track inside a zone (``entered``/``inside``) is one ACTIVE alert (CRITICAL, HIGH) from its
    entry; a predicted entry is one ACTIVE alert (WARNING, MEDIUM) while predicted. An alert that
    no longer holds (the track left, the prediction changed, the track ended) is sent once more
    with status CLEAR and the same ``alert_id``.
    """

    def __init__(self, encoder: SapientEncoder, *, rng: np.random.Generator | None = None) -> None:
        self.encoder = encoder
        self._salt = _bits(rng, 48)
        self._count = 0
        self.active: dict[tuple[int, str, str], tuple[str, list[float]]] = {}

    def messages(self, alerts: list[dict], result: FrameResult, rows: np.ndarray) -> list[SapientMessage]:
        """Alert messages of one frame from its stream alerts (dicts: track_id, zone, kind, score)."""
        now: dict[tuple[int, str, str], dict] = {}
        for a in alerts:
            kind = "predicted" if a["kind"] == "predicted_entry" else "inside"
            now[(int(a["track_id"]), str(a["zone"]), kind)] = a
        if not now and not self.active:
            return []
        stamp_ns = self.encoder.stamp_ns(float(result.time_s))
        ids = result.track_ids[rows]
        fresh = [key for key in now if key not in self.active]
        where = {}
        if fresh:
            keep = np.isin(ids, [key[0] for key in fresh])
            k_rows = np.asarray(rows)[keep]
            sigma = np.sqrt(np.diagonal(result.covariances[k_rows], axis1=1, axis2=2))[:, :3]
            cols = self.encoder._location_columns(result.states[k_rows, :3], sigma).tolist()
            where = dict(zip(ids[keep].tolist(), cols))
        out = []
        for key in fresh:
            self._count += 1
            alert_id = make_ulid(stamp_ns // 1_000_000, (self._salt << 32) | (self._count & 0xFFFFFFFF))
            self.active[key] = (alert_id, where.get(key[0], []))
            out.append(self._message(key, alert_id, stamp_ns, now[key], active=True))
        for key in [k for k in self.active if k not in now]:
            alert_id, _ = self.active.pop(key)
            out.append(self._message(key, alert_id, stamp_ns, None, active=False))
        return out

    def _message(self, key, alert_id: str, stamp_ns: int, alert: dict | None, *, active: bool) -> SapientMessage:
        from sapient_msg.bsi_flex_335_v2_0 import alert_pb2

        A = alert_pb2.Alert
        track_id, zone, kind = key
        msg = SapientMessage(node_id=self.encoder.node_id)
        msg.timestamp.FromNanoseconds(stamp_ns)
        a = msg.alert
        a.alert_id = alert_id
        a.region_id = zone
        if kind == "inside":
            a.alert_type, a.priority = A.ALERT_TYPE_CRITICAL, A.DISCRETE_PRIORITY_HIGH
            what = f"track {track_id} inside protected zone {zone!r}"
        else:
            a.alert_type, a.priority = A.ALERT_TYPE_WARNING, A.DISCRETE_PRIORITY_MEDIUM
            what = f"track {track_id} predicted to enter protected zone {zone!r}"
        a.status = A.ALERT_STATUS_ACTIVE if active else A.ALERT_STATUS_CLEAR
        a.description = what if active else f"cleared: {what}"
        if alert is not None:
            a.ranking = float(alert.get("score", 0.0))
            if kind == "predicted":
                a.description += f" in {alert['time_to_entry_s']:.1f} s"
        location = self.active.get(key, (None, []))[1] if active else []
        if location:
            _fill_location(a.location, location)
        detection = a.associated_detection.add(node_id=self.encoder.node_id, object_id=self.encoder.object_id(track_id))
        detection.timestamp.FromNanoseconds(stamp_ns)
        return msg


def _texts(fmt: str, values: np.ndarray) -> list[str]:
    """``fmt % tuple(row)`` per row of ``values`` (K,) or (K, m), formatted in one call (``%.4f``
    gives the text of ``f"{v:.4f}"``)."""
    flat = np.asarray(values).ravel().tolist()
    return ((fmt + "\n") * len(values) % tuple(flat)).split("\n")[:-1]


def _ulid_codes(time_ms: int, salt: int, low: np.ndarray) -> np.ndarray:
    """(K, 26) uint8 ASCII of ``make_ulid(time_ms, salt << 32 | (low & 0xFFFFFFFF))`` per ``low``
    (K,) for a 48-bit ``salt``: only the last 7 characters (35 bits) hold ``low``'s bits."""
    tail = ((salt & 0b111) << 32) | (np.asarray(low, dtype=np.int64) & 0xFFFFFFFF)  # bits 34..0
    codes = np.empty((len(tail), 26), dtype=np.uint8)
    codes[:, :19] = np.frombuffer(make_ulid(time_ms, salt << 32)[:19].encode("ascii"), dtype=np.uint8)
    codes[:, 19:] = _CROCKFORD_CODES[(tail[:, None] >> _ULID_TAIL_SHIFTS) & 31]
    return codes


def _ulid_texts(codes: np.ndarray) -> list[str]:
    """The rows of ``_ulid_codes`` as text."""
    text = codes.tobytes().decode("ascii")
    return [text[26 * k : 26 * k + 26] for k in range(len(codes))]


def _fill_location(loc, values: list[float]) -> None:
    loc.x, loc.y, loc.z, loc.x_error, loc.y_error, loc.z_error = values
    loc.coordinate_system = location_pb2.LOCATION_COORDINATE_SYSTEM_LAT_LNG_DEG_M
    loc.datum = location_pb2.LOCATION_DATUM_WGS84_E


def _fill_velocity(vel: velocity_pb2.ENUVelocity, values: list[float]) -> None:
    vel.east_rate, vel.north_rate, vel.up_rate, vel.east_rate_error, vel.north_rate_error, vel.up_rate_error = values


def _bits(rng: np.random.Generator | None, n: int) -> int:
    rng = rng if rng is not None else np.random.default_rng()
    words = rng.integers(0, 2**32, size=(n + 31) // 32, dtype=np.uint64).tolist()
    value = 0
    for w in words:
        value = (value << 32) | int(w)
    return value & ((1 << n) - 1)
