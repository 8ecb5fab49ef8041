"""Batches and archives at fsspec URLs: inputs and archive on ``memory://`` (an object store to the
archive: no folder rename) and ``file://``, the same tracks and keys as a local run, a worker
killed half-way through a partition's commit never leaves a half partition that a query reads,
the rerun completes it, and unusable URLs are one line and exit 2."""

from __future__ import annotations

import importlib.util
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("fsspec", reason="the batch extra: pip install '.[batch]' (the test extra includes it)")
pytest.importorskip("distributed", reason="the batch extra: pip install '.[batch]' (the test extra includes it)")
import fsspec
import pyarrow.parquet as pq

from swarmtrack import __version__
from swarmtrack.archive import layout
from swarmtrack.archive.query import run_query
from swarmtrack.archive.store import ArchiveStore, open_store
from swarmtrack.archive.urls import DRIVERS, locate
from swarmtrack.batch.flights import discover
from swarmtrack.batch.job import BatchJob
from swarmtrack.batch.runner import run_batch
from swarmtrack.cli import main
from swarmtrack.cli.simulate import simulate
from tracker.config import TrackerConfig

MEMORY = fsspec.filesystem("memory")
INPUTS = ("rig.json", "detections.csv", "truth.csv")


@pytest.fixture(scope="module")
def local_flights(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("flights")
    for k, duration in enumerate([2.0, 3.0, 2.5]):
        simulate("swarm-50", 31 + k, {"n_drones": 3, "duration_s": duration}, root / f"f{k}")
    return root


@pytest.fixture(scope="module")
def local_archive(local_flights: Path, tmp_path_factory) -> Path:
    """The same flights run from their local folder into a local archive: what a URL run must equal."""
    out = tmp_path_factory.mktemp("local") / "archive"
    assert main(["batch", str(local_flights), "--out", str(out), "--serial", "--progress", "off"]) == 0
    return out


@pytest.fixture
def bucket() -> Iterator[str]:
    """A fresh ``memory://`` prefix, removed afterwards (the memory file system is per process)."""
    name = f"/bucket-{uuid.uuid4().hex[:8]}"
    yield f"memory:/{name}"
    if MEMORY.exists(name):
        MEMORY.rm(name, recursive=True)


def _upload(local_flights: Path, url: str) -> str:
    for folder in sorted(local_flights.iterdir()):
        for name in INPUTS:
            MEMORY.put_file(str(folder / name), f"{locate(url).path}/{folder.name}/{name}")
    return url


def _job() -> BatchJob:
    return BatchJob(tracker=TrackerConfig(), version=__version__)


def _remote_table(archive_url: str, flight: str, table: str):
    where = locate(archive_url).child(f"flight={flight}", f"{table}.parquet")
    with MEMORY.open(where.path, "rb") as handle:
        return pq.read_table(handle)


def _local_table(archive: Path, flight: str, table: str):
    return pq.read_table(layout.table_path(archive, flight, table))


def test_inputs_and_archive_in_an_object_store_equal_a_local_run(
    local_flights: Path, local_archive: Path, bucket: str, capsys
) -> None:
    flights = _upload(local_flights, f"{bucket}/flights")
    archive = f"{bucket}/archive"
    args = ["batch", flights, "--out", archive, "--serial", "--progress", "off"]
    assert main(args) == 0
    for flight in ("f0", "f1", "f2"):
        for table in ("tracks", "events"):
            remote = _remote_table(archive, flight, table)
            assert remote.num_rows > 0 and remote.equals(_local_table(local_archive, flight, table))
        remote_summary = _remote_table(archive, flight, "summary").to_pylist()[0]
        # the key hashes the inputs' bytes: the same flight, wherever it is read from
        assert remote_summary["key"] == _local_table(local_archive, flight, "summary").to_pylist()[0]["key"]
    assert not MEMORY.exists(f"{locate(archive).path}/{layout.STAGING}")  # staged on the worker's disk
    capsys.readouterr()
    assert main(args) == 0  # resumable on the object store
    assert "(0 tracked, 3 unchanged, 0 failed)" in capsys.readouterr().out
    truth = f"{locate(flights).path}/f2/truth.csv"
    MEMORY.pipe_file(truth, MEMORY.cat_file(truth) + b"\n")
    assert main(args) == 0
    assert "(1 tracked, 2 unchanged, 0 failed)" in capsys.readouterr().out


def test_query_and_report_read_an_archive_in_an_object_store(
    local_flights: Path, local_archive: Path, bucket: str, tmp_path: Path, capsys
) -> None:
    archive = f"{bucket}/archive"
    run_batch(discover([_upload(local_flights, f"{bucket}/flights")]), _job(), archive, scheduler="serial")
    sql = (
        "SELECT flight, count(*), sum(x), max(time) FROM tracks GROUP BY flight "
        "UNION ALL SELECT flight, events, mota, duration_s FROM flights ORDER BY 1, 2"
    )
    remote, local = run_query(archive, sql), run_query(local_archive, sql)
    assert len(remote[1]) == 6 and remote == local
    _, kinds = run_query(archive, "SELECT DISTINCT kind FROM events WHERE flight = 'f1' ORDER BY 1")
    assert ("born",) in kinds
    assert main(["archive", "query", archive, "SELECT flight FROM flights ORDER BY 1", "--format", "csv"]) == 0
    assert capsys.readouterr().out.splitlines() == ["flight", "f0", "f1", "f2"]
    assert main(["archive", "report", archive, "--out", str(tmp_path / "fleet")]) == 0
    assert "3 flights (3 ok, 0 failed, 3 evaluated)" in capsys.readouterr().out
    assert (tmp_path / "fleet" / "fleet.csv").read_text().count("\n") == 4


def test_a_manifest_at_a_url_resolves_its_rows_there(local_flights: Path, bucket: str, capsys) -> None:
    _upload(local_flights, f"{bucket}/flights")
    local_f0 = local_flights / "f0"
    manifest = (
        "flight,folder,rig,detections,truth\n"
        "a,flights/f0,,,\n"
        "b,,flights/f1/rig.json,flights/f1/detections.csv,\n"
        f"c,,{local_f0 / 'rig.json'},{bucket}/flights/f0/detections.csv,{local_f0 / 'truth.csv'}\n"  # local and URL
        "ghost,,flights/f1/rig.json,nowhere.csv,\n"
    )
    MEMORY.pipe_file(f"{locate(bucket).path}/m.csv", manifest.encode())
    archive = f"{bucket}/archive"
    assert main(["batch", f"{bucket}/m.csv", "--out", archive, "--serial", "--progress", "off"]) == 2
    err = capsys.readouterr().err
    assert f"flight ghost: failed: {bucket}/m.csv:5: field detections: no such file '{bucket}/nowhere.csv'" in err
    _, rows = run_query(archive, "SELECT flight, status, key FROM flights ORDER BY flight")
    assert [r[:2] for r in rows] == [("a", "ok"), ("b", "ok"), ("c", "ok"), ("ghost", "failed")]
    assert rows[0][2] == rows[2][2]  # a and c are the same files read from two places


def test_an_error_in_a_fetched_input_names_its_url(local_flights: Path, bucket: str, capsys) -> None:
    flights = _upload(local_flights, f"{bucket}/flights")
    detections = f"{locate(flights).path}/f1/detections.csv"
    lines = MEMORY.cat_file(detections).decode().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[3], "nan", 1)  # cx of line 6
    MEMORY.pipe_file(detections, ("\n".join(lines) + "\n").encode())
    assert main(["batch", flights, "--out", f"{bucket}/archive", "--serial", "--progress", "off"]) == 2
    failed = [line for line in capsys.readouterr().err.splitlines() if "failed" in line]
    assert len(failed) == 1 and f"{flights}/f1/detections.csv:6: field cx" in failed[0]
    assert "swarmtrack-inputs-" not in failed[0]  # not the local copy's name


