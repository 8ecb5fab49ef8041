"""Every figures table of README.md (and docs/model_card.md), generated from the benchmarks' JSON.

Each benchmark writes every figure it measures, at full precision and with the run's command,
commit, date and machine, with ``--json``; the committed copies live in ``benchmarks/results/``
(core.json, detect.json, random.json, offline.json, stream.json, rerun.json, sync.json, ...).
This script turns them into the markdown between each table's markers,
``<!-- figures:NAME:begin -->`` and ``<!-- figures:NAME:end -->``: a header sentence saying which
run the figures are from, then the table. Each value is rounded once, here, from the raw
number; each "met" is computed from the numbers against the target written beside it.

    python benchmarks/figures.py             # print every table the results give
    python benchmarks/figures.py --write     # regenerate the blocks of README.md and docs/model_card.md
    python benchmarks/figures.py --check     # exit 1 when a block differs from what the results give

Rerun a benchmark into the results folder, then ``--write``, e.g.
``python benchmarks/bench_core.py --json benchmarks/results/core.json``. JSON files given as
arguments replace the results folder's file of the same benchmark (``figures.py /tmp/core.json``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for _folder in (ROOT, ROOT / "benchmarks"):  # swarmtrack, and this folder's modules (a script's folder)
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))

import figures_analysis  # noqa: E402
import figures_core  # noqa: E402
import figures_detect  # noqa: E402
import figures_random  # noqa: E402
import figures_sync  # noqa: E402
from figures_tables import FiguresError, markdown, run_line  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
DOCUMENTS = (ROOT / "README.md", ROOT / "docs" / "model_card.md")
MARKER = re.compile(r"<!-- figures:([a-z0-9-]+):begin -->\n(.*?)<!-- figures:\1:end -->", re.DOTALL)


@dataclass(frozen=True)
class Table:
    """One generated table: its marker name, the results file and benchmark it is made from."""

    name: str
    result: str
    benchmark: str
    render: Callable[[dict[str, Any]], str]
    quick_ok: bool = False  # bench_random's --quick is its documented short run; other --quick runs are smoke tests


TABLES = (
    Table("core", "core.json", "bench_core", lambda d: markdown(figures_core.rows(d))),
    Table("detect", "detect.json", "bench_detect", lambda d: markdown(figures_detect.rows(d))),
    Table("offline", "offline.json", "bench_offline", lambda d: markdown(figures_analysis.offline_rows(d))),
    Table("stream", "stream.json", "bench_stream", lambda d: markdown(figures_analysis.stream_rows(d))),
    Table("rerun", "rerun.json", "bench_rerun", lambda d: markdown(figures_analysis.rerun_rows(d))),
    Table("random", "random.json", "bench_random", figures_random.random_table, quick_ok=True),
    Table("network", "random.json", "bench_random", figures_random.network_table, quick_ok=True),
    Table("sync", "sync.json", "bench_sync", lambda d: markdown(figures_sync.rows(d))),
)
BY_NAME = {t.name: t for t in TABLES}


def load(path: Path) -> dict[str, Any]:
    """A benchmark's JSON; FiguresError (one line, naming the file) when unreadable or not a benchmark's."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise FiguresError(f"{path}: {err}") from err
    if not isinstance(doc, dict) or not isinstance(doc.get("benchmark"), str):
        raise FiguresError(f"{path}: no 'benchmark' name: not the --json output of a benchmark")
    return doc


def load_results(results: Path, extra: list[Path]) -> dict[str, dict[str, Any]]:
    """The results by benchmark name: every ``*.json`` in ``results``, then ``extra`` over them."""
    docs: dict[str, dict[str, Any]] = {}
    for path in [*sorted(results.glob("*.json")), *extra]:
        doc = load(path)
        doc["_source"] = str(path)
        docs[doc["benchmark"]] = doc
    return docs


def block(table: Table, doc: dict[str, Any]) -> str:
    """The text between a table's markers: the run it is from, then the table."""
    if doc.get("quick") and not table.quick_ok:
        raise FiguresError(f"{doc['_source']}: a --quick run (a smoke test); the tables take full runs only")
    try:
        text = table.render(doc)
    except KeyError as err:
        raise FiguresError(f"{doc['_source']}: no {err} (rerun {table.benchmark} with --json)") from err
    return f"{run_line(doc)}\n\n{text}\n"


def regenerate(content: str, docs: dict[str, dict[str, Any]], source: str) -> tuple[str, list[str], set[str]]:
    """``content`` with every block whose results exist regenerated; the blocks left as they were
    (their results file is missing) and the names of all blocks found."""
    left: list[str] = []
    found: set[str] = set()

    def replace(match: re.Match[str]) -> str:
        name = match.group(1)
        if name not in BY_NAME:
            raise FiguresError(f"{source}: unknown figures block {name!r} (known: {', '.join(BY_NAME)})")
        found.add(name)
        table = BY_NAME[name]
        if table.benchmark not in docs:
            left.append(f"{source}: block {name!r}: no results of {table.benchmark} ({table.result}); left as it is")
            return match.group(0)
        return f"<!-- figures:{name}:begin -->\n{block(table, docs[table.benchmark])}<!-- figures:{name}:end -->"

    return MARKER.sub(replace, content), left, found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("inputs", nargs="*", type=Path, help="JSON of a benchmark's --json, over the results folder's")
    ap.add_argument("--results", type=Path, default=RESULTS, help="folder of committed results (default %(default)s)")
    ap.add_argument("--docs", type=Path, nargs="+", default=list(DOCUMENTS), help="markdown files with blocks")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="regenerate the blocks in --docs")
    mode.add_argument("--check", action="store_true", help="exit 1 when a block differs from the results")
    args = ap.parse_args(argv)
    try:
        docs = load_results(args.results, args.inputs)
        if not (args.write or args.check):
            for table in TABLES:
                if table.benchmark in docs:
                    print(f"<!-- figures:{table.name} -->\n{block(table, docs[table.benchmark])}")
            return 0
        problems, notes, found = [], [], set()
        for path in args.docs:
            content = path.read_text(encoding="utf-8")
            fresh, left, names = regenerate(content, docs, str(path))
            found |= names
            notes += left
            if args.write and fresh != content:
                from swarmtrack.io import atomic_write_text

                atomic_write_text(path, fresh)
                print(f"figures: wrote {path}", file=sys.stderr)
            elif args.check and fresh != content:
                problems.append(f"{path}: a figures block differs from benchmarks/results (run figures.py --write)")
        missing = [t.name for t in TABLES if t.benchmark in docs and t.name not in found]
        problems += [
            f"results of {BY_NAME[n].benchmark} have no block '{n}' in {', '.join(map(str, args.docs))}"
            for n in missing
        ]
        if args.check:
            problems += notes
    except FiguresError as err:
        print(f"figures: {err}", file=sys.stderr)
        return 2
    for line in notes if args.write else []:
        print(f"figures: {line}", file=sys.stderr)
    for line in problems:
        print(f"figures: {line}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
