"""benchmarks/figures.py: README's figures blocks are what the committed results give, and they follow the results."""

from __future__ import annotations

import copy
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT / "benchmarks") not in sys.path:
    sys.path.insert(0, str(ROOT / "benchmarks"))

import figures  # noqa: E402
from figures_core import fifty_rows  # noqa: E402
from figures_tables import each  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
DOCS = [ROOT / "README.md", ROOT / "docs" / "model_card.md"]


def _results_copy(tmp_path: Path) -> Path:
    out = tmp_path / "results"
    shutil.copytree(RESULTS, out)
    return out


def _docs_copy(tmp_path: Path) -> list[str]:
    paths = []
    for doc in DOCS:
        target = tmp_path / doc.name
        shutil.copy(doc, target)
        paths.append(str(target))
    return paths


def _edit(path: Path, change: Any) -> None:
    doc = json.loads(path.read_text(encoding="utf-8"))
    change(doc)
    path.write_text(json.dumps(doc), encoding="utf-8")


def test_committed_docs_match_committed_results(capsys: pytest.CaptureFixture[str]) -> None:
    assert figures.main(["--check"]) == 0, capsys.readouterr().err


def test_every_table_with_results_has_a_block() -> None:
    text = "".join(doc.read_text(encoding="utf-8") for doc in DOCS)
    present = {json.loads(p.read_text(encoding="utf-8"))["benchmark"] for p in RESULTS.glob("*.json")}
    for table in figures.TABLES:
        if table.benchmark in present:
            assert f"<!-- figures:{table.name}:begin -->" in text, table.name
    assert {"bench_core", "bench_random"} <= present  # the two README tables the lead regenerates


def test_a_changed_result_changes_the_table_and_fails_the_check(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    results = _results_copy(tmp_path)
    docs = _docs_copy(tmp_path)
    assert figures.main(["--check", "--results", str(results), "--docs", *docs]) == 0

    def worse(doc: dict[str, Any]) -> None:
        doc["sets"]["held-out"]["summary"]["mota"]["median"] = 0.123456

    _edit(results / "random.json", worse)
    assert figures.main(["--check", "--results", str(results), "--docs", *docs]) == 1
    assert "differs" in capsys.readouterr().err
    assert figures.main(["--write", "--results", str(results), "--docs", *docs]) == 0
    readme = Path(docs[0]).read_text(encoding="utf-8")
    assert "0.123 / " in readme
    assert figures.main(["--check", "--results", str(results), "--docs", *docs]) == 0


def test_met_follows_the_numbers() -> None:
    run = {
        "seed": 1,
        "mota": 0.995,
        "idf1": 0.99,
        "id_switches": 0,
        "position_rmse_m": 0.03,
        "mean_nees_confirmed": 3.0,
    }
    good = list(fifty_rows({"fifty": [run]}))
    bad_run = copy.deepcopy(run)
    bad_run["position_rmse_m"] = 0.0401
    bad = list(fifty_rows({"fifty": [bad_run]}))
    assert good[0].met is True and bad[0].met is False
    assert "0.040 m" in bad[0].measured  # shown rounded, judged at full precision
    table = figures.TABLES[0].render({"fifty": [bad_run]})
    assert "**missed**" in table


def test_figures_are_rounded_once() -> None:
    # 0.99145 rounded to four places first (0.9915) and then to three would read 0.992
    assert each([0.99145], ".3f") == "0.991"
    assert each([None, float("nan")], ".3f") == "n/a / n/a"


def test_bad_results_file_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = _results_copy(tmp_path)
    (results / "core.json").write_text("{not json", encoding="utf-8")
    assert figures.main(["--check", "--results", str(results), "--docs", *_docs_copy(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "core.json" in err


def test_missing_figure_names_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = _results_copy(tmp_path)
    _edit(results / "random.json", lambda d: d["sets"]["held-out"]["summary"].pop("rmse_ratio"))
    assert figures.main(["--check", "--results", str(results), "--docs", *_docs_copy(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "random.json" in err and "rmse_ratio" in err


def test_quick_run_is_refused_where_it_is_a_smoke_test(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = _results_copy(tmp_path)
    _edit(results / "core.json", lambda d: d.update(quick=True))
    assert figures.main(["--write", "--results", str(results), "--docs", *_docs_copy(tmp_path)]) == 2
    assert "--quick" in capsys.readouterr().err


def test_unknown_block_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = tmp_path / "doc.md"
    doc.write_text("a\n<!-- figures:nosuch:begin -->\nx\n<!-- figures:nosuch:end -->\n", encoding="utf-8")
    assert figures.main(["--check", "--docs", str(doc)]) == 2
    assert "nosuch" in capsys.readouterr().err
