"""EUROCONTROL ASTERIX category 062 (SDPS system tracks) from tracker output.

One CAT062 record per reported track per frame, in datablocks of at most ``max_bytes``. The
record carries, in UAP order:

- I062/010 data source (SAC, SIC), I062/015 service identification;
- I062/070 time of track information (UTC time of day, 1/128 s);
- I062/105 WGS84 position (``swarmtrack.geodesy``), I062/185 Cartesian velocity (x east,
  y north, m/s), I062/130 geometric altitude (WGS84 height, ft) and I062/220 rate of climb
  (ft/min). Barometric altitude (I062/135) is not sent: a camera rig measures no pressure;
  I062/080's MRH says the geometric altitude is the reliable one;
- I062/040 track number (the track ID modulo 65536);
- I062/080 track status, four octets: monosensor (MON), source triangulation (SRC=3), CNF
  (0: confirmed), TSB on a track's first message, TSE on its last (the track was lost or
  deleted: the record repeats its last state), CST when coasting;
- I062/500 estimated accuracies from the covariance: APC (σx, σy, m), COV
  (``sign(Pxy)·sqrt(|Pxy|)``, m), APW (σlat, σlon, degrees), AGA (σ height, ft), ATV (σvx,
  σvy, m/s), ARC (σ rate of climb, ft/min).

The layout, scales and bit widths come from libasterix's CAT062 edition 1.20 specification
(``asterix.generated.Cat_062_1_20``, the ``[asterix]`` extra). libasterix builds a record in
~5 ms, far too slow for 1000 tracks per frame, so ``encode_records`` packs them with numpy
from that spec; ``reference_records`` builds the same records with libasterix itself, and a
test checks the bytes are equal. Values beyond an item's range saturate at its limit (an
accuracy of 40 km or a climb of 8 m/s σ, never a wrapped number).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from geometry.errors import InputError
from swarmtrack.geodesy import GeodeticOrigin, enu_to_geodetic, metres_per_degree

CATEGORY = 62
EDITION = "1.20"
FT_M = 0.3048
#: default payload limit of one UDP datagram: one datablock per datagram, no IP fragmentation
UDP_MAX_BYTES = 1400
_SECONDS_PER_DAY = 86_400


def _spec() -> Any:
    """libasterix's CAT062 edition 1.20 (import takes ~3 s: only when an ASTERIX stream is opened)."""
    try:
        import asterix.generated as gen
    except ImportError:
        raise InputError("ASTERIX output needs libasterix: pip install 'swarmtrack[asterix]'") from None
    spec = getattr(gen, "Cat_062_1_20", None)
    if spec is None:
        raise InputError("ASTERIX output needs libasterix with CAT062 edition 1.20: pip install 'swarmtrack[asterix]'")
    return spec


