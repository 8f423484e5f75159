"""Figures and images (matplotlib and Pillow are imported inside the functions that use them).

``import respgrid`` never imports matplotlib or Pillow; importing a module of this package
does not either, until one of its drawing functions is called.
"""

from __future__ import annotations

from typing import Any

from respgrid.errors import MissingDependencyError

__all__ = ["pyplot"]


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the non-interactive Agg backend, or a clear error.

    Raises
    ------
    MissingDependencyError
        matplotlib is not installed (``pip install 'respgrid[viz]'`` installs it).
    """
    try:
        import matplotlib
    except ImportError:
        raise MissingDependencyError(
            "drawing pictures needs matplotlib: pip install 'respgrid[viz]'"
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
