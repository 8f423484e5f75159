"""The architecture as a test: imports point down the layers of STYLE.md, never up.

cli -> experiments -> {sim, evaluate, viz} -> io -> mapper -> {fusion, cone} -> bottom.
A module may import modules of its own layer or any lower one; nothing imports ``cli``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "respgrid"

LEVELS = {
    "_version": 0, "errors": 0, "grid": 0, "sonar": 0, "atomic": 0, "progress": 0,
    "cone": 1, "fusion": 1, "state": 1,
    "mapper": 2, "batching": 2, "freespace": 2, "persistence": 2, "tiles": 2, "checkpoint": 2,
    "merge": 2, "diagnostics": 2, "forward": 2,
    "fleet": 3,
    "io": 3,
    "sim": 4, "evaluate": 4, "logquality": 4, "viz": 4,
    "experiments": 5,
    "cli": 6,
}  # fmt: skip


def _top(module: str) -> str:
    return module.split(".")[1] if module.count(".") else ""


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if p.name != "__init__.py" or p.parent != SRC)


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_imports_point_down(path: Path) -> None:
    rel = path.relative_to(SRC)
    own = rel.parts[0].removesuffix(".py")
    assert own in LEVELS, f"{rel}: module {own!r} has no layer; add it to LEVELS"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            if not name.startswith("respgrid"):
                continue
            target = _top(name)
            if name == "respgrid":
                pytest.fail(
                    f"{rel}:{node.lineno}: imports the package root; import the module instead"
                )
            assert target in LEVELS, f"{rel}:{node.lineno}: unknown module {name}"
            assert target != "cli" or own == "cli", f"{rel}:{node.lineno}: nothing imports cli"
            assert LEVELS[target] <= LEVELS[own], (
                f"{rel}:{node.lineno}: {own} (layer {LEVELS[own]}) imports {name} "
                f"(layer {LEVELS[target]})"
            )


def test_import_respgrid_stays_light() -> None:
    code = (
        "import sys, respgrid; heavy = [m for m in ('matplotlib', 'PIL', 'rosbags', 'dask') "
        "if m in sys.modules]; print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
