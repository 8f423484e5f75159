"""The examples of docs/beyond-the-paper.md and of the modules behind it run as doctests."""

from __future__ import annotations

import doctest
import importlib
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "beyond-the-paper.md"
MODULES = (
    "respgrid.mapping.merge",
    "respgrid.mapping.diagnostics",
    "respgrid.fusion.forgetting",
    "respgrid.mapping.mapper",
    "respgrid.mapping.tiles",
    "respgrid.mapping.tiles.grid",
    "respgrid.mapping.tiles.recipe",
    "respgrid.evaluate",
    "respgrid.logquality",
)


def test_the_page_examples_run() -> None:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)
    assert len(blocks) >= 3
    test = doctest.DocTestParser().get_doctest("\n".join(blocks), {}, DOC.name, str(DOC), 0)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    runner.run(test)
    assert runner.failures == 0
    assert runner.tries >= 15


@pytest.mark.parametrize("name", MODULES)
def test_module_examples_run(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0
