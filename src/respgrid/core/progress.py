"""Progress on stderr for long command-line runs.

It stays silent for the first couple of seconds, so short runs print nothing. On a terminal
it is a self-overwriting bar; anywhere else (a CI log, a file, a pipe) it is a plain line every
``interval`` seconds (``mapping: 120000/600000 (20.0 %), eta 12.0 s``), so a long run in a
log still shows it is alive without filling the log. Kernels never use it; the command line
and the experiments do.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]

# Seconds between two plain progress lines when stderr is not a terminal.
PLAIN_INTERVAL = 5.0


class Progress:
    """Report ``done / total`` after ``delay`` seconds: a bar on a terminal, else plain lines.

    Parameters
    ----------
    label : str
        What is counted (``"mapping"``).
    total : int
        Units to do.
    delay : float
        Seconds of silence at the start.
    stream : text stream or None
        Where to write (default stderr); None: silent.
    force : bool
        Draw the terminal bar even when ``stream`` is not a terminal.
    interval : float
        Seconds between plain lines (not a terminal).

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> bar = Progress("build", total=10, delay=0.0, stream=out, interval=0.0)
    >>> bar.advance(4)
    >>> out.getvalue()
    'build: 4/10 (40.0 %), eta ...'
    >>> bar.close()
    """

    def __init__(
        self,
        label: str,
        total: int,
        *,
        delay: float = 2.0,
        stream: TextIO | None = sys.stderr,
        force: bool = False,
        interval: float = PLAIN_INTERVAL,
    ) -> None:
        self.label = label
        self.total = max(int(total), 1)
        self.done = 0
        self.delay = delay
        self.stream = stream
        self.enabled = stream is not None
        self.bar = stream is not None and (force or _isatty(stream))
        self.interval = interval
        self.start = time.perf_counter()
        self.last_line = -float("inf")
        self.shown = False

    def advance(self, amount: int = 1) -> None:
        """Count ``amount`` more units done and redraw if due."""
        self.done = min(self.done + int(amount), self.total)
        if not self.enabled or self.stream is None:
            return
        now = time.perf_counter()
        elapsed = now - self.start
        if elapsed < self.delay:
            return
        share = self.done / self.total
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        if self.bar:
            filled = int(30 * share)
            bar = "#" * filled + "-" * (30 - filled)
            self.stream.write(
                f"\r{self.label} [{bar}] {100 * share:5.1f}% {self.done}/{self.total} "
                f"eta {eta:5.1f} s"
            )
            self.shown = True
        elif now - self.last_line >= self.interval:
            self.stream.write(
                f"{self.label}: {self.done}/{self.total} ({100 * share:.1f} %), eta {eta:.1f} s\n"
            )
            self.last_line = now
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line if one was drawn."""
        if self.shown and self.stream is not None:
            self.stream.write("\n")
            self.stream.flush()


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or foreign stream
        return False
