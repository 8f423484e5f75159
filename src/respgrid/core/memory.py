"""Memory checks made before an allocation that grows with an extent, a resolution or a count.

An allocation that does not fit would otherwise end in numpy's ``MemoryError`` (or the
kernel's OOM killer) after the work before it was done; the checks here turn it into a
:class:`~respgrid.errors.ConfigError` that names the size and the setting to change.
"""

from __future__ import annotations

import math

from respgrid.errors import ConfigError

__all__ = ["available_memory", "format_bytes", "require_memory"]

# Beyond this many elements numpy refuses an array whatever the memory ("Maximum allowed
# dimension exceeded"); a count past it is refused as too large, with the same message.
_MAX_ELEMENTS = 2**62


def available_memory() -> int | None:
    """Bytes of memory the kernel says are available (``MemAvailable``), or None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def format_bytes(count: float) -> str:
    """``count`` bytes for a message, in GB from 10 MB up (``'3.50 GB'``, ``'2e+21 GB'``).

    Examples
    --------
    >>> format_bytes(3.5e9)
    '3.50 GB'
    >>> format_bytes(2e30)
    '2e+21 GB'
    >>> format_bytes(float("inf"))
    'an unbounded number of bytes'
    """
    if not math.isfinite(count):
        return "an unbounded number of bytes"
    if count >= 1e15:
        return f"{count / 1e9:.3g} GB"
    if count >= 1e7:
        return f"{count / 1e9:.2f} GB"
    if count >= 1e3:
        return f"{count / 1e6:.2f} MB"
    return f"{int(count)} B"


def require_memory(needed: float, what: str, advice: str, *, elements: float = 0.0) -> None:
    """Refuse, before allocating, ``needed`` bytes that exceed the memory available.

    Parameters
    ----------
    needed : float
        Bytes the allocation takes at its peak (a float: the product of sizes may be huge).
    what : str
        What is allocated, for the message (``"a 500 x 3000009 raster"``).
    advice : str
        The setting to change (``"use coarser cells (--resolution) or --bounds"``).
    elements : float
        The largest single array's element count (refused past numpy's limit too).

    Raises
    ------
    ConfigError
        The allocation does not fit (or is beyond any array numpy can make).

    Examples
    --------
    >>> require_memory(1e3, "a small array", "nothing")
    >>> require_memory(1e30, "a huge array", "use coarser cells")
    Traceback (most recent call last):
    ...
    respgrid.errors.ConfigError: a huge array needs 1e+21 GB, more than ...
    """
    available = available_memory()
    too_many = not math.isfinite(elements) or elements > _MAX_ELEMENTS
    if not math.isfinite(needed) or too_many or (available is not None and needed > available):
        have = (
            f"the {format_bytes(available)} of memory available"
            if available is not None
            else "any array this machine can hold"
        )
        raise ConfigError(f"{what} needs {format_bytes(needed)}, more than {have}; {advice}")
