"""Where a benchmark's figures came from: the command, the code, the date, the machine.

Every benchmark that feeds README.md puts ``provenance(name)`` into its ``--json`` output under
``"provenance"`` (and its ``"benchmark"`` name at the top), so a figure in
``benchmarks/results/*.json`` can be traced to the run that measured it. ``benchmarks/figures.py``
prints these facts in each generated table's header.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# The code a figure depends on: uncommitted changes under these folders are listed with the commit.
CODE_FOLDERS = ("geometry", "tracker", "scenarios", "detection", "swarmtrack", "benchmarks", "models")


def _git(*args: str) -> str:
    try:
        done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return ""
    return done.stdout if done.returncode == 0 else ""


def git_state() -> dict[str, Any]:
    """The checkout's commit (full hash, "" outside git) and the code files changed since it."""
    dirty = _git("status", "--porcelain", "--", *CODE_FOLDERS)
    return {"commit": _git("rev-parse", "HEAD").strip(), "dirty_files": [line[3:] for line in dirty.splitlines()]}


def _memory_gib() -> float | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (AttributeError, ValueError, OSError):
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def machine() -> dict[str, Any]:
    """Facts of the machine the run is on: CPU, cores, memory, load average at the call, Python, numpy."""
    import numpy as np

    usable: int | None
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "usable_cpus": usable,
        "memory_gib": _memory_gib(),
        "load_average_1_5_15": load,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def provenance(argv: list[str] | None = None) -> dict[str, Any]:
    """The command line (as typed, relative to the repository), commit, UTC date and machine of this run."""
    argv = sys.argv if argv is None else argv
    script = Path(argv[0]).resolve() if argv else Path("?")
    try:
        shown = str(script.relative_to(ROOT))
    except ValueError:
        shown = str(script)
    return {
        "command": shlex.join(["python", shown, *argv[1:]]),
        "git": git_state(),
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": machine(),
    }
