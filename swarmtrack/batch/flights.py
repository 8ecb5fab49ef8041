"""The flights of a batch: folders or manifest rows in, :class:`FlightSpec` values out, and on the
worker the check that a flight's files exist (:func:`resolve_inputs`).

A **flight folder** holds ``rig.json`` and either ``detections.csv`` or the camera recordings of
``swarmtrack simulate --render``: ``video/<camera>.<ext>`` files or ``images/<camera>/`` folders;
``truth.csv`` is optional. A folder without ``rig.json`` whose sub-folders are flight folders
stands for all of them.

A **manifest** is a CSV with a header: ``flight`` (the id, required), then per row either
``folder`` or ``rig`` with ``detections`` and optionally ``truth``; relative paths are relative to
the manifest's folder. Empty cells are absent values.

The manifest's own shape (its header, empty or repeated ids) is checked on the client: one
line and exit 2. Whether a row's files exist is checked where the flight runs, so that a row
pointing at nothing fails that flight only (recorded in its summary) and the others go on.

Folders, manifests and a manifest's cells may be fsspec URLs (``s3://bucket/flights/``; a
relative cell of a manifest at a URL is relative to the manifest's folder there). The worker
copies a flight's files from URLs to a local temporary folder (:func:`fetched_inputs`), so
the readers and the input hashes are those of a local flight, and messages name the URLs.
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
import posixpath
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from geometry.errors import InputError, located
from swarmtrack.archive.layout import check_flight_id
from swarmtrack.archive.urls import Location, is_url, locate

MANIFEST_COLUMNS = ("flight", "folder", "rig", "detections", "truth")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v")


@dataclass(frozen=True)
class FlightSpec:
    """One flight as named by the user: its id, where it came from (for messages) and its paths.

    ``fields`` maps ``folder`` / ``rig`` / ``detections`` / ``truth`` to paths (strings, as
    resolved against the manifest folder); ``origin`` is ``"<manifest>:<line>"`` or the folder.
    """

    flight: str
    origin: str
    fields: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class FlightInputs:
    """The existing files of one flight: rig, detections or per-camera recordings, truth."""

    rig: Path
    detections: Path | None
    truth: Path | None
    videos: dict[str, Path] = field(default_factory=dict)
    images: dict[str, Path] = field(default_factory=dict)
    #: local copy -> the URL it was fetched from (empty for a local flight)
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return "detections" if self.detections is not None else "video"

    def files(self) -> dict[str, Path]:
        """Every input file by role (image folders excluded), for hashing."""
        out = {"rig": self.rig}
        if self.detections is not None:
            out["detections"] = self.detections
        if self.truth is not None:
            out["truth"] = self.truth
        out.update({f"video:{name}": path for name, path in self.videos.items()})
        return out


def discover(paths: list[str] | list[Path]) -> list[FlightSpec]:
    """The flights named by ``paths`` (folders and manifests, local or URLs), in order; ids must
    be unique."""
    specs: list[FlightSpec] = []
    for given in paths:
        where = locate(given)
        if where.local is None:
            specs.extend(_remote_flights(where))
            continue
        path = where.local
        if path.is_dir():
            specs.extend(_folder_flights(path))
        elif path.suffix.lower() == ".csv" or path.is_file():
            specs.extend(read_manifest(path))
        else:
            raise located("no such flight folder or manifest", path=path)
    seen: dict[str, str] = {}
    for spec in specs:
        if spec.flight in seen:
            raise InputError(f"{spec.origin}: flight id {spec.flight!r} already given by {seen[spec.flight]}")
        seen[spec.flight] = spec.origin
    return specs


def _folder_flights(folder: Path) -> list[FlightSpec]:
    if (folder / "rig.json").exists():
        return [_folder_spec(folder)]
    subs = sorted(p for p in folder.iterdir() if p.is_dir() and (p / "rig.json").exists())
    if not subs:
        raise located("no rig.json here nor in any sub-folder: not a flight folder", path=folder)
    return [_folder_spec(p) for p in subs]


def _folder_spec(folder: Path) -> FlightSpec:
    name = folder.resolve().name
    return FlightSpec(check_flight_id(name, where=str(folder)), str(folder), {"folder": str(folder)})


def _remote_flights(where: Location) -> list[FlightSpec]:
    """The flights of a folder or manifest at a URL."""
    try:
        if where.is_dir():
            if where.child("rig.json").is_file():
                return [FlightSpec(check_flight_id(where.name, where=where.text), where.text, {"folder": where.text})]
            subs = sorted(
                s for s in where.fs.ls(where.path, detail=False) if where.fs.isfile(posixpath.join(s, "rig.json"))
            )
            if not subs:
                raise InputError(f"{where.text}: no rig.json here nor in any sub-folder: not a flight folder")
            children = [where.child(posixpath.basename(s.rstrip("/"))) for s in subs]
            return [FlightSpec(check_flight_id(c.name, where=c.text), c.text, {"folder": c.text}) for c in children]
        if not where.is_file():
            raise InputError(f"{where.text}: no such flight folder or manifest")
        text = where.read_bytes().decode("utf-8")
    except InputError:
        raise
    except Exception as err:  # the store refused (permissions, network) or the bytes are not UTF-8
        raise InputError(f"{where.text}: cannot read ({type(err).__name__}: {err})") from None
    return _manifest_rows(list(csv.reader(io.StringIO(text, newline=""))), where.text, posixpath.dirname(where.text))


def read_manifest(path: Path) -> list[FlightSpec]:
    """The rows of a manifest CSV as flights (paths resolved against its folder)."""
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError) as err:
        raise located(f"cannot read manifest: {getattr(err, 'strerror', None) or err}", path=path) from None
    return _manifest_rows(rows, path, str(path.parent))


def _manifest_rows(rows: list[list[str]], path: Path | str, base: str) -> list[FlightSpec]:
    """A manifest's rows (header first) as flights; relative cells are joined to ``base``."""
    if not rows:
        raise located("empty manifest: expected a header with flight and folder or rig, detections", path=path)
    header = [h.strip() for h in rows[0]]
    unknown = [h for h in header if h not in MANIFEST_COLUMNS]
    if unknown or "flight" not in header:
        problem = f"unknown column {unknown[0]!r}" if unknown else "no flight column"
        raise located(f"{problem}; manifest columns are {', '.join(MANIFEST_COLUMNS)}", path=path, row=1)
    if "folder" not in header and "rig" not in header:
        raise located("a manifest needs a folder column or rig and detections columns", path=path, row=1)
    specs = []
    for line, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise located(f"expected {len(header)} fields, got {len(row)}", path=path, row=line)
        cells = {h: cell.strip() for h, cell in zip(header, row) if cell.strip()}
        flight = cells.pop("flight", "")
        if not flight:
            raise located("empty flight id", path=path, row=line, field="flight")
        check_flight_id(flight, where=f"{path}:{line}: field flight")
        fields = {name: _resolved(base, value) for name, value in cells.items()}
        specs.append(FlightSpec(flight, f"{path}:{line}", fields))
    return specs


