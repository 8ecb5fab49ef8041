"""A SAPIENT (BSI Flex 335 v2.0) session with a fusion node over TCP: Registration, its
RegistrationAck, then DetectionReports and Alerts.

The message order is the standard's: on every (re)connection the node sends its
``Registration`` (node type, capabilities, tracking type, the ``track_info`` fields its reports
carry and their error model) and sends nothing else until the fusion node's
``RegistrationAck`` accepts it; a refusal is one warning and a new try after a back-off.
Every message is framed by a 4-byte little-endian length (``sapient.frame_bytes``).

Transport: ``sapient-tcp:HOST:PORT`` connects to the fusion node; ``sapient-tcp-listen:HOST:PORT``
waits for one to connect (one at a time, the next after it leaves). Tracking never waits on
the network: a background thread owns the socket; the tracker hands it each frame's bytes
through a bounded queue. When the fusion node is unreachable, or goes, the session warns
once, retries with back-off (0.5 s doubling to 10 s) and re-registers; reports of frames
while not accepted are dropped (counted), not queued: a late report is a wrong one.
"""

from __future__ import annotations

import queue
import socket
import sys
import threading
import time
from collections.abc import Callable

from swarmtrack import __version__
from swarmtrack.cuas.sapient import HEADER_BYTES, SapientEncoder, frame_bytes
from swarmtrack.cuas.sapient_binding import SapientMessage, location_pb2

ICD_VERSION = "BSI Flex 335 v2.0"
#: the ``track_info`` entries of every report: type -> (units, meaning), declared at registration
TRACK_INFO_FIELDS = {
    "track_id": ("", "swarmtrack track ID, stable for the track's life (object_id is its ULID)"),
    "position_std_enu_m": ("m", "1-sigma east, north, up position errors from the filter covariance"),
    "threat_score": ("", "threat score in [0, 1] against the protected zones (with --assets only)"),
}


def registration_message(encoder: SapientEncoder, *, status_interval_s: float = 1.0) -> SapientMessage:
    """This node's ``Registration``: a camera node (multi-view stereo tracker) reporting tracks
    with re-identification, WGS84 lat/lng (degrees, metres) locations, ENU velocities (m/s),
    1-sigma errors from the covariance, and the ``TRACK_INFO_FIELDS``."""
    from sapient_msg.bsi_flex_335_v2_0 import registration_pb2, velocity_pb2

    R = registration_pb2.Registration
    msg = SapientMessage(node_id=encoder.node_id)
    msg.timestamp.GetCurrentTime()
    reg = msg.registration
    reg.node_definition.add(node_type=R.NODE_TYPE_CAMERA, node_sub_type=["multi-camera 3D tracker"])
    reg.icd_version = ICD_VERSION
    reg.name = "swarmtrack multi-camera drone tracker"
    reg.short_name = "swarmtrack"
    for category, kind, value, units in (
        ("tracking", "type", "3D tracks from calibrated multi-camera triangulation", ""),
        ("tracking", "re_identification", "true", ""),
        ("classification", "class", "UAV", ""),
        ("location", "coordinate_system", "WGS84 latitude/longitude", "degrees, metres"),
        ("velocity", "frame", "ENU", "m/s"),
        ("alerts", "zones", "protected-zone entry and predicted entry", ""),
    ):
        reg.capabilities.add(category=category, type=kind, value=value, units=units)
    status = reg.status_definition
    status.status_interval.units = R.TIME_UNITS_SECONDS
    status.status_interval.value = status_interval_s
    wgs84 = R.LocationType(
        location_units=location_pb2.LOCATION_COORDINATE_SYSTEM_LAT_LNG_DEG_M,
        location_datum=location_pb2.LOCATION_DATUM_WGS84_E,
    )
    status.location_definition.CopyFrom(wgs84)
    mode = reg.mode_definition.add(
        mode_name="default",
        mode_type=R.MODE_TYPE_PERMANENT,
        mode_description="continuous tracking of every drone in the rig's common field of view",
        scan_type=R.SCAN_TYPE_FIXED,
        tracking_type=R.TRACKING_TYPE_TRACK_WITH_RE_ID,
    )
    mode.settle_time.units = R.TIME_UNITS_SECONDS
    mode.settle_time.value = 0.0
    definition = mode.detection_definition.add()
    definition.location_type.CopyFrom(wgs84)
    for kind, (units, _meaning) in TRACK_INFO_FIELDS.items():
        definition.detection_report.add(category=R.DETECTION_REPORT_CATEGORY_TRACK, type=kind, units=units)
    classes = definition.detection_class_definition.add(confidence_definition=R.CONFIDENCE_DEFINITION_SINGLE_CLASS)
    classes.class_definition.add(type="UAV")
    velocity = definition.velocity_type
    velocity.enu_velocity_units.east_north_rate_units = velocity_pb2.SPEED_UNITS_MS
    velocity.enu_velocity_units.up_rate_units = velocity_pb2.SPEED_UNITS_MS
    velocity.location_datum = location_pb2.LOCATION_DATUM_WGS84_E
    error = definition.geometric_error
    error.type = "Standard Deviation"
    error.units = "degrees (x, y), metres (z)"
    error.variation_type = "per report: marginal 1-sigma of the tracking filter's covariance"
    error.performance_value.add(type="confidence", units="", unit_value="0.6827", variation_type="1-sigma")
    reg.config_data.add(manufacturer="swarmtrack project", model="swarmtrack", software_version=__version__)
    return msg


