"""A rig of calibrated cameras, and the ``rig.json`` file format in and out.

The file format is specified in ``shared/spec/formats.md``: one JSON object with a
``cameras`` list; each camera has ``name``, ``width``, ``height``, ``K`` (3x3), ``R``
(3x3), ``t`` (3) and optionally ``dist`` (empty, or 4/5/8/12/14 numbers), ``fps`` and
``time_offset_s`` (seconds added to the camera's recorded times to put them on the rig's
common clock; absent means 0, and :func:`rig_to_dict` writes it only when non-zero) and
``dist_model`` (``opencv``, the default, or ``fisheye``; written only for ``fisheye``).
Unknown keys are allowed and ignored. Every error is one ``InputError`` line naming the
file, the camera (index and name) and the field, e.g.
``rig.json: cameras[1] (right): K: singular matrix (det=0)``.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from geometry.camera import Camera
from geometry.errors import InputError

_REQUIRED = ("width", "height", "K", "R", "t")


@dataclass(frozen=True)
class Rig:
    """An ordered set of uniquely named cameras.

    Parameters
    ----------
    cameras : tuple of Camera
        At least one camera; names must be unique. The order is the view order used
        by the tracker (view index ``v`` is ``cameras[v]``).
    origin_wgs84 : optional ``(lat_deg, lon_deg, alt_m)``: the WGS84 point at the world
        origin, the world frame being east-north-up there (rig.json ``origin``).
    start_time_utc : optional ISO 8601 UTC time of the recording's time 0 (rig.json
        ``start_time_utc``), for outputs that carry absolute times.
    """

    cameras: tuple[Camera, ...]
    origin_wgs84: tuple[float, float, float] | None = None
    start_time_utc: str | None = None

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        if not cams:
            raise InputError("cameras: a rig needs at least one camera")
        for i, cam in enumerate(cams):
            if not isinstance(cam, Camera):
                raise InputError(f"cameras[{i}]: expected a Camera, got {type(cam).__name__}")
        names = [c.name for c in cams]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"cameras: duplicate camera names {dup}")
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})

    @property
    def names(self) -> tuple[str, ...]:
        """Camera names in view order."""
        return tuple(c.name for c in self.cameras)

    def index(self, name: str) -> int:
        """View index of camera ``name``; ``InputError`` if the rig has no such camera."""
        try:
            return self._index[name]  # type: ignore[attr-defined]
        except KeyError:
            raise InputError(f"unknown camera {name!r}; the rig has {list(self.names)}") from None

    def camera(self, name: str) -> Camera:
        """The camera called ``name``; ``InputError`` if the rig has no such camera."""
        return self.cameras[self.index(name)]

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, view: int) -> Camera:
        return self.cameras[view]


# --------------------------------------------------------------------------- parsing
def _array(value: Any, field: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{field}: expected {_shape_words(shape)} of numbers, got {value!r}") from None
    if arr.shape != shape:
        raise InputError(f"{field}: must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{field}: must be finite, got {arr.tolist()}")
    return arr


def _shape_words(shape: tuple[int, ...]) -> str:
    return "a " + "x".join(str(s) for s in shape) + " array" if len(shape) > 1 else f"a list of {shape[0]}"


def _dist(value: Any) -> np.ndarray:
    if value is None:
        return np.zeros(0)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"dist: expected a list of numbers, got {value!r}") from None
    if arr.ndim != 1:
        raise InputError(f"dist: must be a flat list, got shape {arr.shape}")
    return arr


def _dist_model(value: Any) -> str:
    if not isinstance(value, str):
        raise InputError(f"dist_model: expected a string (opencv or fisheye), got {value!r}")
    return value


def _camera_from_dict(entry: Any, where: str) -> Camera:
    if not isinstance(entry, Mapping):
        raise InputError(f"{where}: expected a JSON object, got {type(entry).__name__}")
    name = entry.get("name")
    if not isinstance(name, str) or not name:
        raise InputError(
            f"{where}: name: "
            + ("missing required field" if name is None else f"must be a non-empty string, got {name!r}")
        )
    where = f"{where} ({name})"
    try:
        for key in _REQUIRED:
            if key not in entry:
                raise InputError(f"{key}: missing required field")
        for key in ("width", "height"):
            if isinstance(entry[key], bool) or not isinstance(entry[key], (int, float)):
                raise InputError(f"{key}: must be a positive integer, got {entry[key]!r}")
        fps = entry.get("fps")
        if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps)):
            raise InputError(f"fps: must be a positive number or null, got {fps!r}")
        return Camera(
            name=name,
            width=entry["width"],
            height=entry["height"],
            K=_array(entry["K"], "K", (3, 3)),
            dist=_dist(entry.get("dist")),
            R=_array(entry["R"], "R", (3, 3)),
            t=_array(entry["t"], "t", (3,)),
            fps=fps,
            time_offset_s=entry.get("time_offset_s", 0.0),
            dist_model=_dist_model(entry.get("dist_model", "opencv")),
        )
    except InputError as err:
        raise InputError(f"{where}: {err}") from err


def rig_from_dict(data: Any, *, source: str = "rig") -> Rig:
    """Build a :class:`Rig` from the parsed JSON of a rig file.

    Parameters
    ----------
    data : the decoded JSON value (should be an object with a ``cameras`` list).
    source : str
        Name used as the head of error messages (usually the file path).

    Raises
    ------
    InputError
        One line ``"<source>: cameras[i] (name): field: problem"``.
    """
    if not isinstance(data, Mapping):
        raise InputError(f"{source}: expected a JSON object at the top level, got {type(data).__name__}")
    cams = data.get("cameras")
    if cams is None:
        raise InputError(f"{source}: cameras: missing required field")
    if not isinstance(cams, list):
        raise InputError(f"{source}: cameras: expected a list, got {type(cams).__name__}")
    if not cams:
        raise InputError(f"{source}: cameras: no cameras (the list is empty)")
    cameras = tuple(_camera_from_dict(entry, f"{source}: cameras[{i}]") for i, entry in enumerate(cams))
    seen: dict[str, int] = {}
    for i, cam in enumerate(cameras):
        if cam.name in seen:
            raise InputError(
                f"{source}: cameras[{i}] ({cam.name}): name: duplicate camera name (also cameras[{seen[cam.name]}])"
            )
        seen[cam.name] = i
    return Rig(
        cameras,
        origin_wgs84=_origin(data.get("origin"), source),
        start_time_utc=_start_time(data.get("start_time_utc"), source),
    )


def _origin(value: Any, source: str) -> tuple[float, float, float] | None:
    """rig.json ``origin``: ``{"lat_deg": .., "lon_deg": .., "alt_m": ..}`` (alt_m optional, 0)."""
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise InputError(f"{source}: origin: expected an object with lat_deg, lon_deg[, alt_m], got {value!r}")
    out = []
    for key, low, high in (("lat_deg", -89.0, 89.0), ("lon_deg", -180.0, 180.0), ("alt_m", -11_000.0, 100_000.0)):
        v = value.get(key, 0.0 if key == "alt_m" else None)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{source}: origin: {key}: expected a finite number, got {v!r}")
        if not low <= v <= high:
            raise InputError(f"{source}: origin: {key}: must be in [{low:g}, {high:g}], got {v}")
        out.append(float(v))
    return (out[0], out[1], out[2])


def _start_time(value: Any, source: str) -> str | None:
    """rig.json ``start_time_utc``: ISO 8601 text with a time zone, kept as written."""
    if value is None:
        return None
    import datetime as dt

    try:
        when = dt.datetime.fromisoformat(value) if isinstance(value, str) else None
    except ValueError:
        when = None
    if when is None or when.tzinfo is None:
        raise InputError(
            f"{source}: start_time_utc: expected ISO 8601 with a time zone (e.g. 2025-06-01T12:00:00Z), got {value!r}"
        )
    return value


def rig_to_dict(rig: Rig) -> dict[str, Any]:
    """The JSON-ready dict of ``rig`` (inverse of :func:`rig_from_dict`, exact for floats)."""
    out = []
    for cam in rig.cameras:
        entry: dict[str, Any] = {
            "name": cam.name,
            "width": cam.width,
            "height": cam.height,
            "K": cam.K.tolist(),
            "dist": cam.dist.tolist(),
            "R": cam.R.tolist(),
            "t": cam.t.tolist(),
        }
        if cam.fps is not None:
            entry["fps"] = cam.fps
        if cam.time_offset_s != 0.0:
            entry["time_offset_s"] = cam.time_offset_s
        if cam.dist_model != "opencv":
            entry["dist_model"] = cam.dist_model
        out.append(entry)
    data: dict[str, Any] = {"cameras": out}
    if rig.origin_wgs84 is not None:
        data["origin"] = dict(zip(("lat_deg", "lon_deg", "alt_m"), rig.origin_wgs84))
    if rig.start_time_utc is not None:
        data["start_time_utc"] = rig.start_time_utc
    return data


def load_rig(path: str | os.PathLike[str]) -> Rig:
    """Read and validate a ``rig.json`` file.

    Raises
    ------
    InputError
        File missing or unreadable, invalid JSON (with line and column), or any
        camera field invalid; the message names the file, camera and field.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{p}: rig file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{p}: cannot read rig file: {err}") from err
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"{p}:{err.lineno}:{err.colno}: invalid JSON: {err.msg}") from err
    return rig_from_dict(data, source=str(p))


