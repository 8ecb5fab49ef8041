"""Rerun logging of a tracking run: the rig, detections, tracks, trails, plots, events.

Visualisation observes, never decides: the tracker knows nothing of this module; the
pipeline hands each frame's ``FrameDetections`` and ``FrameResult`` to a ``TrackSink``.

Two logging strategies (same entities, same content):

- offline (``live=False``, the default for ``mode="file"``): every frame is reduced to
  numpy arrays and buffered; ``close()`` sends them with ``send_columns`` in bulk, with
  one partitioned batch per frame (``.columns(...).partition(lengths)``).
- live (``live=True``, the default for ``spawn``/``connect``/``serve``): each frame is one
  ``log`` call per entity with all tracks of the frame in one batch (never one call per
  track); the per-track time series are buffered and sent in columns every
  ``plot_flush_frames`` frames, since they are one entity per track.

The entity tree and the default layout are in ``swarmtrack.rerun_blueprint``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Mapping, Protocol

import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation

from geometry.errors import InputError, located
from swarmtrack import rerun_blueprint as bp
from tracker.types import POS, VEL, FrameDetections, FrameResult, TrackEvent, TrackStatus

Mode = Literal["file", "spawn", "connect", "serve"]
MODES = ("file", "spawn", "connect", "serve")

GOLDEN_RATIO_CONJUGATE = 0.6180339887498949
UNASSIGNED_RGBA = np.array([150, 150, 150, 200], dtype=np.uint8)
MEASUREMENT_RGBA = np.array([170, 170, 170, 160], dtype=np.uint8)
TRUTH_RGBA = np.array([255, 255, 255, 150], dtype=np.uint8)
# Negative radii are UI points in Rerun: sizes independent of the scene scale.
RADIUS_UI = {TrackStatus.TENTATIVE: -2.5, TrackStatus.CONFIRMED: -5.0, TrackStatus.COASTING: -4.0}
LABEL_SUFFIX = {TrackStatus.TENTATIVE: "?", TrackStatus.CONFIRMED: "", TrackStatus.COASTING: " coast"}
EVENT_LEVELS = {"coasting": "WARN", "deleted": "WARN"}
DEFAULT_FPS = 30.0


class TrackSink(Protocol):
    """Where the pipeline hands each tracked frame; must not change what it is given."""

    def log_frame(self, detections: FrameDetections, result: FrameResult) -> None: ...

    def close(self) -> None: ...


# --------------------------------------------------------------------------- pure helpers


def check_rrd_path(path: str | Path | None) -> Path:
    """Check that ``path`` can be written as an .rrd file, before any work is done.

    Creates nothing that was not there (a probe file is removed again).

    Raises
    ------
    InputError
        One line naming the path: empty, a directory, missing or non-directory
        parent, or not writable.
    """
    if path is None or not str(path).strip():
        raise InputError("--rrd: no output path given")
    p = Path(path).expanduser()
    parent = p.parent
    if p.is_dir():
        raise located("is a directory, expected an .rrd file path", path=p)
    if not parent.exists():
        raise located(f"directory {parent} does not exist", path=p)
    if not parent.is_dir():
        raise located(f"{parent} is not a directory", path=p)
    existed = p.exists()
    try:
        with open(p, "ab"):
            pass
    except OSError as err:
        raise located(f"cannot write: {err.strerror or err}", path=p) from err
    if not existed:
        p.unlink(missing_ok=True)
    return p


def track_rgb(track_ids: np.ndarray) -> np.ndarray:
    """Stable colour per track id: golden-ratio hue steps, HSV (h, 0.75, 0.95) -> (M, 3) uint8."""
    h = (np.asarray(track_ids, dtype=np.float64) * GOLDEN_RATIO_CONJUGATE + 0.05) % 1.0
    s, v = 0.75, 0.95
    i = np.floor(h * 6.0).astype(int) % 6
    f = h * 6.0 - np.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    vv = np.full_like(h, v)
    pp = np.full_like(h, p)
    table = np.stack(
        [np.stack(c, axis=-1) for c in ((vv, t, pp), (q, vv, pp), (pp, vv, t), (pp, q, vv), (t, pp, vv), (vv, pp, q))]
    )  # (6, M, 3)
    rgb = table[i, np.arange(h.size)] if h.size else np.zeros((0, 3))
    return np.round(rgb * 255).astype(np.uint8)


def track_rgba(track_ids: np.ndarray, status: np.ndarray) -> np.ndarray:
    """Per-track RGBA: confirmed full colour; coasting half-desaturated, lighter alpha;
    tentative dimmed and faint. Returns (M, 4) uint8."""
    rgb = track_rgb(track_ids).astype(np.float64)
    status = np.asarray(status)
    grey = rgb.mean(axis=1, keepdims=True)
    coast = status == TrackStatus.COASTING
    tent = status == TrackStatus.TENTATIVE
    rgb[coast] = 0.45 * rgb[coast] + 0.55 * grey[coast]
    rgb[tent] = 0.55 * rgb[tent]
    alpha = np.where(tent, 110, np.where(coast, 170, 255))
    return np.concatenate([np.round(rgb), alpha[:, None]], axis=1).astype(np.uint8)


def track_labels(track_ids: np.ndarray, status: np.ndarray) -> np.ndarray:
    """Labels ``"<id>"`` (confirmed), ``"<id> coast"``, ``"<id>?"`` (tentative); (M,) str."""
    ids = np.char.mod("%d", np.asarray(track_ids, dtype=np.int64))
    suffix = np.array([LABEL_SUFFIX[TrackStatus(s)] for s in range(3)])[np.asarray(status, dtype=int)]
    return np.char.add(ids, suffix)


def track_radii(status: np.ndarray) -> np.ndarray:
    table = np.array([RADIUS_UI[TrackStatus(s)] for s in range(3)], dtype=np.float32)
    return table[np.asarray(status, dtype=int)]


def covariance_ellipsoids(cov_pos: np.ndarray, *, n_sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ellipsoid of a 3D position covariance, as Rerun's half sizes and rotation.

    With ``n_sigma=2`` this is the **2-sigma ellipsoid** ``x' P^-1 x = 4`` (it holds about
    74 % of the probability in 3D; 2.80 sigma would hold 95 %).

    Parameters
    ----------
    cov_pos : (M, 3, 3) position covariance, m^2, world frame.

    Returns
    -------
    half_sizes : (M, 3) m, ``n_sigma * sqrt(eigenvalues)`` along the local axes.
    quaternions : (M, 4) xyzw rotating the local axes onto the eigenvectors (det fixed to +1).
    valid : (M,) bool, rows whose covariance was finite (the others are zeros / identity).
    """
    cov = np.asarray(cov_pos, dtype=np.float64).reshape(-1, 3, 3)
    valid = np.isfinite(cov).all(axis=(1, 2))
    half = np.zeros((cov.shape[0], 3))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (cov.shape[0], 1))
    if valid.any():
        sym = 0.5 * (cov[valid] + np.swapaxes(cov[valid], 1, 2))
        eigvals, eigvecs = np.linalg.eigh(sym)
        flip = np.linalg.det(eigvecs) < 0  # eigenvectors are a reflection: make a rotation
        pass
        half[valid] = n_sigma * np.sqrt(np.clip(eigvals, 0.0, None))
        quat[valid] = Rotation.from_matrix(eigvecs).as_quat()  # scipy order is xyzw
    return half, quat, valid