class Backoff:
    """Waits between tries: ``initial_s`` doubling to ``max_s``; ``reset`` after a success."""

    def __init__(self, *, initial_s: float = 0.5, max_s: float = 10.0) -> None:
        self.initial_s, self.max_s, self.delay_s = initial_s, max_s, 0.0

    def next(self) -> float:
        self.delay_s = min(self.max_s, max(self.initial_s, 2.0 * self.delay_s))
        return self.delay_s

    def reset(self) -> None:
        self.delay_s = 0.0


def read_frame(sock: socket.socket) -> SapientMessage | None:
    """One framed message from ``sock``, or None when the peer closed the connection."""
    header = _read_exactly(sock, HEADER_BYTES)
    if header is None:
        return None
    payload = _read_exactly(sock, int.from_bytes(header, "little"))
    if payload is None:
        return None
    message = SapientMessage()
    message.ParseFromString(payload)
    return message


def _read_exactly(sock: socket.socket, n: int) -> bytes | None:
    data = bytearray()
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            return None
        data += chunk
    return bytes(data)


class SapientSession:
    """The connection to a fusion node, run by a background thread.

    Parameters
    ----------
    spec : the ``--stream`` text (for messages).
    host, port : the fusion node (client) or the address to listen on (``listen=True``).
    registration : builds the Registration message (called per connection: fresh timestamp).
    ack_timeout_s : how long to wait for the RegistrationAck before trying again.
    queue_frames : frames held while the link is busy; beyond that the oldest is dropped.
    warn : where the one-line warnings go.
    """

    def __init__(
        self,
        spec: str,
        host: str,
        port: int,
        *,
        registration: Callable[[], SapientMessage],
        listen: bool = False,
        ack_timeout_s: float = 5.0,
        queue_frames: int = 64,
        backoff: Backoff | None = None,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        self.spec, self.host, self.port, self.listen = spec, host, port, listen
        self.registration = registration
        self.ack_timeout_s = ack_timeout_s
        self.backoff = backoff or Backoff()
        self.warn = warn or _stderr_warning
        self.frames: queue.Queue[bytes | None] = queue.Queue(maxsize=queue_frames)
        self.accepted = threading.Event()
        self.stopping = threading.Event()
        self.frames_sent = 0
        self.frames_dropped = 0
        self.registrations = 0
        self._sock: socket.socket | None = None
        self._server: socket.socket | None = None
        self._warned = False
        if listen:
            self._server = socket.create_server((host, port), reuse_port=False)
            self._server.settimeout(0.2)
            self.port = self._server.getsockname()[1]
        self._thread = threading.Thread(target=self._run, name=f"sapient {spec}", daemon=True)
        self._thread.start()

    # -- the tracker's side

    def send(self, data: bytes) -> None:
        """Hand one frame's framed messages to the link (never blocks; dropped when not accepted)."""
        if not data:
            return
        if not self.accepted.is_set():
            self.frames_dropped += 1
            return
        try:
            self.frames.put_nowait(data)
        except queue.Full:
            self.frames_dropped += 1

    def close(self, *, flush_s: float = 2.0) -> None:
        """Send what is queued (for at most ``flush_s``), then close the connection."""
        deadline = time.monotonic() + flush_s
        while self.accepted.is_set() and not self.frames.empty() and time.monotonic() < deadline:
            time.sleep(0.01)
        self.stopping.set()
        try:
            self.frames.put_nowait(None)
        except queue.Full:
            pass
        self._thread.join(timeout=flush_s + 1.0)
        for s in (self._sock, self._server):
            if s is not None:
                s.close()

    # -- the link's side

    def _run(self) -> None:
        while not self.stopping.is_set():
            try:
                sock = self._connect()
                if sock is None:
                    continue
                self._session(sock)
            except OSError as err:
                self._lost(err)
            finally:
                self.accepted.clear()
                if self._sock is not None:
                    self._sock.close()
                    self._sock = None

    def _connect(self) -> socket.socket | None:
        if self.listen:
            assert self._server is not None
            try:
                sock, _ = self._server.accept()
            except TimeoutError:
                return None
        else:
            sock = socket.create_connection((self.host, self.port), timeout=2.0)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        return sock

    def _session(self, sock: socket.socket) -> None:
        sock.settimeout(self.ack_timeout_s)
        sock.sendall(frame_bytes(self.registration()))
        self.registrations += 1
        ack = self._await_ack(sock)
        if ack is None:
            return
        if not ack.acceptance:
            reasons = "; ".join(ack.ack_response_reason) or "no reason given"
            self._lost(None, f"the fusion node refused the registration ({reasons})")
            return
        self.backoff.reset()
        if self._warned:
            self.warn(f"stream {self.spec}: registered with the fusion node again, sending")
            self._warned = False
        # drop what was queued for the previous connection: stale
        while not self.frames.empty():
            self.frames.get_nowait()
        self.accepted.set()
        sock.settimeout(None)
        reader = threading.Thread(target=self._drain, args=(sock,), daemon=True)
        reader.start()
        while True:
            data = self.frames.get()
            if data is None:
                return
            if not data:  # the reader saw the connection end
                self._lost(None, "the fusion node closed the connection")
                return
            sock.sendall(data)
            self.frames_sent += 1

    def _await_ack(self, sock: socket.socket):
        try:
            while True:
                message = read_frame(sock)
                if message is None:
                    self._lost(None, "the fusion node closed the connection before acknowledging")
                    return None
                if message.HasField("registration_ack"):
                    return message.registration_ack
        except TimeoutError:
            self._lost(None, f"no RegistrationAck within {self.ack_timeout_s:g} s")
            return None

    def _drain(self, sock: socket.socket) -> None:
        """Reads what the fusion node sends (tasks, alert acks) so its socket never fills;
        wakes the sender when the connection ends."""
        try:
            while read_frame(sock) is not None:
                pass
        except OSError:
            pass
        self.accepted.clear()
        try:
            self.frames.put_nowait(None if self.stopping.is_set() else b"")
        except queue.Full:
            pass
        if not self.stopping.is_set():
            sock.close()

    def _lost(self, err: OSError | None, why: str | None = None) -> None:
        if self.stopping.is_set():
            return
        reason = why or f"{type(err).__name__}: {getattr(err, 'strerror', None) or err}"
        wait = self.backoff.next()
        if not self._warned:
            self._warned = True
            who = "no fusion node has connected yet" if self.listen and err is None and why is None else reason
            self.warn(
                f"stream {self.spec}: fusion node unreachable ({who}); retrying with back-off "
                f"(first in {wait:g} s), tracking goes on"
            )
        self.stopping.wait(wait)


def _stderr_warning(text: str) -> None:
    sys.stderr.write(f"swarmtrack: warning: {text}\n")
    sys.stderr.flush()
