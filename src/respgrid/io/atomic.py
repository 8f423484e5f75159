"""Atomic writers for the readers and writers of :mod:`respgrid.io`.

The implementation lives in :mod:`respgrid.atomic`, below the mapper, because the mapper's
own state files use it too; this module is the name the io writers import.
"""

from respgrid.atomic import (
    atomic_output,
    atomic_write_bytes,
    atomic_write_text,
    atomic_write_with,
    check_writable,
)

__all__ = [
    "atomic_output",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_with",
    "check_writable",
]
