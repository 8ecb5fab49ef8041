"""Rendered camera images of a simulated flight: the bridge from ``scenarios`` to ``detection.render``.

For every rig camera and truth frame this draws the drones the camera sees (in front,
inside the image, not occluded by the scenario) over one sky per camera, with a
rotor-to-rotor span of ``drone_size_m * f / depth`` px, plus a few look-alikes (birds,
planes, helicopters) that fly straight across the view. Images go to
``<out>/images/<camera>/<frame:06d>.jpg`` (read back with ``--images camera=folder``), or
with ``fmt="mp4"`` to ``<out>/video/<camera>.mp4`` (MPEG-4 Part 2 at the rig's frame rate;
``--video camera=file``), and the drawn boxes to ``<out>/render_truth.csv``:

    frame,time_s,camera,drone_id,x1,y1,x2,y2,visible_fraction

(raw pixels of the tight box of the drawn sprite, in ``detection``'s convention: pixel k spans
[k, k + 1), so a box centre is the rig's OpenCV pixel coordinate + 0.5; ``visible_fraction``
is the part not hidden by nearer drones, trees or the image edge). Deterministic by ``seed``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from detection.render import LOOKALIKE_KINDS, SKY_KINDS, Lookalike, SkyScene, make_scene, render_frame
from geometry.errors import InputError
from geometry.rig import Rig
from scenarios.sensors import Occlusion, visibility
from scenarios.tables import TruthTable
from swarmtrack.io import atomic_write_text, make_folder

RENDER_TRUTH_COLUMNS = ("frame", "time_s", "camera", "drone_id", "x1", "y1", "x2", "y2", "visible_fraction")


@dataclass(frozen=True)
class _Flyer:
    """A look-alike on a straight line across one camera's image: centre (px) at frame 0 and px/frame."""

    kind: str
    start_px: np.ndarray
    step_px: np.ndarray
    span_px: float

    def at(self, frame: int) -> Lookalike:
        c = self.start_px + frame * self.step_px
        return Lookalike(
            self.kind, (float(c[0]), float(c[1])), self.span_px, float(np.arctan2(self.step_px[1], self.step_px[0]))
        )


def _flyers(width: int, height: int, n: int, n_frames: int, rng: np.random.Generator) -> list[_Flyer]:
    out = []
    for _ in range(n):
        kind = str(rng.choice(LOOKALIKE_KINDS))
        span = float(rng.uniform(6, 20) if kind == "bird" else rng.uniform(12, 45))
        a, b = rng.uniform((0, 0), (width, 0.7 * height), (2, 2))  # the upper sky, edge to edge
        out.append(_Flyer(kind, a, (b - a) / max(n_frames - 1, 1), span))
    return out


@dataclass(frozen=True)
class RenderOptions:
    """``sky``: one of ``detection.render.SKY_KINDS`` for every camera (None: drawn from the seed);
    ``lookalikes``: non-drone flyers per camera; ``quality``: JPEG quality 1-100; ``fmt``:
    ``"jpg"`` (an image folder per camera) or ``"mp4"`` (a video file per camera); ``trees``:
    a tree line along the bottom of every view (True), of none (False), or of some, drawn
    from the seed (None). Trees hide low drones from one camera or both, which makes the
    flight harder than its scenario: two drones each seen by one camera only can pair up
    into a ghost that no two-view geometry can refute."""

    drone_size_m: float = 0.35
    sky: str | None = None
    lookalikes: int = 2
    quality: int = 92
    fmt: str = "jpg"
    trees: bool | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.drone_size_m) and self.drone_size_m > 0):
            raise InputError(f"render: drone size must be > 0 m, got {self.drone_size_m!r}")
        if self.sky is not None and self.sky not in SKY_KINDS:
            raise InputError(f"render: sky must be one of {', '.join(SKY_KINDS)}, got {self.sky!r}")
        if not (isinstance(self.lookalikes, int) and 0 <= self.lookalikes <= 100):
            raise InputError(f"render: look-alikes per camera must be an integer in [0, 100], got {self.lookalikes!r}")
        if not (isinstance(self.quality, int) and 1 <= self.quality <= 100):
            raise InputError(f"render: JPEG quality must be an integer in [1, 100], got {self.quality!r}")
        if self.fmt not in ("jpg", "mp4"):
            raise InputError(f"render: format must be jpg or mp4, got {self.fmt!r}")