def _resolved(base: str, value: str) -> str:
    """A manifest cell as a path or URL: URLs and absolute paths as they are, others under ``base``."""
    if is_url(value) or os.path.isabs(value):
        return value
    return posixpath.join(base, value) if is_url(base) else str(Path(base) / value)


@contextlib.contextmanager
def fetched_inputs(spec: FlightSpec) -> Iterator[FlightInputs]:
    """The flight's files on this machine: local ones checked in place, those at URLs copied into
    a temporary folder that lives as long as the block."""
    fields = {name: _local_text(value) for name, value in spec.fields.items()}
    spec = FlightSpec(spec.flight, spec.origin, fields)
    if not any(is_url(value) for value in fields.values()):
        yield resolve_inputs(spec)
        return
    with tempfile.TemporaryDirectory(prefix=f"swarmtrack-inputs-{spec.flight}.") as tmp:
        yield _fetch(spec, Path(tmp))


def _local_text(value: str) -> str:
    """A ``file://`` URL as its local path; anything else as it is."""
    if not is_url(value):
        return value
    local = locate(value).local
    return str(local) if local is not None else value


def _fetch(spec: FlightSpec, tmp: Path) -> FlightInputs:
    sources: dict[str, str] = {}

    def copy(where: Location, local: Path) -> Path:
        local.parent.mkdir(parents=True, exist_ok=True)
        try:
            where.fs.get_file(where.path, str(local))
        except Exception as err:  # the store refused (permissions, network)
            raise InputError(f"{where.text}: cannot read ({type(err).__name__}: {err})") from None
        sources[str(local)] = where.text
        return local

    if "folder" in spec.fields:
        folder = locate(spec.fields["folder"])
        where = spec.origin if spec.origin == folder.text else f"{spec.origin}: field folder"
        if not folder.is_dir():
            raise InputError(f"{where}: no such folder {folder.text!r}")
        for name in ("rig.json", "detections.csv", "truth.csv"):
            if folder.child(name).is_file():
                copy(folder.child(name), tmp / name)
        for sub in ("video", "images"):
            if folder.child(sub).is_dir():
                for path in folder.fs.find(folder.child(sub).path):
                    rel = posixpath.relpath(path, folder.path)
                    copy(Location(posixpath.join(folder.text, rel), folder.fs, path, None), tmp / rel)
        local = FlightSpec(spec.flight, spec.origin, {"folder": str(tmp)})
        inputs = _folder_inputs(local, tmp, where=where, shown=folder.text)
        return FlightInputs(inputs.rig, inputs.detections, inputs.truth, inputs.videos, inputs.images, sources)
    fields: dict[str, str] = {}
    for name, value in spec.fields.items():
        if not is_url(value):
            fields[name] = value
            continue
        where_field = locate(value)
        if not where_field.is_file():
            raise InputError(f"{spec.origin}: field {name}: no such file {value!r}")
        fields[name] = str(copy(where_field, tmp / name / where_field.name))
    inputs = resolve_inputs(FlightSpec(spec.flight, spec.origin, fields))
    return FlightInputs(inputs.rig, inputs.detections, inputs.truth, sources=sources)