class _Killed(BaseException):
    """The worker process dying: nothing of the flight's own code catches it."""


@pytest.mark.parametrize("puts_before_death", [0, 1, 2])
def test_a_worker_killed_during_a_commit_leaves_no_half_partition_and_a_rerun_completes_it(
    local_flights: Path, local_archive: Path, bucket: str, monkeypatch, puts_before_death: int
) -> None:
    flights = _upload(local_flights, f"{bucket}/flights")
    archive = f"{bucket}/archive"
    specs = discover([flights])
    run_batch(specs, _job(), archive, scheduler="serial")
    truth = f"{locate(flights).path}/f1/truth.csv"  # f1 changes: its partition is rewritten
    MEMORY.pipe_file(truth, MEMORY.cat_file(truth) + b"\n")
    real_put = type(MEMORY).put_file
    puts: list[str] = []

    def dying_put(self, lpath, rpath, **kw):
        if len(puts) == puts_before_death:
            raise _Killed
        puts.append(rpath)
        return real_put(self, lpath, rpath, **kw)

    monkeypatch.setattr(type(MEMORY), "put_file", dying_put)
    with pytest.raises(_Killed):
        run_batch([s for s in specs if s.flight == "f1"], _job(), archive, scheduler="serial")
    monkeypatch.setattr(type(MEMORY), "put_file", real_put)
    # f1's old summary went first: whatever objects of f1 are there, no query reads them
    f1 = locate(archive).child("flight=f1").path
    assert not MEMORY.exists(f"{f1}/summary.parquet")
    assert len(puts) == puts_before_death and all("summary" not in p for p in puts)
    _, rows = run_query(archive, "SELECT flight, count(*) FROM tracks GROUP BY 1 ORDER BY 1")
    assert [r[0] for r in rows] == ["f0", "f2"]
    assert run_query(archive, "SELECT count(*) FROM events WHERE flight = 'f1'")[1] == [(0,)]
    assert [r[0] for r in run_query(archive, "SELECT flight FROM flights ORDER BY 1")[1]] == ["f0", "f2"]
    # the rerun computes f1 again (no summary: not current) and skips the others
    rerun = {o.flight: o.status for o in run_batch(specs, _job(), archive, scheduler="serial")}
    assert rerun == {"f0": "skipped", "f1": "ok", "f2": "skipped"}
    assert _remote_table(archive, "f1", "tracks").equals(_local_table(local_archive, "f1", "tracks"))
    assert sorted(p.rsplit("/", 1)[1] for p in MEMORY.find(f1)) == [
        "events.parquet",
        "summary.parquet",
        "tracks.parquet",
    ]