class _ImageFolder:
    def __init__(self, folder: Path, quality: int) -> None:
        self.path, self.quality = folder, quality
        make_folder(folder)

    def write(self, frame: int, image: np.ndarray) -> None:
        _write_jpeg(self.path / f"{frame:06d}.jpg", image, self.quality)

    def close(self) -> None:
        pass


class _VideoFile:
    def __init__(self, path: Path, fps: float, size: tuple[int, int]) -> None:
        make_folder(path.parent)
        self.path = path
        self._writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), float(fps), size)
        if not self._writer.isOpened():
            raise InputError(f"{path}: cannot open an mp4 video writer (OpenCV without FFmpeg?)")

    def write(self, frame: int, image: np.ndarray) -> None:
        self._writer.write(image)

    def close(self) -> None:
        self._writer.release()


def render_scenario(
    rig: Rig,
    truth: TruthTable,
    out: Path,
    *,
    seed: int,
    options: RenderOptions = RenderOptions(),
    occlusions: Sequence[Occlusion] = (),
    progress: Callable[[], None] | None = None,
) -> RenderResult:
    """Render every truth frame for every camera; returns the image folders (or video files)
    and the truth's visible-view counts as drawn.

    Truth frames must be 0, 1, 2, ... (one image per frame, so an image folder read at the
    rig's fps gives back the truth times).
    """
    frames = np.unique(truth.frame)
    if frames.size and not np.array_equal(frames, np.arange(frames.size)):
        raise InputError("render: truth frames must run 0, 1, 2, ... without gaps")
    seen = visibility(rig, truth.position, truth.time_s, truth.drone_id, occlusions)  # (C, T)
    root = np.random.default_rng([int(seed), 0x52454E44])  # 'REND'
    sky_kind = options.sky or str(root.choice(SKY_KINDS))
    n_drones = int(truth.drone_id.max()) + 1 if len(truth) else 0
    yaw0, yaw_rate = root.uniform(0, np.pi, n_drones), root.uniform(-0.02, 0.02, n_drones)  # rad, rad/frame
    squash = root.uniform(0.35, 0.8, n_drones)
    scenes, flyers, rngs = {}, {}, {}
    sinks: dict[str, _ImageFolder | _VideoFile] = {}
    fps = float(1.0 / np.median(np.diff(np.unique(truth.time_s)))) if frames.size > 1 else 30.0
    for k, cam in enumerate(rig.cameras):
        rng = np.random.default_rng([int(seed), 0x52454E44, k])
        scenes[cam.name] = make_scene(cam.width, cam.height, rng, kind=sky_kind, tree_line=options.trees)
        flyers[cam.name] = _flyers(cam.width, cam.height, options.lookalikes, frames.size, rng)
        rngs[cam.name] = rng
        if options.fmt == "mp4":
            sinks[cam.name] = _VideoFile(out / "video" / f"{cam.name}.mp4", cam.fps or fps, (cam.width, cam.height))
        else:
            sinks[cam.name] = _ImageFolder(out / "images" / cam.name, options.quality)
    try:
        rows_out = _render_all(
            rig, truth, frames, seen, scenes, flyers, rngs, sinks, options, yaw0, yaw_rate, squash, progress
        )
    finally:
        for sink in sinks.values():
            sink.close()
    _write_csv_atomic(out / "render_truth.csv", RENDER_TRUTH_COLUMNS, [r[:-1] for r in rows_out])
    views = np.zeros(len(truth), np.int64)  # cameras whose image really shows the drone
    for row in rows_out:
        views[int(row[-1])] += float(row[8]) >= VISIBLE_SHARE  # type: ignore[call-overload, arg-type]
    return RenderResult({name: sink.path for name, sink in sinks.items()}, views)


#: a drone counts as seen in an image when at least this share of its sprite shows
VISIBLE_SHARE = 0.25


@dataclass(frozen=True)
class RenderResult:
    """Where the images went (camera -> folder or video file) and, per truth row, how many
    cameras' images show the drone (>= ``VISIBLE_SHARE`` of it visible): the truth's
    ``visible_views`` once trees and nearer drones hide some."""

    paths: dict[str, Path]
    visible_views: np.ndarray


