"""Latency of the live stream (issue 6): a frame's detections entering the tracker -> its message leaving.

For every frame the clock starts before ``MultiDroneTracker.step`` and stops when a sink's
write/send returns (JSON line to /dev/null, UDP datagrams to a local reader, SAPIENT reports
to /dev/null, a SAPIENT session with a loopback fusion node that acknowledged the Registration,
ASTERIX CAT062 datablocks to a local reader and to /dev/null). The message is built once per
frame and shared by the sinks, as in a run, and so are the SAPIENT reports and the CAT062
records (encoded once per frame per format, ``outputs.SapientReports`` / ``Cat062Tracks``): each
sink's latency is step + build + its own encoding and write, where the first sink of a format
pays that format's encoding and the second only its framing and write. "all outputs at once" is the whole frame: step, build, every sink one after
the other and the tracks.csv row writer (with the geodetic columns), all enabled together, as
``swarmtrack track`` runs them with every output on; the messages carry lat/lon/alt (an
origin is set). Figures are printed, with the targets (median and 99th percentile ≤ 5 ms at 50
drones, ≤ 40 ms at 1000). Run:

    python benchmarks/bench_stream.py                    # swarm-50 (30 s) and lightshow-1000 (10 s)
    python benchmarks/bench_stream.py --quick            # shorter flights
    python benchmarks/bench_stream.py --json out.json    # also every figure as JSON (benchmarks/figures.py)

``--clock cpu`` times with this thread's CPU time (``time.thread_time``) instead of the wall
clock: on a machine shared with other work, wall-clock intervals include the time other
processes held the CPU; the CPU time is what the frame costs this process (the SAPIENT
session's sending thread is not counted: it is off the tracker's path). Wall clock is the
default and the figure the targets are about.

"warm" excludes the first second of a run, while the tracker is still initiating tracks.
The garbage collector runs as it does in the product (``swarmtrack track --stream``, the
``swarmtrack.Tracker`` API): on, untouched. ``--gc-freeze`` is a diagnostic only — it calls
``gc.freeze()`` once the inputs are loaded, which the product never does, to show how much of
the p99 tail is the collector's full passes rather than the code; README figures never come
from it.
"""

from __future__ import annotations

import argparse
import gc
import os
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.figures_provenance import provenance  # noqa: E402
from scenarios.catalog import build_scenario  # noqa: E402
from swarmtrack.cuas import threat  # noqa: E402
from swarmtrack.cuas.asterix import Cat062Encoder, DataSource  # noqa: E402
from swarmtrack.cuas.outputs import (  # noqa: E402
    AsterixSink,
    Cat062Tracks,
    SapientReports,
    SapientSink,
    SapientTcpSink,
)
from swarmtrack.cuas.sapient import (  # noqa: E402
    GeodeticOrigin,
    SapientEncoder,
    frame_bytes,
)
from swarmtrack.cuas.sapient_binding import SapientMessage  # noqa: E402
from swarmtrack.cuas.sapient_session import read_frame  # noqa: E402
from swarmtrack.cuas.stream import DatagramLink, JsonlSink, MessageBuilder, UdpSink  # noqa: E402
from swarmtrack.io import TracksWriter, write_json_atomic  # noqa: E402
from swarmtrack.pipeline import frames_from_table  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.multi_tracker import MultiDroneTracker  # noqa: E402

TARGET_MS = {"swarm-50": 5.0, "lightshow-1000": 40.0}
_now = time.perf_counter  # the clock of the timed loop (--clock)


def _assets(rig) -> threat.Assets:
    centre = np.mean([c.center_world for c in rig.cameras], axis=0)
    square = centre[:2] + np.array([[-30.0, 20.0], [30.0, 20.0], [30.0, 80.0], [-30.0, 80.0]])
    return threat.Assets((threat.SphereZone("rig", centre, 5.0), threat.PolygonZone("apron", square, 0.0, 60.0)), 10.0)


