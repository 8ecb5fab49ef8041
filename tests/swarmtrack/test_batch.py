"""swarmtrack batch: the same tracks as swarmtrack track, Dask workers bit-identical to a serial
run, reruns that skip unchanged flights, failures isolated per flight, bad input one line exit 2."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed", reason="the batch extra: pip install '.[batch]' (the test extra includes it)")
import pyarrow.parquet as pq

from swarmtrack import __version__
from swarmtrack.archive import layout
from swarmtrack.batch.flights import discover
from swarmtrack.batch.job import BatchJob
from swarmtrack.batch.runner import run_batch
from swarmtrack.cli import main
from swarmtrack.cli.simulate import simulate
from swarmtrack.io import read_tracks
from tracker.config import TrackerConfig


def _flights(root: Path, durations_s: list[float], *, drones: int = 3) -> Path:
    for k, duration in enumerate(durations_s):
        simulate("swarm-50", 11 + k, {"n_drones": drones, "duration_s": duration}, root / f"f{k}")
    return root


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> Path:
    return _flights(tmp_path_factory.mktemp("flights"), [2.0, 3.0, 2.5])


def _job(**kw) -> BatchJob:
    return BatchJob(tracker=TrackerConfig(), version=__version__, **kw)


def _tracks(archive: Path, flight: str):
    return pq.read_table(layout.table_path(archive, flight, "tracks"))


def _summary(archive: Path, flight: str) -> dict:
    return pq.read_table(layout.table_path(archive, flight, "summary")).to_pylist()[0]


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_archive_holds_exactly_what_swarmtrack_track_writes(flights: Path, tmp_path: Path) -> None:
    archive = tmp_path / "archive"
    assert main(["batch", str(flights / "f1"), "--out", str(archive), "--serial", "--progress", "off"]) == 0
    csv = tmp_path / "tracks.csv"
    f1 = flights / "f1"
    args = ["track", "--rig", str(f1 / "rig.json"), "--detections", str(f1 / "detections.csv"), "--out", str(csv)]
    assert main([*args, "--progress", "off"]) == 0
    want = read_tracks(csv)
    got = _tracks(archive, "f1").to_pydict()
    order = np.lexsort((want["frame"], want["track_id"]))  # the archive sorts by (track_id, frame)
    assert want["frame"].size > 50
    np.testing.assert_array_equal(np.asarray(got["frame"]), want["frame"][order])
    np.testing.assert_array_equal(np.asarray(got["track_id"]), want["track_id"][order])
    for k, name in enumerate(("x", "y", "z")):
        np.testing.assert_array_equal(np.array([float(v) for v in got[name]]), want["position"][order, k])
    np.testing.assert_array_equal(np.asarray(got["var_x"]), want["covariance"][order, 0, 0])
    np.testing.assert_array_equal(np.asarray(got["status"]), want["status"][order])
    summary = _summary(archive, "f1")
    assert summary["status"] == "ok" and summary["drones"] == 3 and summary["mota"] is not None
    assert summary["track_rows"] == want["frame"].size
    assert abs(summary["duration_s"] - 3.0) < 0.1  # 3 s at 30 fps: last frame at 89/30 s


def test_two_dask_workers_give_bit_identical_tracks_to_a_serial_run(flights: Path, tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    specs = discover([flights])
    run_batch(specs, _job(), tmp_path / "serial", scheduler="serial")
    # in-process workers keep this test fast; the slow test below runs worker processes
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            outcomes = run_batch(specs, _job(), tmp_path / "dask", client=client)
    assert [o.status for o in outcomes] == ["ok"] * 3
    workers = {o.summary["worker"] for o in outcomes}
    assert len(workers) >= 1
    for spec in specs:
        serial, dask = _tracks(tmp_path / "serial", spec.flight), _tracks(tmp_path / "dask", spec.flight)
        assert serial.num_rows > 0 and serial.equals(dask)
        events = [pq.read_table(layout.table_path(tmp_path / d, spec.flight, "events")) for d in ("serial", "dask")]
        assert events[0].equals(events[1])
        assert _summary(tmp_path / "serial", spec.flight)["key"] == _summary(tmp_path / "dask", spec.flight)["key"]


def test_a_rerun_skips_unchanged_flights_and_redoes_changed_ones(flights: Path, tmp_path: Path, capsys) -> None:
    src = _copy(flights, tmp_path / "flights")
    archive = tmp_path / "archive"
    base = ["batch", str(src), "--out", str(archive), "--serial", "--progress", "off"]
    assert main(base) == 0
    first = {f: _summary(archive, f)["finished_utc"] + _summary(archive, f)["key"] for f in ("f0", "f1", "f2")}
    capsys.readouterr()
    assert main(base) == 0
    assert "(0 tracked, 3 unchanged, 0 failed)" in capsys.readouterr().out
    # an input changes: that flight only is tracked again
    truth = src / "f2" / "truth.csv"
    truth.write_text(truth.read_text() + "\n")
    assert main(base) == 0
    assert "(1 tracked, 2 unchanged, 0 failed)" in capsys.readouterr().out
    assert _summary(archive, "f2")["key"] + _summary(archive, "f2")["finished_utc"] != first["f2"]
    # the settings change: every flight is tracked again
    assert main([*base, "--track-args", "--max-coast 1.5"]) == 0
    assert "(3 tracked, 0 unchanged, 0 failed)" in capsys.readouterr().out
    assert '"max_coast_secs": 1.5' in _summary(archive, "f0")["settings_json"]


def test_a_corrupt_flight_is_reported_and_the_others_finish(flights: Path, tmp_path: Path, capsys) -> None:
    src = _copy(flights, tmp_path / "flights")
    detections = src / "f1" / "detections.csv"
    lines = detections.read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[3], "nan", 1)  # cx of line 6
    detections.write_text("\n".join(lines) + "\n")
    archive = tmp_path / "archive"
    assert main(["batch", str(src), "--out", str(archive), "--serial", "--progress", "off"]) == 2
    captured = capsys.readouterr()
    failed = [line for line in captured.err.splitlines() if "failed" in line]
    assert len(failed) == 1 and failed[0].startswith("flight f1: failed: ")
    assert "detections.csv:6: field cx" in failed[0] and "Traceback" not in captured.err
    assert "(2 tracked, 0 unchanged, 1 failed)" in captured.out
    row = _summary(archive, "f1")
    assert row["status"] == "failed" and "detections.csv:6: field cx" in row["error"]
    assert not layout.table_path(archive, "f1", "tracks").exists()
    assert _summary(archive, "f0")["status"] == _summary(archive, "f2")["status"] == "ok"


def test_a_manifest_row_pointing_at_nothing_is_recorded_for_that_flight(flights: Path, tmp_path: Path, capsys) -> None:
    manifest = tmp_path / "flights.csv"
    f0 = flights / "f0"
    manifest.write_text(
        "flight,rig,detections,truth\n"
        f"good,{f0 / 'rig.json'},{f0 / 'detections.csv'},{f0 / 'truth.csv'}\n"
        f"ghost,{f0 / 'rig.json'},nowhere/detections.csv,\n"
    )
    archive = tmp_path / "archive"
    assert main(["batch", str(manifest), "--out", str(archive), "--serial", "--progress", "off"]) == 2
    err = capsys.readouterr().err
    assert f"flight ghost: failed: {manifest}:3: field detections: no such file" in err
    assert _summary(archive, "ghost")["status"] == "failed"
    assert _summary(archive, "good")["status"] == "ok" and _summary(archive, "good")["mota"] is not None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("flight,rig,detections\n,a,b\n", ":2: field flight: empty flight id"),
        ("name,rig\nx,y\n", ":1: unknown column 'name'"),
        ("flight,rig,detections\na b,x,y\n", "flight id 'a b'"),
        ("flight,rig,detections\na,x,y\na,x,y\n", ":3: flight id 'a' already given by"),
    ],
)
def test_a_bad_manifest_is_one_line_and_exit_2(tmp_path: Path, capsys, text: str, message: str) -> None:
    manifest = tmp_path / "m.csv"
    manifest.write_text(text)
    assert main(["batch", str(manifest), "--out", str(tmp_path / "a"), "--serial"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "a").exists()


def test_a_scheduler_that_does_not_answer_is_one_line_and_exit_2(flights: Path, tmp_path: Path, capsys) -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.perf_counter()
    args = ["batch", str(flights), "--out", str(tmp_path / "a"), "--scheduler", f"tcp://127.0.0.1:{port}"]
    assert main([*args, "--connect-timeout", "1", "--progress", "off"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered within 1 s" in err[0]
    assert time.perf_counter() - start < 30


@pytest.mark.parametrize(
    ("track_args", "message"),
    [("--smooth", "--smooth is not for a batch"), ("--motion xyz", "invalid choice: 'xyz'"), ("'", "--track-args:")],
)
def test_bad_track_args_are_one_line(tmp_path: Path, flights: Path, capsys, track_args: str, message: str) -> None:
    assert main(["batch", str(flights), "--out", str(tmp_path / "a"), "--serial", f"--track-args={track_args}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_an_archive_is_never_written_into_a_folder_that_is_not_one(flights: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["batch", str(flights), "--out", str(tmp_path), "--serial"]) == 2
    assert "not empty and not a swarmtrack archive" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_a_failed_write_leaves_the_old_partition(tmp_path: Path) -> None:
    root = layout.open_archive(tmp_path / "a", create=True)
    with layout.staged_partition(root, "f") as staging:
        (staging / "summary.parquet").write_text("old")
    with pytest.raises(RuntimeError), layout.staged_partition(root, "f") as staging:
        (staging / "summary.parquet").write_text("new")
        raise RuntimeError("crash while writing")
    assert (layout.partition_dir(root, "f") / "summary.parquet").read_text() == "old"
    assert not any((root / layout.STAGING).iterdir())


def _busy_worker_pid(client) -> int | None:
    busy = [addr for addr, keys in client.processing().items() if keys]
    pids = client.run(os.getpid)
    return pids[busy[0]] if busy else None


@pytest.mark.slow
@pytest.mark.parametrize("as_url", [False, True], ids=["path", "file-url"])
def test_worker_processes_match_serial_and_a_killed_worker_loses_no_finished_flight(
    tmp_path: Path, as_url: bool
) -> None:
    import dask
    from distributed import Client, LocalCluster

    src = _flights(tmp_path / "flights", [2.0, 8.0, 8.0, 8.0], drones=4)
    specs = discover([src])
    run_batch(specs, _job(), tmp_path / "serial", scheduler="serial")
    archive = tmp_path / "archive"
    killed: list[int] = []
    finished_before_kill: list[str] = []

    def kill_one_worker(outcome) -> None:
        if killed or outcome.status != "ok":
            return
        finished_before_kill.append(outcome.flight)
        pid = _busy_worker_pid(client)
        if pid is not None:
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):  # a lost task is not retried
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            with Client(cluster) as client:
                where = archive.as_uri() if as_url else archive  # file://: the same folder renames
                outcomes = run_batch(specs, _job(), where, client=client, on_outcome=kill_one_worker)
    assert killed, "no worker was busy when the first flight finished"
    lost = [o for o in outcomes if o.status == "failed"]
    assert len(lost) >= 1 and all("worker lost" in o.error for o in lost)
    for flight in finished_before_kill:  # finished flights are whole and the same as serial
        assert _tracks(archive, flight).equals(_tracks(tmp_path / "serial", flight))
    rerun = run_batch(specs, _job(), where, scheduler="serial")
    by_flight = {o.flight: o.status for o in rerun}
    assert all(by_flight[o.flight] == "ok" for o in lost)
    assert all(by_flight[f] == "skipped" for f in finished_before_kill)
    for spec in specs:
        assert _tracks(archive, spec.flight).equals(_tracks(tmp_path / "serial", spec.flight))


@pytest.mark.slow
def test_a_flight_of_image_folders_is_detected_and_tracked_as_swarmtrack_track_does(tmp_path: Path) -> None:
    flight = tmp_path / "flights" / "cam"
    sim = ["simulate", "crossing", "--seed", "3", "--duration", "1.5", "--fps", "10", "--render", "--out", str(flight)]
    assert main([*sim, "--lookalikes", "0", "--trees", "off"]) == 0
    (flight / "detections.csv").unlink()  # the flight is its images only
    archive = tmp_path / "archive"
    batch = ["batch", str(flight), "--out", str(archive), "--serial", "--progress", "off"]
    assert main([*batch, "--track-args=--detector blob"]) == 0
    images = [f"{p.name}={p}" for p in sorted((flight / "images").iterdir())]
    csv = tmp_path / "tracks.csv"
    track = ["track", "--rig", str(flight / "rig.json"), "--out", str(csv), "--detector", "blob", "--progress", "off"]
    assert main([*track, *(a for image in images for a in ("--images", image))]) == 0
    want = read_tracks(csv)
    got = _tracks(archive, "cam").to_pydict()
    assert want["frame"].size > 0 and len(got["frame"]) == want["frame"].size
    order = np.lexsort((want["frame"], want["track_id"]))
    np.testing.assert_array_equal(np.array([float(v) for v in got["x"]]), want["position"][order, 0])
    assert _summary(archive, "cam")["kind"] == "video"