def test_two_dask_workers_on_an_object_store_match_serial(
    local_flights: Path, local_archive: Path, bucket: str
) -> None:
    from distributed import Client, LocalCluster

    flights = _upload(local_flights, f"{bucket}/flights")
    archive = f"{bucket}/archive"
    # in-process workers: they share this process's memory:// store
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            outcomes = run_batch(discover([flights]), _job(), archive, client=client)
    assert [o.status for o in outcomes] == ["ok"] * 3
    for flight in ("f0", "f1", "f2"):
        assert _remote_table(archive, flight, "tracks").equals(_local_table(local_archive, flight, "tracks"))


def test_file_urls_are_local_paths(local_flights: Path, local_archive: Path, tmp_path: Path, capsys) -> None:
    flights = _copy(local_flights, tmp_path / "flights")
    archive = (tmp_path / "archive").as_uri()
    assert main(["batch", flights.as_uri(), "--out", archive, "--serial", "--progress", "off"]) == 0
    store = open_store(archive, create=False)
    assert store.is_local and store.root == str((tmp_path / "archive").resolve())
    for flight in ("f0", "f1", "f2"):
        assert _local_table(tmp_path / "archive", flight, "tracks").equals(
            _local_table(local_archive, flight, "tracks")
        )
    sql = "SELECT flight, count(*) FROM tracks GROUP BY 1 ORDER BY 1"
    assert run_query(archive, sql) == run_query(tmp_path / "archive", sql)
    capsys.readouterr()
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"flight,folder\nf1,{(flights / 'f1').as_uri()}\n")
    assert main(["batch", str(manifest), "--out", archive, "--serial", "--progress", "off"]) == 0
    assert "(0 tracked, 1 unchanged, 0 failed)" in capsys.readouterr().out  # same key: found current


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _missing_driver() -> tuple[str, str] | None:
    for protocol, package in DRIVERS.items():
        if importlib.util.find_spec(package) is None:
            return protocol, package
    return None


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["archive", "query", "nosuch://x/archive", "SELECT 1"], "nosuch://x/archive: unknown URL protocol 'nosuch'"),
        (
            ["archive", "query", "memory://no-such-archive-17", "SELECT 1"],
            "memory://no-such-archive-17: no such archive",
        ),
        (["batch", "memory://no-such-flights-17/", "--out", "memory://a17", "--serial"], "no such flight folder"),
        (["batch", "nosuch://f", "--out", "memory://a17", "--serial"], "nosuch://f: unknown URL protocol 'nosuch'"),
    ],
)
def test_an_unusable_url_is_one_line_and_exit_2(argv: list[str], message: str, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]
    assert not MEMORY.exists("/a17")


def test_a_url_whose_driver_is_not_installed_names_the_package(monkeypatch, capsys) -> None:
    missing = _missing_driver()
    if missing is None:  # every driver is installed here: make fsspec's import of s3fs fail as it would
        missing = ("s3", "s3fs")

        def no_driver(url, **kw):
            raise ImportError("Install s3fs to access S3")

        monkeypatch.setattr(fsspec.core, "url_to_fs", no_driver)
    protocol, package = missing
    assert main(["archive", "query", f"{protocol}://bucket/archive", "SELECT 1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert f"{protocol}://bucket/archive: {protocol}:// URLs need the optional package {package!r}" in err[0]
    assert f"pip install {package}" in err[0]


def test_an_object_store_location_that_is_not_an_archive_is_refused(bucket: str, capsys) -> None:
    MEMORY.pipe_file(f"{locate(bucket).path}/notes.txt", b"mine")
    assert main(["batch", "memory://no-such-flights-17", "--out", bucket, "--serial"]) == 2  # flights first
    capsys.readouterr()
    with pytest.raises(Exception, match="not empty and not a swarmtrack archive"):
        open_store(bucket, create=True)
    assert main(["archive", "query", bucket, "SELECT 1"]) == 2
    assert "not a swarmtrack archive" in capsys.readouterr().err
    assert MEMORY.find(locate(bucket).path) == [f"{locate(bucket).path}/notes.txt"]


def test_a_commit_without_a_summary_is_refused_and_leaves_the_store_as_it_was(bucket: str) -> None:
    store = ArchiveStore(locate(open_store(bucket, create=True).root))
    with pytest.raises(RuntimeError, match="no summary.parquet"), store.staged_partition("f") as staging:
        (staging / "tracks.parquet").write_bytes(b"half")
    assert not MEMORY.exists(store.partition("f").path)
    assert store.flight_ids() == []
