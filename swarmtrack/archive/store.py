"""An archive wherever it lives: a local folder (``layout``'s folder renames) or an object store
reached through fsspec, with the same layout and the same guarantee to readers: a flight's
partition is seen whole or not at all.

An object store has no folder rename, so a partition is committed object by object, and the
``summary.parquet`` object is the flight's commit record:

1. the worker writes the whole partition into a local temporary folder;
2. it deletes the flight's old ``summary.parquet`` (from here the flight is absent to readers),
   then every other old object of the partition;
3. it uploads the new objects, each one PUT (an object appears whole or not at all);
4. it uploads ``summary.parquet`` last.

Readers (:meth:`ArchiveStore.committed_files`, so ``archive query`` and ``report``) take a
flight's tables only when its summary exists. A worker killed anywhere in 2-4 leaves the
flight without a summary: invisible to queries, and recomputed by the next run (a flight is
skipped only when its summary says ok with the current key), whose step 2 clears the remnants.
One race remains for a reader that runs *during* a rewrite of a flight it has already listed:
it may read the new tracks beside the old summary; a batch that adds flights never rewrites.
"""

from __future__ import annotations

import contextlib
import json
import posixpath
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from geometry.errors import InputError
from swarmtrack.archive import layout
from swarmtrack.archive.extra import require
from swarmtrack.archive.urls import Location, locate

SUMMARY_FILE = "summary.parquet"


class ArchiveStore:
    """The archive at ``where`` (a local folder or an fsspec URL); no check that it is one.

    ``root`` is the text every worker can open it by again (an absolute local path or the URL).
    """

    def __init__(self, where: Location) -> None:
        self.where = where
        self.root = str(where.local.resolve()) if where.local is not None else where.text

    @property
    def is_local(self) -> bool:
        return self.where.local is not None

    def partition(self, flight: str) -> Location:
        return self.where.child(f"flight={flight}")

    def table(self, flight: str, table: str) -> Location:
        return self.partition(flight).child(f"{table}.parquet")

    def read_summary_row(self, flight: str) -> dict[str, Any] | None:
        """The flight's stored summary row, or None (none stored, or unreadable)."""
        location = self.table(flight, "summary")
        if location.local is not None:
            from swarmtrack.archive.tables import read_summary_row

            return read_summary_row(location.local)
        pq = require("pyarrow.parquet")
        try:
            with location.fs.open(location.path, "rb") as handle:
                rows = pq.read_table(handle).to_pylist()
        except Exception:  # absent or damaged: the flight is computed again
            return None
        return rows[0] if len(rows) == 1 else None

    @contextlib.contextmanager
    def staged_partition(self, flight: str) -> Iterator[Path]:
        """A local folder for the flight's files; on a clean exit it becomes the flight's partition
        (renamed in locally, committed summary-last on an object store); on an exception the
        archive is left as it was."""
        if self.where.local is not None:
            with layout.staged_partition(self.where.local, flight) as staging:
                yield staging
            return
        with tempfile.TemporaryDirectory(prefix=f"swarmtrack-{flight}.") as tmp:
            yield Path(tmp)
            self._commit(Path(tmp), self.partition(flight))

    def _commit(self, staging: Path, target: Location) -> None:
        files = sorted(p for p in staging.rglob("*") if p.is_file())
        names = [p.relative_to(staging).as_posix() for p in files]
        if SUMMARY_FILE not in names:
            raise RuntimeError(f"partition {target.text}: no {SUMMARY_FILE} to commit")
        fs = target.fs
        summary = posixpath.join(target.path, SUMMARY_FILE)
        if fs.exists(summary):
            fs.rm_file(summary)  # the flight is absent to readers from here to the last put
        if fs.exists(target.path):
            for old in fs.find(target.path):
                fs.rm_file(old)
        for path, name in zip(files, names):
            if name != SUMMARY_FILE:
                fs.put_file(str(path), posixpath.join(target.path, name))
        fs.put_file(str(staging / SUMMARY_FILE), summary)

    def committed_files(self, table: str) -> list[tuple[str, str]]:
        """``(flight, path on fs)`` of every ``table`` file of a committed flight, by flight id."""
        if self.where.local is not None:
            return [
                (p.parent.name.split("=", 1)[1], str(p))
                for p in sorted(self.where.local.glob(f"flight=*/{table}.parquet"))
            ]
        fs, base = self.where.fs, self.where.path
        committed = {_flight_of(p) for p in fs.glob(posixpath.join(base, "flight=*", SUMMARY_FILE))}
        found = fs.glob(posixpath.join(base, "flight=*", f"{table}.parquet"))
        return sorted((_flight_of(p), p) for p in found if _flight_of(p) in committed)

    def flight_ids(self) -> list[str]:
        """Flights with a committed summary, sorted."""
        return [flight for flight, _ in self.committed_files("summary")]

    def clear_staging(self) -> int:
        """Remove what crashed local writers left (an object store stages on the worker's disk)."""
        return layout.clear_staging(self.where.local) if self.where.local is not None else 0


def _flight_of(path: str) -> str:
    return posixpath.basename(posixpath.dirname(path)).split("=", 1)[1]


def open_store(root: str | Path, *, create: bool) -> ArchiveStore:
    """The archive at ``root`` (a folder or URL); with ``create`` it is made and marked if needed.

    As :func:`layout.open_archive`: a location that is neither empty nor an archive is refused,
    and without ``create`` a missing archive is an ``InputError``.
    """
    where = locate(root)
    if where.local is not None:
        layout.open_archive(where.local, create=create)
        return ArchiveStore(where)
    fs, marker = where.fs, posixpath.join(where.path, layout.MARKER)
    try:
        if fs.isfile(marker):
            return ArchiveStore(where)
        exists = fs.exists(where.path)
        if not create:
            problem = f"not a swarmtrack archive (no {layout.MARKER})" if exists else "no such archive"
            raise InputError(f"{where.text}: {problem}")
        if exists and fs.ls(where.path, detail=False):
            raise InputError(
                f"{where.text}: not empty and not a swarmtrack archive (no {layout.MARKER}); choose a new location"
            )
        record = {"format": "swarmtrack-archive", "version": layout.FORMAT_VERSION, "tables": layout.TABLES}
        fs.pipe_file(marker, (json.dumps(record, indent=2) + "\n").encode())
    except InputError:
        raise
    except Exception as err:  # the store refused (permissions, no such bucket, network)
        raise InputError(f"{where.text}: cannot open the archive ({type(err).__name__}: {err})") from None
    return ArchiveStore(where)
