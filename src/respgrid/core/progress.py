"""A small progress bar on stderr for long command-line runs.

It stays silent for the first couple of seconds, so short runs print nothing, and it
prints nothing at all when stderr is not a terminal unless asked to (``force=True``).
Kernels never use it; the command line and the experiments do.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """Report ``done / total`` on one self-overwriting line after ``delay`` seconds.

    Examples
    --------
    >>> bar = Progress("build", total=10, delay=0.0, stream=None)
    >>> bar.advance(10)
    >>> bar.close()
    """

    def __init__(
        self, label: str, total: int, *, delay: float = 2.0, stream: TextIO | None = sys.stderr,
        force: bool = False,
    ) -> None:  # fmt: skip
        self.label = label
        self.total = max(int(total), 1)
        self.done = 0
        self.delay = delay
        self.stream = stream
        self.enabled = stream is not None and (force or stream.isatty())
        self.start = time.perf_counter()
        self.shown = False

    def advance(self, amount: int = 1) -> None:
        """Count ``amount`` more units done and redraw if due."""
        self.done = min(self.done + int(amount), self.total)
        if not self.enabled or self.stream is None:
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < self.delay:
            return
        share = self.done / self.total
        filled = int(30 * share)
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        bar = "#" * filled + "-" * (30 - filled)
        self.stream.write(
            f"\r{self.label} [{bar}] {100 * share:5.1f}% {self.done}/{self.total} eta {eta:5.1f} s"
        )
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        """End the line if anything was drawn."""
        if self.shown and self.stream is not None:
            self.stream.write("\n")
            self.stream.flush()
