"""Rows of numbers as text, built by numpy a whole column at a time: the same bytes as
Python's ``%d``, ``%.Nf`` and ``%.9g`` formatting, several times faster for large blocks.

Python formats each number on its own (a few hundred ns per float): for tracks.csv, a
thousand tracks of sixteen fields per frame, that is most of a ``swarmtrack track`` run's
writing time. Here each column becomes a ``(N, width)`` byte matrix: the decimal digits
of an exactly rounded integer, placed by index arithmetic, unused places zero; the row
matrix of all columns and separators is then read out without its zeros.

Exactness: ``%.Nf`` prints ``round_half_even(|v| 10^N)`` of the exact binary value ``v``.
The product ``|v| 10^N`` is one correctly rounded multiplication (``10^N`` is exact for
``N ≤ 22``), so its rounding can differ from the exact value's only where the product lies
within an ulp of a half-integer; those values (ties such as 1/128 included), non-finite
values and magnitudes beyond 2^52 are formatted by Python. ``%.9g`` is the same test on
``|v| 10^(8-X)``, ``X`` the decimal exponent, then Python's choice between fixed and
exponent notation with trailing zeros removed. ``tests/swarmtrack/test_number_text.py``
compares every formatter with ``%`` on millions of values, edge cases included.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_DIGITS = np.frombuffer(b"0123456789", dtype=np.uint8)
_MINUS, _POINT, _E, _PLUS = (ord(c) for c in "-.e+")
_MAX_EXACT = 2.0**52  # beyond: ulp >= 1, the integer test below means nothing
_POWERS = 10 ** np.arange(19, dtype=np.int64)  # 1, 10, ..., 10^18


@dataclass(frozen=True)
class Column:
    """One field of a row: ``kind`` ``"d"`` (integers), ``"f"`` (``decimals`` fixed decimals),
    ``"g"`` (``%.9g``), ``"s"`` (text) or ``"c"`` (the same text on every row); ``values`` (N,)
    numbers, (N,) str for ``"s"``, one ASCII ``bytes`` for ``"c"``."""

    kind: str
    values: np.ndarray | Sequence[str] | bytes
    decimals: int = 6

    @classmethod
    def of_format(cls, spec: str, values) -> Column:
        """The column that ``spec`` (``%d``, ``%.Nf``, ``%.9g`` or ``%s``) formats."""
        if spec == "%d":
            return cls("d", values)
        if spec == "%s":
            return cls("s", values)
        if spec == "%.9g":
            return cls("g", values)
        if spec.startswith("%.") and spec.endswith("f") and spec[2:-1].isdigit():
            return cls("f", values, int(spec[2:-1]))
        raise ValueError(f"no column formats {spec!r}; known: %d, %.Nf, %.9g, %s")


def format_block(columns: Sequence[Column], n_rows: int, separator: bytes = b",", end: bytes = b"\n") -> bytes:
    """``n_rows`` rows ``col0,col1,...\\n`` of the columns, as ASCII bytes."""
    if not columns or n_rows == 0:
        return b""
    n = n_rows
    parts: list[np.ndarray] = []
    for k, column in enumerate(columns):
        if k:
            parts.append(np.broadcast_to(np.frombuffer(separator, np.uint8), (n, len(separator))))
        if column.kind == "c":
            text = bytes(column.values)  # type: ignore[arg-type]
            parts.append(np.broadcast_to(np.frombuffer(text, np.uint8), (n, len(text))))
            continue
        field = _field(column)
        if field.shape[0] != n:
            raise ValueError(f"column {k} has {field.shape[0]} rows, expected {n}")
        parts.append(field)
    parts.append(np.broadcast_to(np.frombuffer(end, np.uint8), (n, len(end))))
    block = np.concatenate(parts, axis=1)
    return block[block != 0].tobytes()


def _field(column: Column) -> np.ndarray:
    if column.kind == "s":
        return _text(column.values)
    values = np.asarray(column.values)
    if column.kind == "d":
        return _integers(values)
    with np.errstate(over="ignore", invalid="ignore"):  # huge or non-finite values: Python formats them
        if column.kind == "f":
            return _fixed(values.astype(np.float64, copy=False), column.decimals)
        if column.kind == "g":
            return _general9(values.astype(np.float64, copy=False))
    raise ValueError(f"column kind must be one of d, f, g, s, got {column.kind!r}")


def _text(values) -> np.ndarray:
    data = np.asarray(values, dtype=np.bytes_)
    width = max(data.dtype.itemsize, 1)
    return np.ascontiguousarray(data.astype(f"S{width}")).view(np.uint8).reshape(-1, width)


def _digit_matrix(k: np.ndarray, n_digits: int) -> np.ndarray:
    """(N, n_digits) ASCII digits of non-negative integers ``k`` (< 2^52), zero-padded on the
    left. In float64: ``floor(q · 0.1)`` is exact below 2^50 (0.1 rounds up, and a multiple of
    ten's exact quotient is representable), and several times faster than int64 division."""
    q = k.astype(np.float64)
    out = np.empty((n_digits, k.shape[0]), dtype=np.uint8)
    for j in range(n_digits - 1, -1, -1):
        nxt = np.floor(q * 0.1)
        out[j] = q - 10.0 * nxt + 48.0
        q = nxt
    return out.T


def _n_digits(k: np.ndarray) -> np.ndarray:
    """(N,) decimal digits of non-negative int64 ``k`` (1 for 0)."""
    return np.searchsorted(_POWERS, k, side="right").clip(1, None)


def _integers(values: np.ndarray) -> np.ndarray:
    """``"%d" % v``: integers (or integral floats), sign and digits, no padding."""
    if values.dtype.kind == "f":
        if not (np.all(np.isfinite(values)) and np.all(np.abs(values) < _MAX_EXACT)):
            return _python(values, "%d")
        values = np.trunc(values)  # %d of a float truncates
    k = values.astype(np.int64)
    if np.any(np.abs(k) >= 2**50):
        return _python(values, "%d")
    a = np.abs(k)
    count = _n_digits(a)
    width = int(count.max(initial=1))
    digits = _digit_matrix(a, width)
    digits[np.arange(width)[None, :] < (width - count)[:, None]] = 0
    sign = np.where(k < 0, _MINUS, 0).astype(np.uint8)[:, None]
    return np.concatenate([sign, digits], axis=1)


def _exact_round(y: np.ndarray, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``rint(y)`` as int64 and where it is the exact value's rounding: ``y`` (≥ 0) is a
    correctly rounded product, so only a half-integer within an ulp of it is in doubt."""
    usable = usable & (y < _MAX_EXACT)
    y = np.where(usable, y, 0.0)
    frac = y - np.floor(y)
    usable &= np.abs(frac - 0.5) > 2.0 * np.spacing(y)
    return np.rint(y).astype(np.int64), usable


def _fixed(values: np.ndarray, decimals: int) -> np.ndarray:
    """``"%.{decimals}f" % v``."""
    if not 0 <= decimals <= 15:
        return _python(values, f"%.{decimals}f")
    n = values.shape[0]
    k, exact = _exact_round(np.abs(values) * 10.0**decimals, np.isfinite(values))
    exact &= k < 2**50
    k = np.where(exact, k, 0)
    whole = _n_digits(k // 10**decimals)
    width = int(whole.max(initial=1))
    digits = _digit_matrix(k, width + decimals)  # integer digits, then the decimals
    out = np.zeros((n, width + decimals + 2), np.uint8)
    out[:, 0] = np.where(np.signbit(values), _MINUS, 0)
    out[:, 1 : width + 1] = digits[:, :width]
    out[:, 1 : width + 1][np.arange(width)[None, :] < (width - whole)[:, None]] = 0
    if decimals:
        out[:, width + 1] = _POINT
        out[:, width + 2 :] = digits[:, width:]
    return _patch(out, values, ~exact, f"%.{decimals}f")


def _general_patterns() -> np.ndarray:
    """(135, 16) where each output character of ``%.9g`` comes from, by pattern: fixed
    notation ``(X + 4) · 9 + last`` (``X`` the decimal exponent, -4..8; ``last`` the index of
    the last nonzero of the 9 digits), exponent notation ``117 + 2 last + (|X| >= 100)``.
    Sources index a row's characters: 0-8 its digits, then the point, "0", "e", the
    exponent's sign, its three digits, the sign, and nothing (0)."""
    point, zero, e, e_sign, e_digits, sign, none = 9, 10, 11, 12, (13, 14, 15), 16, 17
    table = []
    for X in range(-4, 9):
        for last in range(9):
            if X >= 0:
                src = [sign, *range(X + 1)] + ([point, *range(X + 1, last + 1)] if last > X else [])
            else:
                src = [sign, zero, point] + [zero] * (-X - 1) + list(range(last + 1))
            table.append(src)
    for last in range(9):
        for three in (0, 1):
            mantissa = [0] + ([point, *range(1, last + 1)] if last else [])
            table.append([sign, *mantissa, e, e_sign, *e_digits[1 - three :]])
    return np.array([src + [none] * (16 - len(src)) for src in table], dtype=np.int32)


_GENERAL = _general_patterns()


def _general9(values: np.ndarray) -> np.ndarray:
    """``"%.9g" % v``: 9 significant digits; fixed notation for decimal exponents -4 to 8,
    else ``d.ddddddddde±XX``; trailing zeros (and a bare point) removed."""
    n = values.shape[0]
    a = np.abs(values)
    finite = np.isfinite(values) & (a > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = np.floor(np.log10(np.where(finite, a, 1.0))).astype(np.int64)
    y = a * 10.0 ** np.clip(8 - X, 0, 22).astype(np.float64)  # exact power of ten when in range
    X = X - (y < 1e8) + (y >= 1e9)  # log10 a power of ten off: one exponent down or up
    shift = 8 - X
    usable = finite & (shift >= 0) & (shift <= 22)
    y = a * 10.0 ** np.where(usable, shift, 0).astype(np.float64)
    usable &= (y >= 1e8) & (y < 1e9)
    D, exact = _exact_round(y, usable)
    carry = D >= 10**9  # rounded up to the next power of ten
    D = np.where(carry, D // 10, np.where(exact, D, 10**8))
    X = X + carry
    chars = np.zeros((n, 18), np.uint8)
    chars[:, :9] = _digit_matrix(D, 9)
    last = 8 - np.argmax(chars[:, 8::-1] != 48, axis=1)  # the last nonzero digit
    chars[:, 9], chars[:, 10], chars[:, 11] = _POINT, 48, _E
    chars[:, 12] = np.where(X < 0, _MINUS, _PLUS)
    chars[:, 13:16] = _digit_matrix(np.abs(X) % 1000, 3)
    chars[:, 16] = np.where(np.signbit(values), _MINUS, 0)
    fixed = (X >= -4) & (X < 9)
    pattern = np.where(fixed, (np.clip(X, -4, 8) + 4) * 9 + last, 117 + 2 * last + (np.abs(X) >= 100))
    source = _GENERAL[pattern] + (np.arange(n, dtype=np.int32) * 18)[:, None]  # flat: half take_along_axis's time
    out = chars.ravel().take(source)
    return _patch(out, values, ~exact, "%.9g")


def _patch(out: np.ndarray, values: np.ndarray, bad: np.ndarray, fmt: str) -> np.ndarray:
    """Rows ``bad`` formatted by Python instead (the matrix widened if they need it)."""
    rows = np.flatnonzero(bad)
    if rows.size == 0:
        return out
    texts = [(fmt % v).encode("ascii") for v in values[rows].tolist()]
    width = max(out.shape[1], max(len(t) for t in texts))
    if width > out.shape[1]:
        out = np.concatenate([out, np.zeros((out.shape[0], width - out.shape[1]), np.uint8)], axis=1)
    out[rows] = 0
    for r, t in zip(rows.tolist(), texts):
        out[r, : len(t)] = np.frombuffer(t, np.uint8)
    return out


def _python(values: np.ndarray, fmt: str) -> np.ndarray:
    texts = [(fmt % v).encode("ascii") for v in values.tolist()]
    width = max((len(t) for t in texts), default=1)
    return np.frombuffer(b"".join(t.ljust(width, b"\0") for t in texts), np.uint8).reshape(-1, width).copy()
