"""truth.csv and tracks.csv: validated readers, the atomic truth writer, and
:class:`TracksWriter`, which writes tracks.csv in place frame by frame and flushes each frame
so that an interrupted run keeps every finished frame."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geometry.errors import located
from swarmtrack.io.atomic import PathLike, atomic_write_text
from swarmtrack.io.table import (
    COVARIANCE_COLUMNS,
    COVARIANCE_INDEX,
    FMT_COV,
    FMT_METRE,
    FMT_TIME,
    TRACK_COLUMNS,
    TRACK_STATUSES,
    TRUTH_COLUMNS,
    Problems,
    Table,
    array_column,
    bounded_column,
    check_times,
    check_unique,
    field_of,
    finite_column,
    format_rows,
    integer_column,
    read_csv,
)
from tracker.types import FrameResult, TrackStatus

if TYPE_CHECKING:  # only for annotations: the edge reads rig.names and each camera's fps and time_offset_s
    pass


def read_truth(path: PathLike) -> dict[str, np.ndarray]:
    """Read and validate a truth.csv.

    Returns
    -------
    dict with ``frame`` (T,) int64, ``time_s`` (T,) s, ``drone_id`` (T,) int64,
    ``position`` (T, 3) m, ``velocity`` (T, 3) m/s, world frame, and ``visible_views``
    (T,) int64 when the file has that column; rows sorted by ``(frame, drone_id)``.

    Raises
    ------
    InputError
        As :func:`read_detections` for the fields; also a drone twice in one frame,
        rows of one frame with different times, or time decreasing as frame increases.
    """
    table = read_csv(path, required=TRUTH_COLUMNS, optional=("visible_views",))
    problems = Problems(table)
    frame = integer_column(table, problems, "frame")
    time_s = finite_column(table, problems, "time")
    drone_id = integer_column(table, problems, "drone_id")
    position = np.stack([finite_column(table, problems, n) for n in ("x", "y", "z")], axis=1)
    velocity = np.stack([finite_column(table, problems, n) for n in ("vx", "vy", "vz")], axis=1)
    visible = None
    if table.has("visible_views"):
        visible = integer_column(table, problems, "visible_views")
        problems.flag(visible < 0, "visible_views", lambda i: f"must be >= 0, got {int(visible[i])}")
    problems.raise_first()
    check_times(table, frame, time_s, np.zeros_like(frame), lambda _: "")
    check_unique(table, frame, drone_id, "drone_id")
    order = np.lexsort((drone_id, frame))
    out = {"frame": frame, "time_s": time_s, "drone_id": drone_id, "position": position, "velocity": velocity}
    if visible is not None:
        out["visible_views"] = visible
    return {name: value[order] for name, value in out.items()}


def read_tracks(path: PathLike) -> dict[str, np.ndarray]:
    """Read and validate a tracks.csv.

    Returns
    -------
    dict with ``frame`` (M,) int64, ``time_s`` (M,) s, ``track_id`` (M,) int64,
    ``position`` (M, 3) m, ``velocity`` (M, 3) m/s, ``status`` (M,) str
    (``confirmed`` / ``coasting``) and, when the file has the six covariance columns,
    ``covariance`` (M, 3, 3) position covariance (m^2); sorted by ``(frame, track_id)``.

    Raises
    ------
    InputError
        Field problems as :func:`read_truth`; an unknown status; some but not all
        covariance columns; a negative variance; a track twice in one frame.
    """
    table = read_csv(path, required=TRACK_COLUMNS, optional=COVARIANCE_COLUMNS, strings=frozenset({"status"}))
    present = [name for name in COVARIANCE_COLUMNS if table.has(name)]
    if present and len(present) < len(COVARIANCE_COLUMNS):
        missing = ", ".join(n for n in COVARIANCE_COLUMNS if n not in present)
        raise located(f"covariance columns come all six or none; {missing} missing", path=path, row=1)
    problems = Problems(table)
    frame = integer_column(table, problems, "frame")
    time_s = finite_column(table, problems, "time")
    track_id = integer_column(table, problems, "track_id")
    position = np.stack([finite_column(table, problems, n) for n in ("x", "y", "z")], axis=1)
    velocity = np.stack([finite_column(table, problems, n) for n in ("vx", "vy", "vz")], axis=1)
    status = table.columns["status"]
    allowed = ", ".join(TRACK_STATUSES)
    problems.flag(
        ~np.isin(status, TRACK_STATUSES), "status", lambda i: f"must be one of {allowed}, got {str(status[i])!r}"
    )
    covariance = _covariance(table, problems) if present else None
    problems.raise_first()
    check_times(table, frame, time_s, np.zeros_like(frame), lambda _: "")
    check_unique(table, frame, track_id, "track_id")
    order = np.lexsort((track_id, frame))
    out = {
        "frame": frame,
        "time_s": time_s,
        "track_id": track_id,
        "position": position,
        "velocity": velocity,
        "status": status,
    }
    if covariance is not None:
        out["covariance"] = covariance
    return {name: value[order] for name, value in out.items()}


def _covariance(table: Table, problems: Problems) -> np.ndarray:
    cov = np.zeros((len(table), 3, 3))
    for name, (r, c) in zip(COVARIANCE_COLUMNS, COVARIANCE_INDEX):
        values = bounded_column(table, problems, name, 0.0) if r == c else finite_column(table, problems, name)
        cov[:, r, c] = cov[:, c, r] = values
    return cov


def write_truth(path: PathLike, truth_columns: object) -> None:
    """Write a truth.csv atomically, rows in the given order.

    Parameters
    ----------
    truth_columns : mapping or table object (e.g. ``scenarios.TruthTable``) with
        ``frame``, ``time_s`` (s), ``drone_id`` (T,), ``position`` (T, 3) m,
        ``velocity`` (T, 3) m/s and optional ``visible_views`` (T,), written last.
    """
    frame = array_column(truth_columns, "frame", (-1,), integer=True)
    n = frame.shape[0]
    time_s = array_column(truth_columns, "time_s", (n,))
    drone_id = array_column(truth_columns, "drone_id", (n,), integer=True)
    position = array_column(truth_columns, "position", (n, 3))
    velocity = array_column(truth_columns, "velocity", (n, 3))
    header = list(TRUTH_COLUMNS)
    row_format = ",".join(["%d", FMT_TIME, "%d"] + [FMT_METRE] * 6)
    cols = [frame.tolist(), time_s.tolist(), drone_id.tolist(), *position.T.tolist(), *velocity.T.tolist()]
    if field_of(truth_columns, "visible_views") is not None:
        header.append("visible_views")
        row_format += ",%d"
        cols.append(array_column(truth_columns, "visible_views", (n,), integer=True).tolist())
    atomic_write_text(path, ",".join(header) + "\n" + format_rows(row_format + "\n", cols))


#: with an origin: WGS84 latitude, longitude (degrees) and ellipsoidal height (m) of x, y, z
GEODETIC_COLUMNS = ("lat_deg", "lon_deg", "alt_m")
FMT_DEGREE = "%.9f"  # 1e-9 degree: 0.1 mm


class TracksWriter:
    """Writes tracks.csv frame by frame, flushing after each frame.

    The file is created (or truncated) at once, so a bad path fails before any
    tracking; it is written in place rather than atomically so that an interrupted
    run keeps every frame written so far.

    Parameters
    ----------
    path : the output file.
    with_covariance : add the six position covariance columns (m^2).
    origin : a ``swarmtrack.geodesy.GeodeticOrigin``; adds ``lat_deg, lon_deg, alt_m`` (WGS84,
        ellipsoidal height) of each row's position after the other columns.

    Raises
    ------
    InputError
        The file cannot be opened or written (the message names the path and the
        operating system's reason).

    Examples
    --------
    >>> with TracksWriter(out_path) as writer:  # doctest: +SKIP
    ...     for result in tracker.run(frames):
    ...         writer.write_frame(result)
    """

    def __init__(self, path: PathLike, *, with_covariance: bool = True, origin=None) -> None:
        self.path = str(path)
        self.with_covariance = with_covariance
        self.origin = origin
        self.rows_written = 0
        self._last_frame: int | None = None
        columns = TRACK_COLUMNS + (COVARIANCE_COLUMNS if with_covariance else ())
        fields = ["%d", FMT_TIME, "%d"] + [FMT_METRE] * 6 + ["%s"] + ([FMT_COV] * 6 if with_covariance else [])
        if origin is not None:  # additive: after every other column
            from swarmtrack.geodesy import require

            require()  # a missing pymap3d is one line before any tracking
            columns += GEODETIC_COLUMNS
            fields += [FMT_DEGREE, FMT_DEGREE, FMT_METRE]
        self._row_format = ",".join(fields) + "\n"
        try:
            self._file = open(path, "w", encoding="utf-8", newline="")
        except OSError as err:
            raise located(f"cannot open for writing: {err.strerror or err}", path=path) from None
        self._write(",".join(columns) + "\n")

    def __enter__(self) -> TracksWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._file.closed

    def close(self) -> None:
        self._file.close()

    def write_frame(self, result: FrameResult) -> None:
        """Append the confirmed and coasting tracks of ``result``, sorted by track id."""
        if self._last_frame is not None and result.frame <= self._last_frame:
            raise ValueError(f"frames must increase: frame {result.frame} after {self._last_frame}")
        self._last_frame = result.frame
        reported = np.flatnonzero(result.reported())
        order = np.argsort(result.track_ids[reported], kind="stable")
        keep = reported[order]
        status = np.asarray(result.status)[keep]
        if np.any((status != int(TrackStatus.CONFIRMED)) & (status != int(TrackStatus.COASTING))):
            raise ValueError(f"unknown track status values {np.unique(status).tolist()}")
        n = keep.size
        states = np.asarray(result.states)[keep]
        cols = [[result.frame] * n, [float(result.time_s)] * n, np.asarray(result.track_ids)[keep].tolist()]
        cols += states.T.tolist()
        cols.append(np.where(status == int(TrackStatus.CONFIRMED), "confirmed", "coasting").tolist())
        if self.with_covariance:
            P = np.asarray(result.covariances)[keep]
            cols += [P[:, r, c].tolist() for r, c in COVARIANCE_INDEX]
        if self.origin is not None:
            from swarmtrack.geodesy import enu_to_geodetic

            # converted in the tracker's row order, then sorted: the points a stream's message builder
            # converts too (a repeat enu_to_geodetic remembers); the conversion is per point
            geo = enu_to_geodetic(np.asarray(result.states)[reported, :3], self.origin)[order]
            cols += geo.T.tolist()
        self._write(format_rows(self._row_format, cols))
        self.rows_written += n

    def _write(self, text: str) -> None:
        try:
            self._file.write(text)
            self._file.flush()
        except OSError as err:
            raise located(f"cannot write: {err.strerror or err}", path=self.path) from None