def resolve_inputs(spec: FlightSpec) -> FlightInputs:
    """The flight's files, checked to exist; ``InputError`` names the manifest row or folder and field."""
    if "folder" in spec.fields:
        return _folder_inputs(spec, Path(spec.fields["folder"]))
    rig = _existing(spec, "rig", required=True)
    detections = _existing(spec, "detections", required=True)
    return FlightInputs(rig=rig, detections=detections, truth=_existing(spec, "truth", required=False))  # type: ignore[arg-type]


def _existing(spec: FlightSpec, name: str, *, required: bool) -> Path | None:
    value = spec.fields.get(name)
    if value is None:
        if required:
            raise InputError(f"{spec.origin}: field {name}: missing (give folder, or rig and detections)")
        return None
    path = Path(value)
    if not path.is_file():
        raise InputError(f"{spec.origin}: field {name}: no such file {value!r}")
    return path


def _folder_inputs(
    spec: FlightSpec, folder: Path, *, where: str | None = None, shown: str | None = None
) -> FlightInputs:
    """The files of a local flight folder; ``where`` and ``shown`` name it in messages (default
    the origin and the folder)."""
    if where is None:
        where = f"{spec.origin}" if spec.origin == str(folder) else f"{spec.origin}: field folder"
    shown = str(folder) if shown is None else shown
    if not folder.is_dir():
        raise InputError(f"{where}: no such folder {shown!r}")
    rig = folder / "rig.json"
    if not rig.is_file():
        raise InputError(f"{where}: no rig.json in {shown!r}")
    truth = folder / "truth.csv"
    truth_path = truth if truth.is_file() else None
    detections = folder / "detections.csv"
    if detections.is_file():
        return FlightInputs(rig=rig, detections=detections, truth=truth_path)
    videos = {p.stem: p for p in sorted((folder / "video").glob("*")) if p.suffix.lower() in VIDEO_SUFFIXES}
    images = {p.name: p for p in sorted((folder / "images").glob("*")) if p.is_dir()}
    if not videos and not images:
        raise InputError(f"{where}: neither detections.csv nor video/<camera>.mp4 nor images/<camera>/ in the folder")
    return FlightInputs(rig=rig, detections=None, truth=truth_path, videos=videos, images=images)
