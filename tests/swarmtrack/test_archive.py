"""swarmtrack archive: DuckDB views over every flight, the fleet view worst first, the Parquet
encodings (exact six-decimal values), bad SQL and a missing extra as one line, exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("duckdb", reason="the batch extra: pip install '.[batch]' (the test extra includes it)")

from geometry.errors import InputError
from swarmtrack.archive import layout
from swarmtrack.archive.extra import require
from swarmtrack.archive.fleet import fleet_rows
from swarmtrack.archive.query import connect, run_query
from swarmtrack.archive.tables import tracks_table, write_table
from swarmtrack.cli import main
from swarmtrack.cli.simulate import simulate


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    """Three flights (ids 007, a, b; b with a 2x noisier detector) and one that failed (bad)."""
    root = tmp_path_factory.mktemp("flights")
    simulate("swarm-50", 21, {"n_drones": 3, "duration_s": 2.0}, root / "007")
    simulate("swarm-50", 22, {"n_drones": 4, "duration_s": 2.0}, root / "a")
    simulate("swarm-50", 23, {"n_drones": 4, "duration_s": 2.0, "p_detect": 0.6, "clutter_per_image": 8}, root / "b")
    (root / "bad").mkdir()
    (root / "bad" / "rig.json").write_text("{")
    (root / "bad" / "detections.csv").write_text((root / "a" / "detections.csv").read_text())
    out = tmp_path_factory.mktemp("archive") / "archive"
    assert main(["batch", str(root), "--out", str(out), "--serial", "--progress", "off"]) == 2
    return out


def test_views_cover_every_flight_with_the_flight_id_as_text(archive: Path) -> None:
    columns, rows = run_query(archive, "SELECT flight, status, drones FROM flights ORDER BY flight")
    assert columns == ["flight", "status", "drones"]
    assert rows == [("007", "ok", 3), ("a", "ok", 4), ("b", "ok", 4), ("bad", "failed", None)]
    _, counts = run_query(
        archive, "SELECT flight, count(*), count(DISTINCT track_id) FROM tracks GROUP BY 1 ORDER BY 1"
    )
    assert [r[0] for r in counts] == ["007", "a", "b"] and all(r[1] > 0 for r in counts)
    _, joined = run_query(
        archive,
        "SELECT f.flight, f.tracks = count(DISTINCT t.track_id) FROM flights f JOIN tracks t USING (flight) GROUP BY f.flight, f.tracks",
    )
    assert all(ok for _, ok in joined) and len(joined) == 3
    _, kinds = run_query(archive, "SELECT DISTINCT kind FROM events WHERE flight = '007' ORDER BY 1")
    assert ("born",) in kinds and ("confirmed",) in kinds


def test_the_failed_flight_keeps_its_one_line_error(archive: Path) -> None:
    _, rows = run_query(archive, "SELECT error FROM flights WHERE status = 'failed'")
    assert len(rows) == 1 and "rig.json" in rows[0][0] and "\n" not in rows[0][0]


def test_query_cli_prints_a_table_csv_or_json(archive: Path, capsys) -> None:
    sql = "SELECT flight, tracks FROM flights WHERE status = 'ok' ORDER BY flight"
    assert main(["archive", "query", str(archive), sql, "--format", "csv"]) == 0
    assert capsys.readouterr().out.splitlines()[:2] == ["flight,tracks", "007," + str(_one(archive, "007", "tracks"))]
    assert main(["archive", "query", str(archive), sql, "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[0])["flight"] == "007"
    assert main(["archive", "query", str(archive), sql]) == 0
    assert capsys.readouterr().out.strip().endswith("(3 rows)")


def _one(archive: Path, flight: str, column: str):
    return run_query(archive, f"SELECT {column} FROM flights WHERE flight = '{flight}'")[1][0][0]


@pytest.mark.parametrize(("sql", "message"), [("SELEC 1", "syntax error"), ("SELECT nope FROM flights", "nope")])
def test_bad_sql_is_one_line_and_exit_2(archive: Path, capsys, sql: str, message: str) -> None:
    assert main(["archive", "query", str(archive), sql]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarmtrack: error: archive query: ") and message in err[0]


def test_a_folder_that_is_not_an_archive_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["archive", "query", str(tmp_path), "SELECT 1"]) == 2
    assert "not a swarmtrack archive" in capsys.readouterr().err
    assert main(["archive", "report", str(tmp_path / "nowhere"), "--out", str(tmp_path / "r")]) == 2
    assert "no such archive" in capsys.readouterr().err


def test_an_archive_of_failed_flights_still_has_every_view(tmp_path: Path) -> None:
    root = layout.open_archive(tmp_path / "a", create=True)
    (tmp_path / "f" / "x").mkdir(parents=True)
    (tmp_path / "f" / "x" / "rig.json").write_text("[]")
    main(["batch", str(tmp_path / "f"), "--out", str(root), "--serial", "--progress", "off"])
    con = connect(root)
    assert con.sql("SELECT count(*) FROM tracks").fetchall() == [(0,)]
    assert con.sql("SELECT count(*) FROM events").fetchall() == [(0,)]
    assert con.sql("SELECT status FROM flights").fetchall() == [("failed",)]


def test_fleet_report_lists_worst_flights_first(archive: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "fleet"
    assert main(["archive", "report", str(archive), "--out", str(out)]) == 0
    assert "3 ok, 1 failed, 3 evaluated" in capsys.readouterr().out
    rows = fleet_rows(archive)
    assert rows[0]["flight"] == "bad"  # failed first
    motas = [r["mota"] for r in rows[1:]]
    assert motas == sorted(motas) and rows[1]["flight"] == "b"  # the noisy flight is the worst scored
    lines = (out / "fleet.csv").read_text().splitlines()
    assert lines[0].startswith("flight,status,error") and [line.split(",")[0] for line in lines[1:]] == [
        r["flight"] for r in rows
    ]
    totals = json.loads((out / "fleet.json").read_text())["totals"]
    assert totals["flights"] == 4 and totals["failed"] == 1 and totals["worst_mota"] == pytest.approx(motas[0])
    for name in ("mota_by_flight.png", "metrics_hist.png", "tracks_vs_drones.png", "index.html"):
        assert (out / name).stat().st_size > 1000
    assert 'src="mota_by_flight.png"' in (out / "index.html").read_text()


def test_tracks_keep_the_six_decimals_of_tracks_csv_exactly(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    rng = np.random.default_rng(5)
    n = 500
    position = np.round(rng.normal(0.0, 80.0, (n, 3)), 6)
    tracks = {
        "frame": np.arange(n),
        "time_s": np.round(np.arange(n) / 29.97, 6),
        "track_id": np.repeat([3, 1], n // 2),
        "position": position,
        "velocity": np.round(rng.normal(0.0, 5.0, (n, 3)), 6),
        "status": np.array(["confirmed", "coasting"] * (n // 2)),
        "covariance": np.tile(np.eye(3) * 0.0123456789, (n, 1, 1)),
    }
    write_table(tracks_table(tracks), tmp_path / "t.parquet")
    back = pq.read_table(tmp_path / "t.parquet").to_pydict()
    order = np.lexsort((tracks["frame"], tracks["track_id"]))
    assert back["track_id"][:3] == [1, 1, 1]
    got = np.array([[float(v) for v in back[c]] for c in ("x", "y", "z")]).T
    np.testing.assert_array_equal(got, position[order])
    assert [str(v) for v in back["time"][:2]] == [f"{t:.6f}" for t in tracks["time_s"][order][:2]]


def test_a_missing_extra_is_one_line_naming_it() -> None:
    with pytest.raises(
        InputError, match=r"needs the optional package 'no_such_lib_17'.*pip install 'swarmtrack\[batch\]'"
    ):
        require("no_such_lib_17")


def test_summaries_of_an_older_writer_without_later_fields_still_query(archive: Path, tmp_path: Path) -> None:
    import shutil

    import pyarrow.parquet as pq

    old = tmp_path / "archive"
    shutil.copytree(archive, old)
    path = layout.table_path(old, "a", "summary")  # as written before the summary had cpu_s
    pq.write_table(pq.read_table(path).drop_columns(["cpu_s"]), path)
    _, rows = run_query(old, "SELECT flight, cpu_s IS NULL, status FROM flights ORDER BY flight")
    assert rows == [("007", False, "ok"), ("a", True, "ok"), ("b", False, "ok"), ("bad", False, "failed")]
