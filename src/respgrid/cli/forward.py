"""``respgrid build --method forward``: the forward-model map of the whole input, beside the
registry's methods (``docs/forward-map.md``), built by the pipeline's forward step
(:func:`respgrid.pipeline.build.forward`).

A forward map explains every reading at once, so the options of incremental builds do not
apply to it and are refused, not ignored: forgetting (``--half-life``), fleet builds
(``--workers``, ``--scheduler``, ``--shards``) and checkpoints.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from respgrid.errors import ConfigError
from respgrid.forward import ForwardMap
from respgrid.io.readings import Readings

__all__ = ["check_forward_args", "forward_summary"]

# (attribute, option, why it does not apply)
_REFUSED = (
    ("half_life", "--half-life", "a forward map is a batch map of a whole log; it does not forget"),
    (
        "workers",
        "--workers",
        "a forward map is built on one process (every reading explains "
        "every other: it cannot be split into shards)",
    ),
    ("scheduler", "--scheduler", "a forward map is built on one process"),
    ("shards", "--shards", "a forward map is built on one process"),
    ("checkpoint_every", "--checkpoint-every", "a forward map has no partial state to resume"),
    ("checkpoint_seconds", "--checkpoint-seconds", "a forward map has no partial state to resume"),
    ("resume", "--resume", "a forward map has no partial state to resume"),
    ("checkpoint", "--checkpoint", "a forward map has no partial state to resume"),
)


def check_forward_args(args: argparse.Namespace) -> None:
    """Refuse the options that make no sense for a forward map, before any work."""
    for attribute, option, why in _REFUSED:
        if getattr(args, attribute, None):
            raise ConfigError(f"{option} does not apply to --method forward: {why}")


def forward_summary(
    source: str, readings: Readings, fmap: ForwardMap, seconds: float, no_echo: int
) -> list[str]:
    """The summary lines ``build`` prints for a forward map."""
    spec = fmap.spec
    xmin, ymin, xmax, ymax = spec.bounds
    occupied = int(np.sum(fmap.occupancy() > 0.5))
    return [
        f"input      {source}: {len(readings)} readings ({no_echo} no echo)",
        f"applied    {fmap.used} used, {fmap.skipped} skipped (invalid or ignored)",
        f"grid       {spec.rows} x {spec.cols} cells of {spec.resolution} m, "
        f"x {xmin:.2f}..{xmax:.2f} m, y {ymin:.2f}..{ymax:.2f} m",
        f"method     forward (EM over the whole log), beam "
        f"{math.degrees(fmap.sonar.beam_width):g} deg",
        *fmap.report.lines(),
        f"occupancy  {occupied} cells above 0.5",
        f"time       {seconds:.3f} s",
    ]
