"""Module paths of respgrid 0.1 that moved into the layer subpackages, kept importable.

``import respgrid.mapper`` (0.1) gives the very module ``respgrid.mapping.mapper``: one module
object under two names, not a copy, so classes, numba dispatchers and ``isinstance`` agree.
No warning is raised: the old paths are documented and stay supported.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from collections.abc import Sequence
from types import ModuleType

#: 0.1 module path -> where the module lives now.
MOVED: dict[str, str] = {
    "respgrid.grid": "respgrid.core.grid",
    "respgrid.sonar": "respgrid.core.sonar",
    "respgrid.cone": "respgrid.core.cone",
    "respgrid.atomic": "respgrid.core.atomic",
    "respgrid.io.atomic": "respgrid.core.atomic",
    "respgrid.progress": "respgrid.core.progress",
    "respgrid.state": "respgrid.store.state",
    "respgrid.persistence": "respgrid.store.persistence",
    "respgrid.mapper": "respgrid.mapping.mapper",
    "respgrid.batching": "respgrid.mapping.batching",
    "respgrid.tiles": "respgrid.mapping.tiles",
    "respgrid.tiles.grid": "respgrid.mapping.tiles.grid",
    "respgrid.tiles.persistence": "respgrid.mapping.tiles.persistence",
    "respgrid.tiles.recipe": "respgrid.mapping.tiles.recipe",
    "respgrid.merge": "respgrid.mapping.merge",
    "respgrid.freespace": "respgrid.mapping.freespace",
    "respgrid.diagnostics": "respgrid.mapping.diagnostics",
    "respgrid.checkpoint": "respgrid.pipeline.checkpoint",
    "respgrid.fleet": "respgrid.pipeline.fleet",
}


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, target: str) -> None:
        self._target = target
        self._spec: importlib.machinery.ModuleSpec | None = None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(self._target)
        self._spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run (the module ran under its own name); undo the import system's spec.

        ``importlib`` sets ``__spec__`` to the alias's spec on every module it loads; the
        module keeps the spec of its real path, so ``importlib.reload`` and ``__spec__.name``
        still name where it lives.
        """
        module.__spec__ = self._spec


class _MovedFinder(importlib.abc.MetaPathFinder):
    """Answers only for the names in :data:`MOVED`, first on ``sys.meta_path``."""

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,
        target: ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.util.spec_from_loader(fullname, _AliasLoader(new))


def alias_loaded() -> None:
    """Register the old names of modules already imported, before any import asks for them.

    An import that goes through the finder ends with ``setattr(respgrid, "merge", module)``,
    which would replace the public function ``respgrid.merge`` by its module; a name already
    in ``sys.modules`` is returned as it is, with no such assignment.
    """
    for old, new in MOVED.items():
        if new in sys.modules:
            sys.modules.setdefault(old, sys.modules[new])


if not any(isinstance(finder, _MovedFinder) for finder in sys.meta_path):
    sys.meta_path.insert(0, _MovedFinder())
