"""README's clock-sync table, from ``benchmarks/bench_sync.py --json`` (benchmarks/results/sync.json).

One row per seed group: the worst camera's offset error of each flight, and the rate errors when
the run estimated rates. The target (every flight's worst camera within it) travels in the JSON.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from figures_tables import Row, each


def rows(doc: dict[str, Any]) -> Iterator[Row]:
    """One row per seed group of the run."""
    target = doc["target_ms"]
    drift = f", clock rates off by up to ±{doc['drift_ppm']:g} ppm" if doc.get("drift_ppm") else ""
    for group, flights in doc["groups"].items():
        if not flights:
            continue
        worst = [f["max_abs_error_ms"] for f in flights]
        rates = ""
        if doc.get("rate"):
            rate_worst = [max(abs(e) for e in f["rate_errors_ppm"]) for f in flights]
            rates = f"; rate errors within {each(rate_worst, '.1f')} ppm"
        seeds = ", ".join(str(f["seed"]) for f in flights)
        yield Row(
            f"`rig sync`{' --rate' if doc.get('rate') else ''}, `consumer-network` {doc['duration_s']:g} s, clocks"
            f" off by up to ±{1000 * doc['max_offset_s']:g} ms{drift}, {group} seeds {seeds}: worst camera's"
            " offset error per flight",
            f"≤ {target:g} ms",
            f"{each(worst, '.2f')} ms{rates}",
            all(w <= target for w in worst),
        )