def save_rig(rig: Rig, path: str | os.PathLike[str]) -> None:
    """Write ``rig`` to ``path`` as JSON, atomically (temporary file + ``os.replace``)."""
    p = Path(path)
    text = json.dumps(rig_to_dict(rig), indent=2) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent if str(p.parent) else ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a rig file is meant to be shared
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


# --------------------------------------------------------------------------- plausibility
#: cameras closer than this (m) have no usable baseline: their rays to a point are parallel
TINY_BASELINE_M = 0.01

_PROBE_DEPTHS_M = np.geomspace(0.5, 5000.0, 25)  # depths along each camera's rays, m


def degenerate_rig_warnings(rig: Rig) -> list[str]:
    """One line per way the rig cannot triangulate (for the CLI to print as warnings).

    - two cameras at (nearly) the same place: baseline below ``TINY_BASELINE_M``;
    - a camera that shares no field of view with any other camera: no point 0.5-5000 m in
      front of it, along a 9 x 9 grid of its pixels, lies inside another camera's image.

    A rig with a single camera gets one line too: nothing can be triangulated from it.
    """
    cams = rig.cameras
    if len(cams) < 2:
        return [f"the rig has one camera ({cams[0].name!r}): no stereo, no 3D tracks"]
    lines = []
    for i in range(len(cams)):
        for j in range(i + 1, len(cams)):
            baseline = float(np.linalg.norm(cams[i].center_world - cams[j].center_world))
            if baseline < TINY_BASELINE_M:
                lines.append(
                    f"cameras {cams[i].name!r} and {cams[j].name!r} are {baseline:.3g} m apart (baseline under "
                    f"{TINY_BASELINE_M:g} m): this pair cannot triangulate"
                )
    for i, cam in enumerate(cams):
        probe = _probe_points(cam)
        if not any(other.is_visible(probe).any() for j, other in enumerate(cams) if j != i):
            lines.append(
                f"camera {cam.name!r} shares no field of view with any other camera (checked 0.5-5000 m in front "
                "of it): its detections can never be triangulated"
            )
    return lines


def _probe_points(cam: Camera) -> np.ndarray:
    """(81 * depths, 3) world points along a 9 x 9 grid of the camera's pixels."""
    u, v = np.meshgrid(np.linspace(0.0, cam.width, 9), np.linspace(0.0, cam.height, 9))
    with np.errstate(all="ignore"):
        origin, directions = cam.rays(np.stack([u.ravel(), v.ravel()], axis=1))
    points = origin + directions[:, None, :] * _PROBE_DEPTHS_M[None, :, None]
    points = points.reshape(-1, 3)
    return points[np.all(np.isfinite(points), axis=1)]
