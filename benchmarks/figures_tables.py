"""The pieces every generated figures table is made of: a row, a target, number formatting.

A ``Row`` holds the case, the target as text, the measured figures as text and whether the
target is met (``None``: no target). The text is made here from full-precision numbers, so a
figure is rounded exactly once; whether a target is met is computed from the same numbers,
never typed.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Row:
    """One line of a figures table."""

    case: str
    target: str
    measured: str
    met: bool | None = None


class FiguresError(ValueError):
    """A results file lacks what a table needs (the message names the file and the key)."""


def verdict(met: bool | None) -> str:
    """The table's met column: ``met``, ``**missed**`` or empty when there is no target."""
    return "" if met is None else ("met" if met else "**missed**")


def markdown(rows: Iterable[Row], header: Sequence[str] = ("case", "target", "measured", "met")) -> str:
    """A markdown table of the rows (four columns: case, target, measured, met)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += [f"| {r.case} | {r.target} | {r.measured} | {verdict(r.met)} |" for r in rows]
    return "\n".join(lines)


def num(value: float | None, spec: str) -> str:
    """``value`` in format ``spec``; ``n/a`` for a missing or non-finite figure (JSON null)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value, spec)


def each(values: Iterable[float | None], spec: str) -> str:
    """Per-seed figures joined by `` / ``, each formatted once."""
    return " / ".join(num(v, spec) for v in values)


def mean(values: Sequence[float]) -> float:
    """The arithmetic mean (of full-precision figures, before any formatting)."""
    return statistics.fmean(values)


def need(doc: dict[str, Any], key: str, source: str) -> Any:
    """``doc[key]``, or a FiguresError naming the results file and the missing key."""
    if key not in doc:
        raise FiguresError(f"{source}: no {key!r} (rerun the benchmark with that section and --json)")
    return doc[key]


def run_line(doc: dict[str, Any]) -> str:
    """Where a results file's figures come from: its command, commit, date and machine load, one sentence."""
    prov = doc.get("provenance")
    if not prov:
        return "No provenance recorded in the results file."
    git = prov.get("git", {})
    commit = git.get("commit", "")[:7] or "unknown"
    files = git.get("dirty_files") or []
    shown = ", ".join(f"`{f}`" for f in files[:4]) + (f" and {len(files) - 4} more" if len(files) > 4 else "")
    dirty = f" plus uncommitted changes in {shown}" if files else ""
    machine = prov.get("machine", {})
    load = machine.get("load_average_1_5_15")
    load_text = f", load average {load[0]:.1f} at the start" if load else ""
    cpus = machine.get("usable_cpus") or machine.get("cpu_count")
    return (
        f"Run: `{prov.get('command', '?')}` at commit {commit}{dirty}, {prov.get('date_utc', '?')}, "
        f"on {cpus} usable CPU{'' if cpus == 1 else 's'} ({machine.get('cpu', '?')}){load_text}."
    )


def grid(header: Sequence[str], cells: Iterable[Sequence[str]]) -> str:
    """A markdown table of plain text cells (for tables whose columns are not case/target/measured)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in cells]
    return "\n".join(lines)
