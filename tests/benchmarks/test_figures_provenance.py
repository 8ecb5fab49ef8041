"""benchmarks/figures_provenance.py: what every benchmark's JSON records about its run."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT / "benchmarks") not in sys.path:
    sys.path.insert(0, str(ROOT / "benchmarks"))

from figures_provenance import provenance  # noqa: E402
from figures_tables import run_line  # noqa: E402


def test_provenance_names_command_commit_date_and_machine() -> None:
    prov = provenance([str(ROOT / "benchmarks" / "bench_core.py"), "--seeds", "1", "2", "--json", "out file.json"])
    assert prov["command"] == "python benchmarks/bench_core.py --seeds 1 2 --json 'out file.json'"
    assert re.fullmatch(r"[0-9a-f]{40}", prov["git"]["commit"])
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", prov["date_utc"])
    machine = prov["machine"]
    assert machine["cpu_count"] >= 1 and machine["python"].count(".") == 2
    json.dumps(prov, allow_nan=False)  # plain JSON


def test_run_line_says_which_run_and_its_uncommitted_files() -> None:
    prov = provenance(["benchmarks/bench_core.py"])
    prov["git"] = {"commit": "0123456789abcdef" * 2 + "01234567", "dirty_files": ["tracker/a.py"]}
    line = run_line({"provenance": prov})
    assert "`python benchmarks/bench_core.py`" in line and "0123456" in line and "`tracker/a.py`" in line
    assert run_line({}) == "No provenance recorded in the results file."