def _render_all(
    rig,
    truth,
    frames,
    seen,
    scenes,
    flyers,
    rngs,
    sinks,
    options,
    yaw0,
    yaw_rate,
    squash,
    progress,
) -> list[list[object]]:
    starts = np.searchsorted(truth.frame, frames, side="left")
    ends = np.searchsorted(truth.frame, frames, side="right")
    rows_out: list[list[object]] = []
    for f, a, b in zip(frames.tolist(), starts, ends):
        for k, cam in enumerate(rig.cameras):
            rows = np.arange(a, b)[seen[k, a:b]]
            pos = truth.position[rows]
            ids = truth.drone_id[rows]
            depth = cam.to_camera(pos)[:, 2]
            centers = cam.project(pos) + 0.5  # OpenCV pixel centres (k) -> detection's pixel areas (k + 0.5)
            spans = options.drone_size_m * cam.focal_px / depth
            rendered = _render_one(
                scenes[cam.name],
                centers,
                spans,
                depth,
                rngs[cam.name],
                [fl.at(f) for fl in flyers[cam.name]],
                yaw0[ids] + yaw_rate[ids] * f,
                squash[ids],
            )
            sinks[cam.name].write(f, rendered.image)
            t = float(truth.time_s[a])
            for i, (d, r) in enumerate(zip(ids.tolist(), rows.tolist())):
                x1, y1, x2, y2 = rendered.boxes_xyxy_px[i].tolist()
                rows_out.append(
                    [
                        f,
                        f"{t:.6f}",
                        cam.name,
                        d,
                        f"{x1:.2f}",
                        f"{y1:.2f}",
                        f"{x2:.2f}",
                        f"{y2:.2f}",
                        f"{rendered.visible_fraction[i]:.3f}",
                        r,
                    ]
                )
        if progress is not None:
            progress()
    return rows_out


def _render_one(scene: SkyScene, centers, spans, depth, rng, lookalikes, yaw, squash):
    return render_frame(
        scene,
        centers.reshape(-1, 2),
        spans,
        depth,
        rng,
        lookalikes=lookalikes,
        yaw_rad=yaw,
        squash=squash,
        noise_std=2.0,
    )


def _write_jpeg(path: Path, image: np.ndarray, quality: int) -> None:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise InputError(f"{path}: JPEG encoding failed")
    try:
        path.write_bytes(buf.tobytes())
    except OSError as err:
        raise InputError(f"{path}: cannot write: {err.strerror or err}") from None


def _write_csv_atomic(path: Path, header: Sequence[str], rows: list[list[object]]) -> None:
    text = io.StringIO()
    w = csv.writer(text)
    w.writerow(header)
    w.writerows(rows)
    atomic_write_text(path, text.getvalue())


@dataclass(frozen=True)
class RenderTruth:
    """``render_truth.csv`` as columns: frame (R,), camera (R,) str, drone_id (R,), boxes (R, 4) raw px
    xyxy, visible (R,) fraction."""

    frame: np.ndarray
    camera: np.ndarray
    drone_id: np.ndarray
    boxes: np.ndarray
    visible: np.ndarray


def read_render_truth(path: Path) -> RenderTruth:
    """Read ``render_truth.csv``; a bad row is a one-line InputError naming the line and field."""
    frame, camera, drone, boxes, visible = [], [], [], [], []
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in RENDER_TRUTH_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise InputError(f"{path}: missing column {missing[0]!r}")
            for line, row in enumerate(reader, start=2):
                field = "frame"
                try:
                    frame.append(int(row[field]))
                    field = "drone_id"
                    drone.append(int(row[field]))
                    box = []
                    for field in ("x1", "y1", "x2", "y2"):
                        box.append(float(row[field]))
                    field = "visible_fraction"
                    visible.append(float(row[field]))
                except (TypeError, ValueError):
                    raise InputError(f"{path}:{line}: field {field!r}: not a number: {row.get(field)!r}") from None
                if not np.all(np.isfinite(box)):
                    raise InputError(f"{path}:{line}: box is not finite")
                boxes.append(box)
                camera.append(row["camera"])
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror or err}") from None
    return RenderTruth(
        np.asarray(frame, np.int64),
        np.asarray(camera, np.str_),
        np.asarray(drone, np.int64),
        np.asarray(boxes, np.float64).reshape(-1, 4),
        np.asarray(visible, np.float64),
    )
