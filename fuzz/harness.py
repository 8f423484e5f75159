"""The atheris entry point shared by the ``fuzz_<reader>.py`` harnesses.

The reader modules are imported under ``atheris.instrument_imports`` (coverage feedback for
respgrid and rosbags), then libFuzzer mutates inputs and :func:`targets.run_target` checks
each one: a parse or our documented error, nothing else, no file written. libFuzzer's own
flags bound the run: ``-max_total_time`` (seconds), ``-timeout`` (seconds per input: a hang)
and ``-rss_limit_mb`` / ``-malloc_limit_mb`` (a memory blow-up).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence


def main(name: str, argv: Sequence[str]) -> None:
    """Fuzz target ``name`` with libFuzzer flags and corpus folders from ``argv``."""
    import atheris

    # Instrumented bytecode cannot be compiled by numba: the kernels stay as they are (they
    # take arrays, never bytes), every reader and parser gets coverage feedback.
    jitted = [
        "respgrid.core.cone",
        "respgrid.fusion.kernels",
        "respgrid.fusion.forgetting",
        "respgrid.sim.rays",
        "respgrid.sim.physics",
        "respgrid.sim.truth",
        "respgrid.sim.kernel",
    ]
    readers = [
        "rosbags.highlevel",
        "rosbags.rosbag1",
        "rosbags.rosbag2",
        "respgrid.pipeline.checkpoint",
        "respgrid.io.logspec",
        "respgrid.io.mapserver",
        "respgrid.io.readings",
        "respgrid.io.rigs",
        "respgrid.io.rosbag",
        "respgrid.io.textlog",
        "respgrid.mapping.mapper",
        "respgrid.sim.world",
        "respgrid.store.state",
        "respgrid.mapping.tiles",
    ]
    with atheris.instrument_imports(include=["respgrid", "rosbags"], exclude=jitted):
        for module in readers:
            importlib.import_module(module)

    from targets import TARGETS, run_target

    target = TARGETS[name]

    def one_input(data: bytes) -> None:
        run_target(target, data)

    atheris.Setup(list(argv), one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main(sys.argv[1], [sys.argv[0], *sys.argv[2:]])
