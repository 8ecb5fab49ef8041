"""The package layering of docs/architecture.md, checked on the import statements."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"geometry", "tracker", "scenarios", "detection", "swarmtrack"}
# package -> the packages of ours and the third-party roots it may import
ALLOWED = {
    "geometry": {"geometry", "numpy", "cv2"},
    "detection": {"detection", "numpy", "cv2", "onnxruntime"},
    "tracker": {"tracker", "geometry", "numpy", "scipy", "filterpy"},
    "scenarios": {"scenarios", "geometry", "numpy", "scipy"},
    "swarmtrack": OURS | {"numpy", "scipy", "rerun", "pyarrow", "cv2", "onnxruntime", "matplotlib", "sapient_msg", "orjson", "google"},  # google: protobuf (descriptors)
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def _stdlib() -> set[str]:
    import sys

    return set(sys.stdlib_module_names) | {"__future__"}


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_what_the_layering_allows(package: str) -> None:
    stdlib = _stdlib()
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for root in _imports(path) - stdlib - ALLOWED[package]:
            bad.append(f"{path.relative_to(ROOT)} imports {root}")
    assert not bad, "layering violations:\n" + "\n".join(bad)


def test_checker_sees_a_forbidden_import(tmp_path: Path) -> None:
    """The checker itself must be able to fail."""
    f = tmp_path / "m.py"
    f.write_text("import rerun\nfrom swarmtrack.cli import main\nimport os\n")
    assert _imports(f) - _stdlib() - ALLOWED["geometry"] == {"rerun", "swarmtrack"}