class _Drain(threading.Thread):
    """A UDP reader that keeps the socket empty so sends measure the sender, not a full buffer."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.5)
        self.running = True

    def run(self) -> None:
        while self.running:
            try:
                self.sock.recv(65536)
            except OSError:
                pass


class _FusionNode(threading.Thread):
    """A loopback SAPIENT fusion node: acknowledges the Registration, then reads everything."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]

    def run(self) -> None:
        conn, _ = self.server.accept()
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        try:
            while (msg := read_frame(conn)) is not None:
                if msg.HasField("registration"):
                    ack = SapientMessage(node_id="00000000-0000-4000-8000-000000000000")
                    ack.registration_ack.acceptance = True
                    conn.sendall(frame_bytes(ack))
        except OSError:
            pass


ORIGIN = GeodeticOrigin(51.5, -1.25, 80.0)


def run(name: str, duration_s: float | None, *, with_assets: bool, gc_freeze: bool = False) -> dict[str, np.ndarray]:
    kw = {"duration_s": duration_s} if duration_s else {}
    s = build_scenario(name, seed=1, **kw)
    params = s.meta["params"]
    frames = list(
        frames_from_table(
            s.rig, s.detections, n_frames=s.meta["n_frames"], fps=params["fps"], dropped=s.meta["dropped_frames"]
        )
    )
    config = TrackerConfig(pixel_sigma_px=params["pixel_sigma_px"])
    builder = MessageBuilder(s.rig, config=config, assets=_assets(s.rig) if with_assets else None, origin=ORIGIN)
    drain, drain_ast = _Drain(), _Drain()
    drain.start()
    drain_ast.start()
    port, port_ast = drain.sock.getsockname()[1], drain_ast.sock.getsockname()[1]
    node = _FusionNode()
    node.start()

    # one encoder per format shared by its sinks, as open_stream_sinks opens them: a frame is
    # encoded once per format, each sink adds its own alerts, framing and transport
    sapient = SapientReports(
        SapientEncoder(origin=ORIGIN, accel_std_mps2=config.accel_std_mps2, rng=np.random.default_rng(1))
    )
    cat062 = Cat062Tracks(Cat062Encoder(origin=ORIGIN, source=DataSource(1, 2)))
    tcp = SapientTcpSink(
        f"sapient-tcp:127.0.0.1:{node.port}",
        builder,
        sapient.encoder,
        "127.0.0.1",
        node.port,
        listen=False,
        reports=sapient,
    )
    sinks = {
        "jsonl": JsonlSink("jsonl:/dev/null", builder, os.devnull),
        "udp": UdpSink(f"udp:127.0.0.1:{port}", builder, "127.0.0.1", port),
        "sapient": SapientSink("sapient:/dev/null", builder, os.devnull, sapient.encoder, reports=sapient),
        "sapient-tcp": tcp,
        "asterix-udp": AsterixSink(
            "asterix:udp",
            builder,
            cat062.encoder,
            udp=DatagramLink("asterix:udp", "127.0.0.1", port_ast),
            tracks=cat062,
        ),
        "asterix-file": AsterixSink("asterix:/dev/null", builder, cat062.encoder, path=os.devnull, tracks=cat062),
    }
    writer = TracksWriter(os.devnull, origin=ORIGIN)
    deadline = time.monotonic() + 10.0
    while not tcp.session.accepted.is_set() and time.monotonic() < deadline:
        time.sleep(0.01)
    tracker = MultiDroneTracker(s.rig, config)
    if gc_freeze:  # move everything loaded so far out of the collector's reach (fewer long gen-2 pauses)
        gc.collect()
        gc.freeze()
    out: dict[str, list[float]] = {k: [] for k in ("step", "build", *sinks, "all")}
    for frame in frames:
        t0 = _now()
        result = tracker.step(frame)
        t1 = _now()
        builder.build(result)
        t2 = _now()
        out["step"].append(t1 - t0)
        out["build"].append(t2 - t1)
        for key, sink in sinks.items():
            t3 = _now()
            sink.log_frame(frame, result)
            out[key].append((t2 - t0) + _now() - t3)
        writer.write_frame(result)
        out["all"].append(_now() - t0)
    for sink in sinks.values():
        sink.close()
    writer.close()
    sent = tcp.session.frames_sent
    if sent < len(frames):
        print(
            f"  (the SAPIENT session sent {sent} of {len(frames)} frames, dropped {tcp.session.frames_dropped}: "
            "figures incomplete)"
        )
    drain.running = drain_ast.running = False
    if gc_freeze:
        gc.unfreeze()
    res = {k: np.array(v) * 1e3 for k, v in out.items()}
    res["warm"] = np.array([f.time_s >= 1.0 for f in frames])
    res["tracks"] = np.array([int(result.reported().sum())])
    if not all(sk.enabled for sk in sinks.values()):
        print("  (a sink disabled itself during the run: figures incomplete)")
    return res


