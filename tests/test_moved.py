"""The module paths of 0.1 keep working after the move into layer subpackages."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from respgrid._moved import MOVED


@pytest.mark.parametrize(("old", "new"), sorted(MOVED.items()))
def test_old_path_is_the_same_module(old: str, new: str) -> None:
    assert importlib.import_module(old) is importlib.import_module(new)
    assert importlib.import_module(old).__spec__.name == new


def test_old_from_imports_give_the_same_objects() -> None:
    from respgrid.grid import GridSpec
    from respgrid.mapper import ResponseGrid
    from respgrid.tiles.grid import TiledGrid

    import respgrid
    from respgrid.mapping.mapper import ResponseGrid as Moved

    assert ResponseGrid is Moved is respgrid.ResponseGrid
    assert TiledGrid is respgrid.TiledGrid
    assert GridSpec is respgrid.GridSpec


def test_old_paths_import_without_warning_in_a_fresh_interpreter() -> None:
    code = "; ".join(f"import {old}" for old in sorted(MOVED))
    out = subprocess.run(
        [sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stderr == ""


def test_unmoved_names_are_not_answered() -> None:
    with pytest.raises(ModuleNotFoundError, match="respgrid.no_such_module"):
        importlib.import_module("respgrid.no_such_module")


def test_importing_the_old_merge_path_keeps_the_merge_function() -> None:
    code = (
        "import respgrid; from respgrid.merge import is_exact; import respgrid.merge; "
        "print(callable(respgrid.merge) and not isinstance(respgrid.merge, type(respgrid)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"
