"""The archive's three tables as Arrow: their schemas, how a flight's columns become them, and
the Parquet encodings that keep them small.

``tracks``: the columns of tracks.csv (``docs/formats.md``) with the same values. Times and the
metre columns are ``DECIMAL(18, 6)``: exactly the six decimals tracks.csv writes (µs, µm,
µm/s), stored as 64-bit integers with delta encoding; rows are sorted by ``(track_id, frame)``
so that consecutive values of a track differ little and the deltas pack into a few bits. The
covariance columns are float64 (tracks.csv writes 9 significant digits) with byte-stream-split
encoding. Everything is zstd-compressed.

``events``: one row per tracker lifecycle event (``tracker.types.TrackEvent``): ``time`` (s),
``frame``, ``track_id``, ``kind`` (born, confirmed, coasting, lost, reacquired, deleted),
``reason``.

``summary``: one row per flight (:data:`SUMMARY_FIELDS`).

The flight id is not a column of the files: it is the partition key (``flight=<id>/``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarmtrack.archive.extra import require
from swarmtrack.io.atomic import atomic_output, jsonable

_MICRO = 10**6
DECIMAL_COLUMNS = ("time", "x", "y", "z", "vx", "vy", "vz")
COVARIANCE_COLUMNS = ("var_x", "var_y", "var_z", "cov_xy", "cov_xz", "cov_yz")
_COV_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))

#: summary column -> Arrow type name; metrics are null without truth, error null when ok
SUMMARY_FIELDS: dict[str, str] = {
    "status": "string",  # ok | failed
    "error": "string",  # the one-line error of a failed flight
    "kind": "string",  # detections | video
    "duration_s": "float64",  # last frame time - first frame time
    "frames": "int64",
    "cameras": "int64",
    "drones": "int64",  # distinct truth drone ids (null without truth)
    "tracks": "int64",  # distinct track ids reported
    "track_rows": "int64",
    "events": "int64",
    "mota": "float64",
    "motp_m": "float64",
    "idf1": "float64",
    "id_switches": "int64",
    "fragmentations": "int64",
    "mostly_tracked": "int64",
    "mostly_lost": "int64",
    "position_rmse_m": "float64",
    "velocity_rmse_mps": "float64",
    "metrics_json": "string",  # every figure of swarmtrack eval (its --json)
    "settings_json": "string",
    "version": "string",
    "input_hashes_json": "string",  # input file -> sha256
    "key": "string",  # sha256 of inputs, settings and version: a rerun skips a flight whose key is unchanged
    "wall_s": "float64",  # seconds the flight took on its worker
    "cpu_s": "float64",  # CPU seconds (user + system) of the worker process during the flight
    "worker": "string",
    "finished_utc": "string",  # ISO 8601
}

#: eval summary key -> summary column
METRIC_COLUMNS = {
    "mota": "mota",
    "motp_m": "motp_m",
    "idf1": "idf1",
    "num_switches": "id_switches",
    "num_fragmentations": "fragmentations",
    "mostly_tracked": "mostly_tracked",
    "mostly_lost": "mostly_lost",
    "position_rmse_m": "position_rmse_m",
    "velocity_rmse_mps": "velocity_rmse_mps",
}


def _pa() -> Any:
    return require("pyarrow")


def tracks_schema() -> Any:
    pa = _pa()
    dec = pa.decimal64(18, 6)
    fields = [("frame", pa.int64()), ("time", dec), ("track_id", pa.int64())]
    fields += [(name, dec) for name in ("x", "y", "z", "vx", "vy", "vz")]
    fields += [("status", pa.string())] + [(name, pa.float64()) for name in COVARIANCE_COLUMNS]
    return pa.schema(fields)


def events_schema() -> Any:
    pa = _pa()
    return pa.schema(
        [
            ("time", pa.float64()),
            ("frame", pa.int64()),
            ("track_id", pa.int64()),
            ("kind", pa.string()),
            ("reason", pa.string()),
        ]
    )


def summary_schema() -> Any:
    pa = _pa()
    return pa.schema([(name, getattr(pa, kind)()) for name, kind in SUMMARY_FIELDS.items()])


def _decimal(values: np.ndarray) -> Any:
    """(N,) float64 (values read from six-decimal text) as DECIMAL(18, 6), exactly those decimals."""
    pa = _pa()
    micro = np.round(np.asarray(values, dtype=np.float64) * _MICRO).astype(np.int64)
    return pa.Array.from_buffers(pa.decimal64(18, 6), micro.size, [None, pa.py_buffer(micro.tobytes())])


def tracks_table(tracks: Mapping[str, np.ndarray]) -> Any:
    """The ``tracks`` table of the columns :func:`swarmtrack.io.read_tracks` returns.

    Rows sorted by ``(track_id, frame)``; covariance columns are null when the file had none.
    """
    pa = _pa()
    order = np.lexsort((tracks["frame"], tracks["track_id"]))
    n = order.size
    cols: dict[str, Any] = {"frame": pa.array(tracks["frame"][order], pa.int64())}
    cols["time"] = _decimal(tracks["time_s"][order])
    cols["track_id"] = pa.array(tracks["track_id"][order], pa.int64())
    for k, name in enumerate(("x", "y", "z")):
        cols[name] = _decimal(tracks["position"][order, k])
    for k, name in enumerate(("vx", "vy", "vz")):
        cols[name] = _decimal(tracks["velocity"][order, k])
    cols["status"] = pa.array(np.asarray(tracks["status"])[order].astype(str).tolist(), pa.string())
    cov = tracks.get("covariance")
    for name, (r, c) in zip(COVARIANCE_COLUMNS, _COV_INDEX):
        cols[name] = pa.array(cov[order, r, c], pa.float64()) if cov is not None else pa.nulls(n, pa.float64())
    return pa.table(cols, schema=tracks_schema())


def events_table(events: Sequence[Any]) -> Any:
    """The ``events`` table of ``tracker.types.TrackEvent`` values, in the order given."""
    pa = _pa()
    cols = {
        "time": pa.array([float(e.time_s) for e in events], pa.float64()),
        "frame": pa.array([int(e.frame) for e in events], pa.int64()),
        "track_id": pa.array([int(e.track_id) for e in events], pa.int64()),
        "kind": pa.array([str(e.kind) for e in events], pa.string()),
        "reason": pa.array([str(e.reason) for e in events], pa.string()),
    }
    return pa.table(cols, schema=events_schema())


def summary_table(row: Mapping[str, Any]) -> Any:
    """The one-row ``summary`` table; keys outside :data:`SUMMARY_FIELDS` are an error."""
    pa = _pa()
    unknown = set(row) - set(SUMMARY_FIELDS)
    if unknown:
        raise ValueError(f"summary: unknown fields {sorted(unknown)}")
    values = {name: [_plain(row.get(name))] for name in SUMMARY_FIELDS}
    return pa.table(values, schema=summary_schema())


def _plain(value: Any) -> Any:
    value = jsonable(value)
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True)
    return value


def write_table(table: Any, path: Path) -> None:
    """Write ``table`` as one Parquet file at ``path`` (atomically), with the encodings above."""
    pq = require("pyarrow.parquet")
    pa = _pa()
    floats = [f.name for f in table.schema if f.type == pa.float64()]
    decimals = [f.name for f in table.schema if pa.types.is_decimal(f.type)]
    # frame counts up within a track: its deltas are 1s; the decimals' are small (smooth motion)
    sorted_frames = ["frame"] if decimals and "frame" in table.schema.names else []
    delta = {name: "DELTA_BINARY_PACKED" for name in decimals + sorted_frames}
    with atomic_output(path) as tmp:
        pq.write_table(
            table,
            tmp,
            compression="zstd",
            compression_level=9,
            use_dictionary=[f.name for f in table.schema if f.name not in delta and f.name not in floats],
            use_byte_stream_split=floats or False,
            column_encoding=delta or None,
            store_decimal_as_integer=True,
            write_statistics=True,
        )


def read_summary_row(path: Path) -> dict[str, Any] | None:
    """The summary row stored at ``path``, or None when there is none (or it cannot be read)."""
    if not path.is_file():
        return None
    pq = require("pyarrow.parquet")
    try:
        rows = pq.read_table(path).to_pylist()
    except Exception:  # a damaged file is as good as none: the flight is computed again
        return None
    return rows[0] if len(rows) == 1 else None
