"""SQL over an archive: a DuckDB connection with one view per table, over every flight.

Views: ``tracks``, ``events`` and ``flights`` (the summary rows), each with the partition
key ``flight`` (VARCHAR) as a column. DuckDB reads the Parquet files in place (no load step):
it prunes partitions on ``flight`` from the folder names and row groups from the column
statistics, and reads only the columns a query names.

An archive at an object-store URL is read through its fsspec file system: the files of its
committed flights (those with a summary, see ``store``) as one ``pyarrow.dataset`` per view,
which DuckDB scans with the same column and filter push-down.

>>> con = connect("archive")  # doctest: +SKIP
>>> con.sql("SELECT flight, mota FROM flights ORDER BY mota LIMIT 5").fetchall()  # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from geometry.errors import InputError
from swarmtrack.archive.extra import require
from swarmtrack.archive.store import ArchiveStore, open_store
from swarmtrack.archive.tables import events_schema, summary_schema, tracks_schema

#: view name -> (table file, its schema)
VIEWS = {
    "tracks": ("tracks", tracks_schema),
    "events": ("events", events_schema),
    "flights": ("summary", summary_schema),
}


def connect(root: str | Path, *, threads: int | None = None) -> Any:
    """An in-memory DuckDB connection with the views over the archive at ``root``."""
    duckdb = require("duckdb")
    pa = require("pyarrow")
    store = open_store(root, create=False)
    con = duckdb.connect(":memory:")
    if threads is not None:
        con.execute(f"SET threads = {int(threads)}")
    for view, (table, schema) in VIEWS.items():
        files = store.committed_files(table)
        if files and store.where.local is not None:
            pattern = _sql_string(str(store.where.local / "flight=*" / f"{table}.parquet"))
            # summary rows gain fields over versions (cpu_s, ...) and a rerun keeps the rows of
            # skipped flights: match their columns by name (one small footer per flight)
            union = ", union_by_name = true" if table == "summary" else ""
            con.execute(
                f"CREATE VIEW {view} AS SELECT * FROM read_parquet({pattern}, hive_partitioning = true, "
                "hive_types = {'flight': VARCHAR}" + union + ")"
            )
        elif files:
            con.register(f"_dataset_{view}", _dataset(store, [path for _, path in files], schema()))
            con.execute(f"CREATE VIEW {view} AS SELECT * FROM _dataset_{view}")
        else:  # no flight has this table yet: an empty view with the right columns
            empty = pa.table({f.name: pa.array([], f.type) for f in schema()}).append_column(
                "flight", pa.array([], pa.string())
            )
            con.register(f"_empty_{view}", empty)
            con.execute(f"CREATE VIEW {view} AS SELECT * FROM _empty_{view}")
    return con


def _dataset(store: ArchiveStore, paths: list[str], schema: Any) -> Any:
    """The Parquet files ``paths`` of an archive on an fsspec file system as one Arrow dataset,
    with the partition key ``flight`` (string) from the ``flight=<id>`` folder names."""
    pa = require("pyarrow")
    ds = require("pyarrow.dataset")
    pafs = require("pyarrow.fs")
    filesystem = pafs.PyFileSystem(pafs.FSSpecHandler(store.where.fs))
    partitioning = ds.partitioning(pa.schema([("flight", pa.string())]), flavor="hive")
    return ds.dataset(
        paths,
        schema=schema.append(pa.field("flight", pa.string())),
        filesystem=filesystem,
        format="parquet",
        partitioning=partitioning,
        partition_base_dir=store.where.path,
    )


def run_query(root: str | Path, sql: str) -> tuple[list[str], list[tuple]]:
    """Column names and rows of ``sql`` over the archive; a bad query is one ``InputError`` line."""
    duckdb = require("duckdb")
    con = connect(root)
    try:
        relation = con.sql(sql)
        if relation is None:  # a statement without a result (SET, CREATE ...)
            return [], []
        return list(relation.columns), relation.fetchall()
    except duckdb.Error as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise InputError(f"archive query: {first}") from None
    finally:
        con.close()


def _sql_string(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"
