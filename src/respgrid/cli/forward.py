"""``respgrid build --method forward``: the forward-model map of the whole input, beside the
registry's methods (``docs/forward-map.md``).

A forward map explains every reading at once, so the options of incremental builds do not
apply to it and are refused, not ignored: forgetting (``--half-life``), fleet builds
(``--workers``, ``--scheduler``, ``--shards``) and checkpoints.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence

import numpy as np

from respgrid.errors import ConfigError
from respgrid.forward import ForwardMap, ForwardOptions, forward_map
from respgrid.grid import GridSpec
from respgrid.io.readings import Readings
from respgrid.mapper import readings_bounds
from respgrid.progress import Progress
from respgrid.sonar import SonarModel

__all__ = ["FORWARD", "build_forward", "check_forward_args", "forward_summary"]

FORWARD = "forward"

# (attribute, option, why it does not apply)
_REFUSED = (
    ("half_life", "--half-life", "a forward map is a batch map of a whole log; it does not forget"),
    ("workers", "--workers", "a forward map is built on one process (every reading explains "
     "every other: it cannot be split into shards)"),
    ("scheduler", "--scheduler", "a forward map is built on one process"),
    ("shards", "--shards", "a forward map is built on one process"),
    ("checkpoint_every", "--checkpoint-every", "a forward map has no partial state to resume"),
    ("checkpoint_seconds", "--checkpoint-seconds", "a forward map has no partial state to resume"),
    ("resume", "--resume", "a forward map has no partial state to resume"),
    ("checkpoint", "--checkpoint", "a forward map has no partial state to resume"),
)  # fmt: skip


def check_forward_args(args: argparse.Namespace) -> None:
    """Refuse the options that make no sense for a forward map, before any work."""
    for attribute, option, why in _REFUSED:
        if getattr(args, attribute, None):
            raise ConfigError(f"{option} does not apply to --method forward: {why}")


def _spec(args: argparse.Namespace, readings: Readings, models: Sequence[SonarModel]) -> GridSpec:
    """``--bounds``, else the extent of every sensor position and echo plus ``--margin``."""
    if args.bounds is not None:
        return GridSpec.from_bounds(*args.bounds, resolution=args.resolution)
    if not (math.isfinite(args.margin) and args.margin >= 0.0):
        raise ConfigError(f"--margin must be a finite length >= 0 m (got {args.margin:g})")
    reach = max(m.max_range for m in models)
    bounds = readings_bounds(
        readings.x, readings.y, readings.theta, readings.r, max_range=reach, margin=args.margin
    )
    return GridSpec.from_bounds(*bounds, resolution=args.resolution)


def build_forward(
    readings: Readings, args: argparse.Namespace, sonar: SonarModel,
    models: Sequence[SonarModel] | None,
) -> tuple[ForwardMap, float]:  # fmt: skip
    """Build the forward map of the readings, with a progress bar over EM iterations."""
    per_reading = list(models) if models is not None else [sonar] * len(readings)
    spec = _spec(args, readings, per_reading)
    options = ForwardOptions()
    bar = Progress("forward map: EM iterations", options.max_iterations)

    def advance(done: int, total: int) -> None:
        bar.advance(done - bar.done)

    start = time.perf_counter()
    fmap = forward_map(
        spec, per_reading if models is not None else sonar, readings.x, readings.y,
        readings.theta, readings.r, t=readings.t, options=options, progress=advance,
    )  # fmt: skip
    bar.close()
    return fmap, time.perf_counter() - start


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
