"""``assets.json``: protected zones, validated once against one schema.

The schema is ``swarmtrack/schema/assets.schema.json`` (JSON Schema 2020-12, checked with
:mod:`jsonschema`); what a schema cannot say — unique names, a polygon with area, an
altitude band with ``min < max``, finite numbers — is checked here after it. Every error is
one line naming the file and the field: ``assets.json: field zones[1].radius_m: ...``.

Two forms are read (docs/stream.md): the zone document ``{"version": 1, "horizon_s": 10,
"zones": [...]}`` of spheres and polygon prisms, and a bare list of points
``[{"name", "position": [x, y, z], "radius_m"}]`` (or ``{"assets": [...]}``), whose points
become sphere zones (radius 0 allowed). Streams (threat, alerts) and the report read the
same :class:`Assets`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from geometry.errors import InputError, located
from swarmtrack.io.atomic import PathLike

if TYPE_CHECKING:  # jsonschema is imported where a file is validated: a run without assets skips it
    import jsonschema

ASSETS_VERSION = 1
DEFAULT_HORIZON_S = 10.0
SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schema" / "assets.schema.json"


@dataclass(frozen=True)
class SphereZone:
    """A protected point with a keep-out radius: ``center_m`` (3,) world m, ``radius_m`` (m;
    > 0 in the zone form, ≥ 0 for a listed point)."""

    name: str
    center_m: np.ndarray
    radius_m: float


@dataclass(frozen=True)
class PolygonZone:
    """A vertical prism: polygon ``vertices_m`` (K, 2) in world x/y (m, K ≥ 3, simple), between
    ``min_alt_m`` and ``max_alt_m`` in world z (either may be infinite)."""

    name: str
    vertices_m: np.ndarray
    min_alt_m: float
    max_alt_m: float


Zone = Union[SphereZone, PolygonZone]  # noqa: UP007 (a runtime alias, used in isinstance)


@dataclass(frozen=True)
class Assets:
    """The zones of an ``assets.json`` and the alert horizon (s)."""

    zones: tuple[Zone, ...]
    horizon_s: float = DEFAULT_HORIZON_S

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(z.name for z in self.zones)


def load_assets(path: PathLike) -> Assets:
    """Read and validate an ``assets.json`` (either form); ``InputError`` naming file and field."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise InputError(f"{path}: cannot read assets file: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: cannot read assets file: not UTF-8 text ({err.reason})") from None
    try:
        data = json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as err:
        raise InputError(f"{path}:{err.lineno}: invalid JSON: {err.msg}") from None
    except ValueError as err:
        raise InputError(f"{path}: invalid JSON: {err}") from None
    return assets_from_dict(data, source=str(path))


def assets_from_dict(data: Any, *, source: str = "assets.json") -> Assets:
    """Validate an already-parsed ``assets.json`` document of either form (see the module)."""
    if isinstance(data, list) or (isinstance(data, dict) and "assets" in data and "zones" not in data):
        return _from_points(data, source)
    _validate(data, _validator("#"), source)
    zones = tuple(_zone(z, source, f"zones[{i}]") for i, z in enumerate(data["zones"]))
    _check_unique(zones, source, "zones[{}].name")
    horizon = float(data.get("horizon_s", DEFAULT_HORIZON_S))
    if not math.isfinite(horizon):
        raise located(f"must be finite and > 0, got {horizon}", path=source, field="horizon_s")
    return Assets(zones=zones, horizon_s=horizon)


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


def _from_points(data: Any, source: str) -> Assets:
    prefix = ""
    if isinstance(data, dict):
        extra = sorted(set(data) - {"assets"})
        if extra:
            raise located(
                f"unknown key {extra[0]!r}; a point list object holds only 'assets'", path=source, field=extra[0]
            )
        data, prefix = data["assets"], "assets"
    _validate(data, _validator("#/$defs/point_list"), source, prefix=prefix)
    zones = tuple(
        SphereZone(p["name"], np.array(p["position"], dtype=np.float64), float(p.get("radius_m", 0.0))) for p in data
    )
    _check_unique(zones, source, prefix + "[{}].name")
    return Assets(zones=zones)


@lru_cache(maxsize=4)
def _validator(pointer: str) -> jsonschema.protocols.Validator:
    import jsonschema

    schema = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    if pointer != "#":
        schema = {"$ref": pointer, "$defs": schema["$defs"]}
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def _validate(data: Any, validator: Any, source: str, *, prefix: str = "") -> None:
    """The most relevant schema error as one line naming the field."""
    import jsonschema

    error = jsonschema.exceptions.best_match(validator.iter_errors(data))
    if error is None:
        return
    path = list(error.absolute_path)
    message = error.message
    if error.validator == "additionalProperties" and isinstance(error.instance, dict):
        allowed = set(error.schema.get("properties", {}))
        extra = sorted(set(error.instance) - allowed)
        if extra:  # name the unknown key itself: a typo must not silently drop a zone
            path.append(extra[0])
            message = f"unknown key; allowed: {sorted(allowed)}"
    raise located(message, path=source, field=_field_name(prefix, path) or None)


def _field_name(prefix: str, path: Sequence[Any]) -> str:
    out = prefix
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _zone(raw: dict[str, Any], source: str, where: str) -> Zone:
    """A zone the schema accepted, with the checks a schema cannot make."""
    if raw["kind"] == "sphere":
        center = _finite(raw["center_m"], source, f"{where}.center_m")
        radius = float(raw["radius_m"])
        if not math.isfinite(radius):
            raise located(f"must be finite and > 0, got {radius}", path=source, field=f"{where}.radius_m")
        return SphereZone(raw["name"], center, radius)
    xy = np.stack([_finite(v, source, f"{where}.vertices_m[{k}]") for k, v in enumerate(raw["vertices_m"])])
    x, y = xy[:, 0], xy[:, 1]
    if abs(0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))) < 1e-9:
        raise located("polygon has zero area", path=source, field=f"{where}.vertices_m")
    lo, hi = float(raw.get("min_alt_m", -math.inf)), float(raw.get("max_alt_m", math.inf))
    if not lo < hi:
        raise located(f"min_alt_m ({lo}) must be < max_alt_m ({hi})", path=source, field=f"{where}.max_alt_m")
    return PolygonZone(raw["name"], xy, lo, hi)


def _finite(values: list[float], source: str, field: str) -> np.ndarray:
    out = np.array(values, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise located(f"must be finite, got {values!r}", path=source, field=field)
    return out


def _check_unique(zones: tuple[Zone, ...], source: str, field: str) -> None:
    seen: set[str] = set()
    for i, z in enumerate(zones):
        if z.name in seen:
            raise located(f"duplicate zone name {z.name!r}", path=source, field=field.format(i))
        seen.add(z.name)
