"""swarmtrack.io.number_text: every formatter gives exactly the bytes of Python's ``%``."""

from __future__ import annotations

import numpy as np
import pytest

from swarmtrack.io.number_text import Column, format_block
from swarmtrack.io.table import format_rows


def _values(seed: int, n: int = 60_000) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    tens = 10.0 ** np.arange(-20, 20)
    return {
        "metres": rng.normal(0.0, 50.0, n),
        "wide": rng.normal(0.0, 1.0, n) * 10.0 ** rng.integers(-14, 14, n),
        "ties": rng.integers(-(10**6), 10**6, n) / 128.0,  # exact halves of the last decimal
        "rounded": np.round(rng.normal(0.0, 100.0, n), 6),
        "variances": np.abs(rng.normal(0.0, 1.0, n)) * 10.0 ** rng.uniform(-8.0, 4.0, n),
        "edges": np.concatenate(
            [
                tens,
                -tens,
                tens * (1 - 1e-16),
                tens * (1 + 2.3e-16),
                np.nextafter(tens, 0),
                [0.0, -0.0, np.nan, np.inf, -np.inf, 5e-7, -5e-7, 4.9999995e-7, 0.5, 1.5, 2.5, -2.5],
                [999999999.5, 99999999.95, 0.00099999999995, 1e300, -1e300, 5e-324, 2.0**52, 2.0**53 + 2],
            ]
        ),
    }


def _want(spec: str, values: np.ndarray) -> bytes:
    return "".join(spec % v + "\n" for v in values.tolist()).encode("ascii")


@pytest.mark.parametrize("spec", ["%.6f", "%.9g", "%.4f", "%.9f", "%.0f"])
@pytest.mark.parametrize("seed", [0, 1])
def test_floats_format_as_python_does(spec: str, seed: int) -> None:
    for name, values in _values(seed).items():
        got = format_block([Column.of_format(spec, values)], values.shape[0])
        assert got == _want(spec, values), f"{spec} on {name}"


def test_integers_and_text_format_as_python_does() -> None:
    rng = np.random.default_rng(2)
    ints = np.concatenate([rng.integers(-(10**15), 10**15, 20_000), [0, -1, 9, 10, 99, 100, -(10**17)]])
    assert format_block([Column.of_format("%d", ints)], ints.size) == _want("%d", ints)
    words = np.array(["confirmed", "coasting", "", "x"])[rng.integers(0, 4, 1000)]
    assert format_block([Column.of_format("%s", words)], 1000) == "".join(w + "\n" for w in words).encode()


def test_a_block_of_rows_equals_format_rows() -> None:
    rng = np.random.default_rng(3)
    n = 5000
    specs = ["%d", "%.6f", "%.6f", "%s", "%.9g"]
    cols = [
        rng.integers(0, 10**6, n),
        rng.normal(0, 40, n),
        rng.normal(0, 1e-3, n),
        np.where(rng.random(n) < 0.5, "confirmed", "coasting"),
        rng.random(n) * 1e-4,
    ]
    want = format_rows(",".join(specs) + "\n", [c.tolist() for c in cols])
    fields = [Column("c", b"7,0.100000"), *map(Column.of_format, specs, cols)]
    assert format_block(fields, n).decode() == "".join("7,0.100000," + line + "\n" for line in want.splitlines())
    assert format_block(fields, 0) == b""


def test_unknown_format_is_named() -> None:
    with pytest.raises(ValueError, match="%x"):
        Column.of_format("%x", np.zeros(1))