@dataclass(frozen=True)
class DataSource:
    """I062/010 and I062/015: system area code, system identification code, service id (0..255 each)."""

    sac: int
    sic: int
    service_id: int = 1

    def __post_init__(self) -> None:
        for name in ("sac", "sic", "service_id"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
                raise InputError(f"ASTERIX {name.upper()}: must be an integer in 0..255, got {value!r}")


def parse_sac_sic(text: str, *, service_id: int = 1) -> DataSource:
    """``"SAC,SIC"`` or ``"SAC/SIC"`` (integers 0..255) -> ``DataSource``; ``InputError`` otherwise."""
    parts = text.replace("/", ",").split(",")
    try:
        sac, sic = (int(p, 0) for p in parts)
    except ValueError:
        raise InputError(f"--sac-sic: expected SAC,SIC (integers 0..255), got {text!r}") from None
    try:
        return DataSource(sac, sic, service_id)
    except InputError as err:
        raise InputError(f"--sac-sic {text!r}: {err}") from None


@dataclass(frozen=True)
class Cat062Columns:
    """K records' values in ASTERIX units (degrees, ft, ft/min, m, m/s, s; flags 0/1), (K,) each."""

    time_of_day_s: float
    track_number: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    altitude_ft: np.ndarray
    climb_ftpm: np.ndarray
    tentative: np.ndarray
    first: np.ndarray
    last: np.ndarray
    coasting: np.ndarray
    sigma_x_m: np.ndarray
    sigma_y_m: np.ndarray
    cov_xy_m: np.ndarray
    sigma_lat_deg: np.ndarray
    sigma_lon_deg: np.ndarray
    sigma_alt_ft: np.ndarray
    sigma_vx_mps: np.ndarray
    sigma_vy_mps: np.ndarray
    sigma_climb_ftpm: np.ndarray

    def __len__(self) -> int:
        return int(self.track_number.size)


def columns_from_tracks(
    *,
    time_of_day_s: float,
    track_ids: np.ndarray,
    states: np.ndarray,
    covariances: np.ndarray,
    coasting: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    origin: GeodeticOrigin,
    limits: dict[str, float],
    geodetic: np.ndarray | None = None,
) -> Cat062Columns:
    """The record values of K tracks: states (K, 6) ``[x, y, z, vx, vy, vz]`` (ENU, m, m/s),
    covariances (K, 6, 6), flags (K,) bool; ``limits``: the largest value per column (``item_limits``);
    ``geodetic``: the positions' (K, 3) ``enu_to_geodetic`` when already at hand."""
    geo = enu_to_geodetic(states[:, :3], origin) if geodetic is None else geodetic
    m_lat, m_lon = metres_per_degree(origin)
    var = np.diagonal(covariances, axis1=1, axis2=2)
    sigma = np.sqrt(np.maximum(var, 0.0))
    pxy = covariances[:, 0, 1]
    k = len(track_ids)

    def cap(name: str, values: np.ndarray) -> np.ndarray:
        lim = limits[name]
        return np.clip(values, -lim if name in _SIGNED else 0.0, lim)

    return Cat062Columns(
        time_of_day_s=float(time_of_day_s),
        track_number=np.asarray(track_ids, np.int64) & 0xFFFF,
        lat_deg=geo[:, 0],
        lon_deg=geo[:, 1],
        vx_mps=cap("vx_mps", states[:, 3]),
        vy_mps=cap("vy_mps", states[:, 4]),
        altitude_ft=cap("altitude_ft", geo[:, 2] / FT_M),
        climb_ftpm=cap("climb_ftpm", states[:, 5] / FT_M * 60.0),
        tentative=np.zeros(k, bool),
        first=np.asarray(first, bool),
        last=np.asarray(last, bool),
        coasting=np.asarray(coasting, bool),
        sigma_x_m=cap("sigma_x_m", sigma[:, 0]),
        sigma_y_m=cap("sigma_y_m", sigma[:, 1]),
        cov_xy_m=cap("cov_xy_m", np.sign(pxy) * np.sqrt(np.abs(pxy))),
        sigma_lat_deg=cap("sigma_lat_deg", sigma[:, 1] / m_lat),
        sigma_lon_deg=cap("sigma_lon_deg", sigma[:, 0] / m_lon),
        sigma_alt_ft=cap("sigma_alt_ft", sigma[:, 2] / FT_M),
        sigma_vx_mps=cap("sigma_vx_mps", sigma[:, 3]),
        sigma_vy_mps=cap("sigma_vy_mps", sigma[:, 4]),
        sigma_climb_ftpm=cap("sigma_climb_ftpm", sigma[:, 5] / FT_M * 60.0),
    )


# ----------------------------------------------------------------------------- the spec

_SIGNED = {"vx_mps", "vy_mps", "altitude_ft", "climb_ftpm", "cov_xy_m"}
# column -> (item, subitem path) of a quantity in the CAT062 spec
_QUANTITIES = {
    "lat_deg": ("105", "LAT"),
    "lon_deg": ("105", "LON"),
    "vx_mps": ("185", "VX"),
    "vy_mps": ("185", "VY"),
    "altitude_ft": ("130", None),
    "climb_ftpm": ("220", None),
    "time_of_day_s": ("070", None),
    "sigma_x_m": ("500", "APC/X"),
    "sigma_y_m": ("500", "APC/Y"),
    "cov_xy_m": ("500", "COV"),
    "sigma_lat_deg": ("500", "APW/LAT"),
    "sigma_lon_deg": ("500", "APW/LON"),
    "sigma_alt_ft": ("500", "AGA"),
    "sigma_vx_mps": ("500", "ATV/X"),
    "sigma_vy_mps": ("500", "ATV/Y"),
    "sigma_climb_ftpm": ("500", "ARC"),
}
_UNITS = {"deg": "°", "ft": "ft", "ftpm": "ft/min", "m": "m", "mps": "m/s", "s": "s"}


def _unit(column: str) -> str:
    return _UNITS[column.rsplit("_", 1)[1]]


@dataclass(frozen=True)
class _Quantity:
    lsb: float
    bits: int
    signed: bool


def _element(variation: Any, path: str | None) -> Any:
    """The Element variation at ``path`` ("SUB" or "SUB/SUBSUB") below ``variation``."""
    for name in path.split("/") if path else ():
        items = variation.cv_items_list
        found = None
        for entry in items:
            nsp = entry if not isinstance(entry, tuple) else getattr(entry[0], "cv_non_spare", None)
            if nsp is not None and getattr(nsp, "cv_name", None) == name:
                found = nsp
        if found is None:
            raise ImportError(f"libasterix CAT062 {EDITION}: no subitem {name} (spec changed)")
        variation = found.cv_rule.cv_variation
    return variation


def _quantities(spec: Any) -> dict[str, _Quantity]:
    """Scale (LSB), width and signedness of every quantity column, read from the spec; checks the units."""
    out = {}
    for column, (item, path) in _QUANTITIES.items():
        var = _element(spec.cv_record.cv_items_dict[item].cv_rule.cv_variation, path)
        content = var.cv_rule.cv_content
        if getattr(content, "cv_unit", None) != _unit(column):
            raise ImportError(f"libasterix CAT062 {EDITION}: I062/{item} {path or ''} is not in {_unit(column)}")
        out[column] = _Quantity(float(content.cv_lsb), int(var.cv_bit_size), content.cv_signedness.__name__ == "Signed")
    return out


def item_limits(quantities: dict[str, _Quantity]) -> dict[str, float]:
    """The largest value each column can carry (its unit), from the item widths."""
    return {c: q.lsb * ((1 << (q.bits - 1)) - 1 if q.signed else (1 << q.bits) - 1) for c, q in quantities.items()}


# ----------------------------------------------------------------------------- encoders


def _track_status(c: Cat062Columns, k: int) -> tuple:
    """I062/080 of record ``k``: four octets (the last, with CST, ends the item)."""
    return (
        (("MON", 1), ("SPI", 0), ("MRH", 1), ("SRC", 3), ("CNF", int(c.tentative[k])), None),
        (("SIM", 0), ("TSE", int(c.last[k])), ("TSB", int(c.first[k])), 0, 0, 0, 0, None),
        (0, 0, 0, 0, 0, None),
        (("CST", int(c.coasting[k])), 0, 0, 0, 0, 0, 0, None),
    )


def reference_records(c: Cat062Columns, source: DataSource) -> list[bytes]:
    """The K records built by libasterix itself (slow: ~5 ms each; for tests and checks)."""
    spec = _spec()
    out = []
    for k in range(len(c)):

        def q(column: str, k: int = k) -> tuple[float, str]:
            value = getattr(c, column)
            return (float(value if np.ndim(value) == 0 else value[k]), _unit(column))

        record = spec.cv_record.create(
            {
                "010": (("SAC", source.sac), ("SIC", source.sic)),
                "015": source.service_id,
                "070": q("time_of_day_s"),
                "105": (("LAT", q("lat_deg")), ("LON", q("lon_deg"))),
                "185": (("VX", q("vx_mps")), ("VY", q("vy_mps"))),
                "040": int(c.track_number[k]),
                "080": _track_status(c, k),
                "130": q("altitude_ft"),
                "220": q("climb_ftpm"),
                "500": {
                    "APC": (("X", q("sigma_x_m")), ("Y", q("sigma_y_m"))),
                    "COV": q("cov_xy_m"),
                    "APW": (("LAT", q("sigma_lat_deg")), ("LON", q("sigma_lon_deg"))),
                    "AGA": q("sigma_alt_ft"),
                    "ATV": (("X", q("sigma_vx_mps")), ("Y", q("sigma_vy_mps"))),
                    "ARC": q("sigma_climb_ftpm"),
                },
            }
        )
        out.append(record.unparse().to_bytes())
    return out


class Cat062Encoder:
    """Packs CAT062 records (see the module docstring) with numpy, from libasterix's spec.

    Parameters
    ----------
    origin : geodetic position of the world origin.
    source : SAC, SIC and service id.
    epoch_utc_ns : UTC time (ns since the Unix epoch) of frame time 0 (I062/070 is its time of day);
        when omitted it is fixed at the first frame so that frame carries the current time.
    """

    def __init__(self, *, origin: GeodeticOrigin, source: DataSource, epoch_utc_ns: int | None = None) -> None:
        spec = _spec()
        self.origin, self.source, self.epoch_utc_ns = origin, source, epoch_utc_ns
        self.quantities = _quantities(spec)
        self.limits = item_limits(self.quantities)
        self._fspec = self._record_fspec(spec)
        fields: list[tuple] = [("fspec", f"V{len(self._fspec)}"), ("sac", "u1"), ("sic", "u1"), ("service", "u1")]
        fields += [("tod", "u1", (3,)), ("lat", ">i4"), ("lon", ">i4"), ("vx", ">i2"), ("vy", ">i2")]
        fields += [("number", ">u2"), ("status", "u1", (4,)), ("alt", ">i2"), ("climb", ">i2")]
        fields += [("acc_fspec", "u1", (2,)), ("sx", ">u2"), ("sy", ">u2"), ("cov", ">i2"), ("slat", ">u2")]
        fields += [("slon", ">u2"), ("salt", "u1"), ("svx", "u1"), ("svy", "u1"), ("sclimb", "u1")]
        self._dtype = np.dtype(fields)
        self.seen: set[int] = set()

    @staticmethod
    def _record_fspec(spec: Any) -> bytes:
        """The FSPEC of a record holding this encoder's items, as libasterix writes it."""
        zero = Cat062Columns(0.0, *(np.zeros(1) for _ in range(20)))
        record = reference_records(zero, DataSource(0, 0, 0))[0]
        n = next(i for i, b in enumerate(record) if not b & 1) + 1
        return record[:n]

    def time_of_day_s(self, time_s: float) -> float:
        """UTC seconds since midnight of frame time ``time_s`` (s)."""
        if self.epoch_utc_ns is None:
            self.epoch_utc_ns = time.time_ns() - int(round(time_s * 1e9))
        ns = self.epoch_utc_ns + int(round(time_s * 1e9))
        return (ns % (_SECONDS_PER_DAY * 1_000_000_000)) / 1e9

    def columns(
        self,
        time_s: float,
        track_ids: np.ndarray,
        states: np.ndarray,
        covariances: np.ndarray,
        *,
        coasting: np.ndarray,
        last: np.ndarray | None = None,
        geodetic: np.ndarray | None = None,
        seen: set[int] | None = None,
        first: np.ndarray | None = None,
    ) -> Cat062Columns:
        """Record values of K tracks at frame time ``time_s``; ``first`` (TSB) from the tracks in
        ``seen`` (a consumer's tracks sent before, updated; default this encoder's ``seen``), unless given."""
        ids = np.asarray(track_ids, np.int64).tolist()
        if first is None:
            sent = self.seen if seen is None else seen
            first = np.array([i not in sent for i in ids], bool)
            sent.update(ids)
        return columns_from_tracks(
            time_of_day_s=self.time_of_day_s(time_s),
            track_ids=np.asarray(track_ids, np.int64),
            states=np.asarray(states, float).reshape(-1, 6),
            covariances=np.asarray(covariances, float).reshape(-1, 6, 6),
            coasting=np.asarray(coasting, bool),
            first=first,
            last=np.zeros(len(ids), bool) if last is None else np.asarray(last, bool),
            origin=self.origin,
            limits=self.limits,
            geodetic=geodetic,
        )

    def _ints(self, column: str, values: Any) -> np.ndarray:
        """``round(value / lsb)`` as libasterix rounds (half to even), as int64."""
        return np.rint(np.asarray(values, float) / self.quantities[column].lsb).astype(np.int64)

    def encode_records(self, c: Cat062Columns) -> list[bytes]:
        """The K records, byte for byte ``reference_records``'s."""
        return self.record_bytes(self.pack(c)) if len(c) else []

    def record_bytes(self, packed: np.ndarray) -> list[bytes]:
        """The records of ``pack``'s array, one ``bytes`` each."""
        return cast(list[bytes], packed.view(np.dtype((np.void, self._dtype.itemsize))).tolist())

    @staticmethod
    def set_first(packed: np.ndarray, first: np.ndarray) -> np.ndarray:
        """A copy of ``pack``'s records (TSB clear) with I062/080's TSB set where ``first`` (K,) holds."""
        out = packed.copy()
        out["status"][:, 1] |= np.asarray(first, np.uint8) << 5
        return out

    def pack(self, c: Cat062Columns) -> np.ndarray:
        """The K records as one structured array (``record_bytes`` gives their bytes)."""
        k = len(c)
        r = np.zeros(k, self._dtype)
        r["fspec"] = self._fspec
        r["sac"], r["sic"], r["service"] = self.source.sac, self.source.sic, self.source.service_id
        tod = int(self._ints("time_of_day_s", c.time_of_day_s)) % (_SECONDS_PER_DAY * 128)
        r["tod"] = np.frombuffer(tod.to_bytes(3, "big"), np.uint8)
        for name, column in (("lat", "lat_deg"), ("lon", "lon_deg"), ("vx", "vx_mps"), ("vy", "vy_mps")):
            r[name] = self._ints(column, getattr(c, column))
        r["number"] = c.track_number
        status = r["status"]
        status[:, 0] = 0b1_0_1_011_0_1 | c.tentative.astype(np.uint8) << 1  # MON SPI MRH SRC=3 CNF FX
        status[:, 1] = c.last.astype(np.uint8) << 6 | c.first.astype(np.uint8) << 5 | 1  # SIM TSE TSB ... FX
        status[:, 2] = 1  # AMA MD4 ME MI MD5 all 0, FX
        status[:, 3] = c.coasting.astype(np.uint8) << 7  # CST ... , no FX: the item ends
        r["alt"], r["climb"] = self._ints("altitude_ft", c.altitude_ft), self._ints("climb_ftpm", c.climb_ftpm)
        r["acc_fspec"] = (0b1111_0101, 0b1000_0000)  # APC COV APW AGA - ATV - FX; ARC
        for name, column in (
            ("sx", "sigma_x_m"),
            ("sy", "sigma_y_m"),
            ("cov", "cov_xy_m"),
            ("slat", "sigma_lat_deg"),
            ("slon", "sigma_lon_deg"),
            ("salt", "sigma_alt_ft"),
            ("svx", "sigma_vx_mps"),
            ("svy", "sigma_vy_mps"),
            ("sclimb", "sigma_climb_ftpm"),
        ):
            r[name] = self._ints(column, getattr(c, column))
        return r


def datablocks(records: list[bytes], *, max_bytes: int = 65_535) -> list[bytes]:
    """CAT062 datablocks (CAT, LEN, records) holding ``records`` in order, each at most ``max_bytes``."""
    if not 3 < max_bytes <= 65_535:
        raise ValueError(f"max_bytes must be in 4..65535, got {max_bytes}")
    out: list[bytes] = []
    block: list[bytes] = []
    size = 3
    for rec in records:
        if block and size + len(rec) > max_bytes:
            out.append(_block(block, size))
            block, size = [], 3
        block.append(rec)
        size += len(rec)
    if block:
        out.append(_block(block, size))
    return out


def _block(records: list[bytes], size: int) -> bytes:
    return bytes((CATEGORY,)) + size.to_bytes(2, "big") + b"".join(records)


__all__ = [
    "CATEGORY",
    "EDITION",
    "UDP_MAX_BYTES",
    "Cat062Columns",
    "Cat062Encoder",
    "DataSource",
    "datablocks",
    "parse_sac_sic",
    "reference_records",
]