def report(name: str, res: dict[str, np.ndarray], label: str) -> dict[str, dict[str, float]]:
    target = TARGET_MS[name]
    warm = res["warm"]
    print(f"{name} ({label}; {warm.size} frames, {res['tracks'][0]} tracks at the end), ms; target ≤ {target:g}")
    print(f"  {'':26s} {'median':>8s} {'p99':>8s} {'warm median':>12s} {'warm p99':>9s}")
    rows = [
        ("tracker step", "step"),
        ("message build", "build"),
        ("-> jsonl line out", "jsonl"),
        ("-> udp datagrams out", "udp"),
        ("-> sapient reports out", "sapient"),
        ("-> sapient session (tcp)", "sapient-tcp"),
        ("-> asterix cat062 udp", "asterix-udp"),
        ("-> asterix cat062 file", "asterix-file"),
        ("all outputs at once", "all"),
    ]
    figures = {}
    for title, key in rows:
        x = res[key]
        med, p99 = float(np.median(x)), float(np.percentile(x, 99))
        wmed, wp99 = float(np.median(x[warm])), float(np.percentile(x[warm], 99))
        flag = "" if key in ("step", "build") else ("  ok" if med <= target and p99 <= target else "  OVER")
        print(f"  {title:26s} {med:8.2f} {p99:8.2f} {wmed:12.2f} {wp99:9.2f}{flag}")
        figures[key] = {"median_ms": med, "p99_ms": p99, "warm_median_ms": wmed, "warm_p99_ms": wp99}
    return figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 s swarm-50, 3 s lightshow-1000")
    ap.add_argument(
        "--gc-freeze",
        action="store_true",
        help="diagnostic: gc.freeze() after loading, before the timed loop (the product never does)",
    )
    ap.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall: time.perf_counter (default, the latency); cpu: this thread's CPU time (a loaded machine)",
    )
    ap.add_argument("--json", type=Path, help="also write every figure here (read by benchmarks/figures.py)")
    args = ap.parse_args()
    global _now
    _now = time.thread_time if args.clock == "cpu" else time.perf_counter
    out: dict = {
        "benchmark": "bench_stream",
        "quick": bool(args.quick),
        "provenance": provenance(),
        "gc": "frozen after loading (diagnostic)" if args.gc_freeze else "as the product runs it",
        "clock": args.clock,
        "runs": [],
    }
    for name, quick_s in (("swarm-50", 5.0), ("lightshow-1000", 3.0)):
        duration = quick_s if args.quick else None
        for with_assets in (False, True):
            label = "with assets: 1 sphere + 1 polygon" if with_assets else "no assets"
            label += ", gc frozen (diagnostic)" if args.gc_freeze else ", gc as in the product"
            label += ", CPU time" if args.clock == "cpu" else ", wall clock"
            figures = report(name, run(name, duration, with_assets=with_assets, gc_freeze=args.gc_freeze), label)
            out["runs"].append({"scenario": name, "assets": with_assets, "figures": figures})
    if args.json is not None:
        write_json_atomic(args.json, out)


if __name__ == "__main__":
    main()
