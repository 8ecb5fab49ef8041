"""The options of ``swarmtrack batch`` and ``swarmtrack archive`` (issue 17), added to the main
parser by one call in ``parser.py``."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_batch_commands(sub: argparse._SubParsersAction) -> None:
    """Add the ``batch`` and ``archive`` commands to the subcommand table ``sub``."""
    _add_batch(sub)
    _add_archive(sub)


def _add_batch(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "batch",
        help="track many flights in parallel into a Parquet archive (Dask)",
        description="Track every flight (and evaluate the ones with truth.csv) in parallel on Dask into a "
        "Parquet archive partitioned by flight. Flights whose inputs, settings and version are unchanged "
        "are skipped; a failed flight is recorded with its error and the others go on. Exit code 2 when "
        "any flight failed (docs/scale.md).",
    )
    p.add_argument(
        "flights",
        nargs="+",
        type=str,
        metavar="FLIGHT",
        help="a flight folder (rig.json + detections.csv [+ truth.csv], or rig.json + video/ or images/), "
        "a folder of such folders, or a manifest CSV (flight, folder | rig, detections[, truth]); "
        "local paths or fsspec URLs (s3://, gs://, abfs://, file://)",
    )
    p.add_argument("--out", type=str, required=True, metavar="ARCHIVE", help="archive folder or fsspec URL (created)")
    g = p.add_argument_group("where it runs")
    g.add_argument("--workers", type=int, help="local worker processes (default: one per CPU)")
    g.add_argument("--serial", action="store_true", help="run the flights one after another in this process")
    g.add_argument("--scheduler", metavar="ADDRESS", help="a dask.distributed scheduler, e.g. tcp://HOST:8786")
    g.add_argument(
        "--connect-timeout", type=float, default=10.0, metavar="S", help="seconds to wait for --scheduler (default 10)"
    )
    g = p.add_argument_group("what runs")
    g.add_argument(
        "--track-args",
        default="",
        metavar="'OPTIONS'",
        help="tracker (and, for video flights, detector) options as for swarmtrack track, in one quoted "
        "string; write --track-args='--motion imm' with '=' (default: track's defaults)",
    )
    g.add_argument("--no-eval", action="store_true", help="do not score flights that have a truth.csv")
    g.add_argument("--report", action="store_true", help="also write each flight's swarmtrack report into the archive")
    g.add_argument("--match-dist", type=float, default=1.0, help="eval match threshold, m (default 1)")
    g.add_argument("--min-views", type=int, default=1, help="eval: truth rows seen by fewer cameras are 'don't care'")
    g.add_argument("--force", action="store_true", help="recompute flights whose archived result is current")
    p.add_argument("--progress", choices=("auto", "on", "off"), default="auto", help="progress bar over flights")
    p.set_defaults(command="batch")


def _add_archive(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "archive",
        help="query an archive with SQL, or draw its fleet view",
        description="Work with an archive written by swarmtrack batch.",
    )
    inner = p.add_subparsers(title="archive commands", metavar="ACTION", dest="archive_action")
    q = inner.add_parser(
        "query",
        help="run DuckDB SQL over the archive",
        description="Run one SQL statement (DuckDB) over the archive's views: tracks, events, flights "
        "(one summary row per flight); each has the column flight.",
    )
    q.add_argument("archive", type=str, help="archive folder or fsspec URL")
    q.add_argument("sql", help='e.g. "SELECT flight, mota FROM flights ORDER BY mota LIMIT 10"')
    q.add_argument("--format", choices=("table", "csv", "json"), default="table", help="output (default table)")
    r = inner.add_parser(
        "report",
        help="fleet view: metrics across flights, worst first, plots, index.html",
        description="Write the fleet view of an archive: fleet.csv, fleet.json, plots and index.html.",
    )
    r.add_argument("archive", type=str, help="archive folder or fsspec URL")
    r.add_argument("--out", type=Path, required=True, help="report folder (created)")
    p.set_defaults(command="archive")