def trail_segments(
    prev_ids: np.ndarray, prev_pos: np.ndarray, ids: np.ndarray, pos: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Segments from each track's previous position to its current one.

    Parameters
    ----------
    prev_ids : (P,) int64 sorted ascending; prev_pos : (P, 3).
    ids : (M,) int64; pos : (M, 3).

    Returns
    -------
    strips : (S, 2, 3) segments, world frame; rows : (S,) index into ``ids`` of each segment.
    """
    idx = np.searchsorted(prev_ids, ids)
    found = idx < prev_ids.size
    found[found] = prev_ids[idx[found]] == ids[found]
    rows = np.flatnonzero(found)
    strips = np.stack([prev_pos[idx[rows]], pos[rows]], axis=1) if rows.size else np.zeros((0, 2, 3))
    return strips, rows


def event_text(event: TrackEvent) -> str:
    text = f"track {event.track_id} {event.kind}"
    return f"{text}: {event.reason}" if event.reason else text


def _get(table: Any, name: str) -> np.ndarray:
    """A column of a truth table given as a mapping (``read_truth``) or an object (``TruthTable``)."""
    value = table[name] if isinstance(table, Mapping) else getattr(table, name)
    return np.asarray(value)


# --------------------------------------------------------------------------- emitters


class _Buffered:
    """Offline strategy: per-entity, per-frame arrays, sent as partitioned columns at the end."""

    def __init__(self) -> None:
        self._entities: dict[str, tuple[type, list[int], list[float], list[dict[str, np.ndarray]]]] = {}

    def emit(self, path: str, archetype: type, frame: int, time_s: float, fields: dict[str, np.ndarray]) -> None:
        entry = self._entities.setdefault(path, (archetype, [], [], []))
        entry[1].append(frame)
        entry[2].append(time_s)
        entry[3].append(fields)

    def send(self, rec: rr.RecordingStream) -> None:
        for path, (archetype, frames, times, rows) in self._entities.items():
            send_partitioned(rec, path, archetype, np.asarray(frames), np.asarray(times), rows)
        self._entities.clear()


def send_partitioned(
    rec: rr.RecordingStream,
    path: str,
    archetype: type,
    frames: np.ndarray,
    times_s: np.ndarray,
    rows: list[dict[str, np.ndarray]],
) -> None:
    """One ``send_columns`` for an entity: row ``i`` (frame ``frames[i]``) holds batch ``rows[i]``."""
    if not rows:
        return
    lengths = np.array([len(next(iter(r.values()))) for r in rows], dtype=np.int64)
    fields = {name: np.concatenate([r[name] for r in rows]) for name in rows[0]}
    rec.send_columns(
        path,
        indexes=[rr.TimeColumn(bp.FRAME_TIMELINE, sequence=frames), rr.TimeColumn(bp.TIME_TIMELINE, duration=times_s)],
        columns=archetype.columns(**fields).partition(lengths),
    )


class _Live:
    """Live strategy: one ``log`` per entity per frame, all instances in one batch."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self._rec = rec
        self._time: tuple[int, float] | None = None

    def emit(self, path: str, archetype: type, frame: int, time_s: float, fields: dict[str, np.ndarray]) -> None:
        if self._time != (frame, time_s):
            self._rec.set_time(bp.FRAME_TIMELINE, sequence=frame)
            self._rec.set_time(bp.TIME_TIMELINE, duration=time_s)
            self._time = (frame, time_s)
        self._rec.log(path, archetype(**fields))

    def send(self, rec: rr.RecordingStream) -> None:
        pass


@dataclass
class _SeriesBuffer:
    """Rows of the per-track time series not yet sent."""

    frames: list[np.ndarray]
    times: list[np.ndarray]
    ids: list[np.ndarray]
    values: dict[str, list[np.ndarray]]
    start_time_s: float = np.nan  # time of the first frame buffered

    @staticmethod
    def empty() -> "_SeriesBuffer":
        return _SeriesBuffer([], [], [], {m: [] for m in bp.METRICS})

    def __len__(self) -> int:
        return len(self.frames)


# --------------------------------------------------------------------------- the sink


class RerunSink:
    """Log a tracking run to Rerun (file, spawned viewer, remote viewer or own gRPC server).

    Parameters
    ----------
    rig : ``geometry.rig.Rig``; each camera needs ``name, width, height, K, R, t, center_world``.
    mode : ``"file"`` (write ``path``), ``"spawn"`` (start a local viewer), ``"connect"``
        (stream to a viewer at ``url``, default local), ``"serve"`` (own gRPC server;
        ``self.url`` says where; it lives until the process ends).
    path : .rrd file; required for ``"file"``; with ``"spawn"``/``"connect"`` the stream is
        also written there.
    live : per-frame logging (see module docstring); default: ``mode != "file"``.
    trail_secs : length of the visible trail (viewer window on the trail entity), s.
    truth : optional ground truth with columns ``frame, time_s, drone_id, position (T, 3)``
        (a ``read_truth`` dict or a ``TruthTable``); logged under ``/truth/drones``.
    velocity_arrow_secs : arrows show ``velocity * velocity_arrow_secs`` (m).
    plot_flush_secs : live mode sends the buffered time series once they span this
        many seconds (one ``send_columns`` per track and metric: cheap per frame, the
        plots lag by at most this much).
    """

    def __init__(
        self,
        rig: Any,
        *,
        mode: Mode = "file",
        path: str | Path | None = None,
        url: str | None = None,
        application_id: str = "swarmtrack",
        trail_secs: float = 3.0,
        truth: Any = None,
        live: bool | None = None,
        velocity_arrow_secs: float = 1.0,
        plot_flush_secs: float = 1.0,
    ) -> None:
        if mode not in MODES:
            raise InputError(f"rerun mode must be one of {', '.join(MODES)}, got {mode!r}")
        if not (np.isfinite(trail_secs) and trail_secs > 0):
            raise InputError(f"trail_secs must be a positive number of seconds, got {trail_secs!r}")
        if mode == "file" or path is not None:
            path = check_rrd_path(path)
        if mode == "serve" and path is not None:
            raise InputError("rerun mode 'serve' cannot also write an .rrd file; use 'connect' or 'file'")
        self.rig = rig
        self.mode = mode
        self.path = path
        self.live = (mode != "file") if live is None else bool(live)
        self.trail_secs = float(trail_secs)
        self.velocity_arrow_secs = float(velocity_arrow_secs)
        self.plot_flush_secs = float(plot_flush_secs)
        self.rig_center_world = np.mean([cam.center_world for cam in rig.cameras], axis=0)
        self.url: str | None = url
        self.rec = rr.RecordingStream(application_id)
        self._closed = False
        self._emitter: _Buffered | _Live = _Live(self.rec) if self.live else _Buffered()
        self._series = _SeriesBuffer.empty()
        self._events: list[TrackEvent] = []
        self._styled_ids: set[int] = set()
        self._prev_ids = np.zeros(0, dtype=np.int64)
        self._prev_pos = np.zeros((0, 3))
        self._open_sinks(url)
        self._log_static()
        if truth is not None:
            self._log_truth(truth)

    # ---- set-up

    def _open_sinks(self, url: str | None) -> None:
        blueprint = bp.default_blueprint(self.rig.names, trail_secs=self.trail_secs, fps=self._fps())
        if self.mode == "file":
            self.rec.save(self.path, default_blueprint=blueprint)
        elif self.mode == "serve":
            self.url = self.rec.serve_grpc(default_blueprint=blueprint)
        elif self.path is None and self.mode == "spawn":
            self.rec.spawn(default_blueprint=blueprint)
        elif self.path is None:
            self.rec.connect_grpc(url, default_blueprint=blueprint)
        else:  # a viewer and a file at once
            if self.mode == "spawn":
                self.rec.spawn(connect=False)
            self.rec.set_sinks(rr.GrpcSink(url), rr.FileSink(self.path), default_blueprint=blueprint)

    def _fps(self) -> float:
        rates = [cam.fps for cam in self.rig.cameras if getattr(cam, "fps", None)]
        return float(max(rates)) if rates else DEFAULT_FPS

    def _log_static(self) -> None:
        rec = self.rec
        # Styles shared by all instances of an entity: logged once, static; a one-element
        # batch applies to every instance, so the frames carry no constant columns.
        rec.log(bp.MEASUREMENTS, rr.Points3D.from_fields(colors=[MEASUREMENT_RGBA], radii=[-2.0]), static=True)
        rec.log(bp.TRUTH, rr.Points3D.from_fields(colors=[TRUTH_RGBA], radii=[-3.0]), static=True)
        rec.log(bp.TRAILS, rr.LineStrips3D.from_fields(radii=[-1.5]), static=True)
        rec.log(bp.VELOCITIES, rr.Arrows3D.from_fields(radii=[-1.0]), static=True)
        rec.log(bp.ELLIPSOIDS, rr.Ellipsoids3D.from_fields(line_radii=[-0.75]), static=True)
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(bp.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        centers = np.array([cam.center_world for cam in self.rig.cameras])
        extent = float(np.max(np.linalg.norm(centers - centers.mean(axis=0), axis=1))) if len(centers) > 1 else 0.0
        plane_m = float(np.clip(0.5 * extent, 0.2, 5.0)) if extent > 0 else 1.0
        for cam in self.rig.cameras:
            # OpenCV extrinsics x_cam = R X_world + t: the transform maps parent (world) to child (camera).
            rec.log(
                bp.camera_path(cam.name),
                rr.Transform3D(translation=np.asarray(cam.t), mat3x3=np.asarray(cam.R), relation=rr.TransformRelation.ChildFromParent),
                static=True,
            )
            rec.log(
                bp.image_path(cam.name),
                rr.Pinhole(image_from_camera=np.asarray(cam.K), resolution=[cam.width, cam.height], image_plane_distance=plane_m),
                static=True,
            )

    def _log_truth(self, truth: Any) -> None:
        frames = _get(truth, "frame").astype(np.int64)
        order = np.argsort(frames, kind="stable")
        frames = frames[order]
        times = _get(truth, "time_s").astype(np.float64)[order]
        ids = _get(truth, "drone_id").astype(np.int64)[order]
        pos = _get(truth, "position").astype(np.float64).reshape(-1, 3)[order]
        starts = np.flatnonzero(np.r_[True, frames[1:] != frames[:-1]]) if frames.size else np.zeros(0, int)
        lengths = np.diff(np.r_[starts, frames.size])
        self.rec.send_columns(
            bp.TRUTH,
            indexes=[rr.TimeColumn(bp.FRAME_TIMELINE, sequence=frames[starts]), rr.TimeColumn(bp.TIME_TIMELINE, duration=times[starts])],
            columns=rr.Points3D.columns(positions=pos, labels=np.char.add("truth ", np.char.mod("%d", ids))).partition(lengths),
        )

    # ---- per frame

    def log_frame(self, detections: FrameDetections, result: FrameResult) -> None:
        """Record one frame. Reads its inputs only; safe to call with any tracker output."""
        if self._closed:
            raise RuntimeError("RerunSink.log_frame called after close()")
        frame, time_s = int(result.frame), float(result.time_s)
        self._log_detections(detections, result, frame, time_s)
        self._log_tracks(result, frame, time_s)
        self._events.extend(result.events)
        if self.live:
            if self._events:
                self._send_events()
            if len(self._series) and time_s - self._series.start_time_s >= self.plot_flush_secs:
                self._send_series()

    def _log_detections(self, detections: FrameDetections, result: FrameResult, frame: int, time_s: float) -> None:
        emit = self._emitter.emit
        for name, view in detections.views.items():
            assigned = np.asarray(result.assignments.get(name, np.full(len(view), -1)), dtype=np.int64)
            if assigned.shape != (len(view),):
                raise ValueError(f"assignments[{name!r}] has shape {assigned.shape}, expected ({len(view)},)")
            colors = np.tile(UNASSIGNED_RGBA, (len(view), 1))
            hit = assigned >= 0
            colors[hit, :3] = track_rgb(assigned[hit])
            colors[hit, 3] = 255
            fields = {
                "centers": np.asarray(view.centers_px, dtype=np.float32).reshape(-1, 2),
                "half_sizes": 0.5 * np.asarray(view.sizes_px, dtype=np.float32).reshape(-1, 2),
                "colors": colors,
                "labels": np.char.mod("%.2f", np.asarray(view.scores, dtype=np.float64)),
            }
            emit(bp.detections_path(name), rr.Boxes2D, frame, time_s, fields)
        meas = np.asarray(result.measurements_world, dtype=np.float32).reshape(-1, 3)
        emit(
            bp.MEASUREMENTS,
            rr.Points3D,
            frame,
            time_s,
            {"positions": meas},
        )

    def _log_tracks(self, result: FrameResult, frame: int, time_s: float) -> None:
        emit = self._emitter.emit
        ids = np.asarray(result.track_ids, dtype=np.int64)
        status = np.asarray(result.status, dtype=np.int64)
        states = np.asarray(result.states, dtype=np.float64).reshape(-1, 6)
        pos, vel = states[:, POS], states[:, VEL]
        colors = track_rgba(ids, status)
        labels = track_labels(ids, status)
        emit(bp.TRACKS, rr.Points3D, frame, time_s, {"positions": pos.astype(np.float32), "colors": colors, "radii": track_radii(status), "labels": labels})
        order = np.argsort(ids, kind="stable")
        strips, rows = trail_segments(self._prev_ids, self._prev_pos, ids, pos)
        self._prev_ids, self._prev_pos = ids[order], pos[order]
        emit(bp.TRAILS, rr.LineStrips3D, frame, time_s, {"strips": strips.astype(np.float32), "colors": colors[rows]})
        emit(
            bp.VELOCITIES,
            rr.Arrows3D,
            frame,
            time_s,
            {"origins": pos.astype(np.float32), "vectors": (vel * self.velocity_arrow_secs).astype(np.float32), "colors": colors},
        )
        cov = np.asarray(result.covariances, dtype=np.float64).reshape(-1, 6, 6)[:, POS, POS]
        half, quat, valid = covariance_ellipsoids(cov, n_sigma=2.0)
        emit(
            bp.ELLIPSOIDS,
            rr.Ellipsoids3D,
            frame,
            time_s,
            {
                "centers": pos[valid].astype(np.float32),
                "half_sizes": half[valid].astype(np.float32),
                "quaternions": quat[valid].astype(np.float32),
                "colors": colors[valid],
            },
        )
        self._buffer_series(frame, time_s, ids, pos, vel, np.asarray(result.nis, dtype=np.float64))

    def _buffer_series(self, frame: int, time_s: float, ids: np.ndarray, pos: np.ndarray, vel: np.ndarray, nis: np.ndarray) -> None:
        s = self._series
        if not len(s):
            s.start_time_s = time_s
        s.frames.append(np.full(ids.size, frame, dtype=np.int64))
        s.times.append(np.full(ids.size, time_s))
        s.ids.append(ids)
        s.values["range"].append(np.linalg.norm(pos - self.rig_center_world, axis=1))
        s.values["speed"].append(np.linalg.norm(vel, axis=1))
        s.values["altitude"].append(pos[:, 2].copy())
        s.values["nis"].append(nis.reshape(ids.size))

    # ---- columnar sends

    def _send_series(self) -> None:
        s, self._series = self._series, _SeriesBuffer.empty()
        if not len(s):
            return
        ids = np.concatenate(s.ids)
        order = np.argsort(ids, kind="stable")  # keeps frame order within a track
        ids, frames, times = ids[order], np.concatenate(s.frames)[order], np.concatenate(s.times)[order]
        values = {m: np.concatenate(v)[order] for m, v in s.values.items()}
        starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]]) if ids.size else np.zeros(0, int)
        for lo, hi in zip(starts, np.r_[starts[1:], ids.size]):
            self._style_series(int(ids[lo]))
            for metric, vals in values.items():
                v = vals[lo:hi]
                keep = np.isfinite(v)  # NIS is NaN when the track was not updated
                if not keep.any():
                    continue
                self.rec.send_columns(
                    bp.plot_path(metric, int(ids[lo])),
                    indexes=[rr.TimeColumn(bp.FRAME_TIMELINE, sequence=frames[lo:hi][keep]), rr.TimeColumn(bp.TIME_TIMELINE, duration=times[lo:hi][keep])],
                    columns=rr.Scalars.columns(scalars=v[keep]),
                )

    def _style_series(self, track_id: int) -> None:
        if track_id in self._styled_ids:
            return
        self._styled_ids.add(track_id)
        color = track_rgb(np.array([track_id]))[0]
        for metric in bp.METRICS:
            self.rec.log(bp.plot_path(metric, track_id), rr.SeriesLines(colors=[color], names=[f"track {track_id}"]), static=True)

    def _send_events(self) -> None:
        events, self._events = self._events, []
        if not events:
            return
        self.rec.send_columns(
            bp.EVENTS,
            indexes=[
                rr.TimeColumn(bp.FRAME_TIMELINE, sequence=[e.frame for e in events]),
                rr.TimeColumn(bp.TIME_TIMELINE, duration=[e.time_s for e in events]),
            ],
            columns=rr.TextLog.columns(text=[event_text(e) for e in events], level=[EVENT_LEVELS.get(e.kind, "INFO") for e in events]),
        )

    # ---- images (hook for a later issue)

    def log_image(self, camera: str, frame: int, time_s: float, image: np.ndarray | bytes, *, color_model: str | None = None) -> None:
        """Log one camera image at ``/world/cameras/<camera>/image``.

        ``image``: an (H, W[, C]) array (``color_model`` e.g. ``"BGR"`` for OpenCV frames)
        or encoded bytes (JPEG/PNG). Logged immediately in both strategies.
        """
        self.rec.set_time(bp.FRAME_TIMELINE, sequence=int(frame))
        self.rec.set_time(bp.TIME_TIMELINE, duration=float(time_s))
        if isinstance(image, (bytes, bytearray)):
            self.rec.log(bp.image_path(camera), rr.EncodedImage(contents=bytes(image)))
        else:
            self.rec.log(bp.image_path(camera), rr.Image(image, color_model=color_model))
        if isinstance(self._emitter, _Live):
            self._emitter._time = (int(frame), float(time_s))

    # ---- end

    def close(self) -> None:
        """Send what is buffered and flush; the .rrd file is complete when this returns."""
        if self._closed:
            return
        self._closed = True
        self._emitter.send(self.rec)
        self._send_series()
        self._send_events()
        self.rec.flush()
        if self.mode != "serve":  # a served recording must stay reachable until the process ends
            self.rec.disconnect()

    def __enter__(self) -> "RerunSink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
