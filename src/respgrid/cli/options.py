"""Argument types and the option groups shared by the subcommands."""

from __future__ import annotations

import argparse
import math

from respgrid.errors import ConfigError
from respgrid.fusion import Method
from respgrid.sonar import SonarModel


def _alpha(text: str) -> float | str:
    if text in ("per-metre", "per-cell"):
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a length in metres, 'per-metre' or 'per-cell' (got {text!r})"
        ) from None


def _bounds(text: str) -> tuple[float, float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected XMIN,YMIN,XMAX,YMAX in metres (got {text!r})")
    return values[0], values[1], values[2], values[3]


def _add_map_options(parser: argparse.ArgumentParser) -> None:
    """Method, grid and sonar-model options shared by every command that builds a map."""
    methods = ", ".join(m.value for m in Method)
    parser.add_argument(
        "--method", default="bayes",
        help=f"fusion method: {methods} (default bayes); build also takes forward, the "
        "forward-model map of the whole log (docs/forward-map.md)",
    )  # fmt: skip
    parser.add_argument(
        "--directions", "-n", type=int, default=8, help="direction bins per cell (default 8)"
    )
    parser.add_argument(
        "--resolution", type=float, default=0.04, help="cell size in metres (default 0.04)"
    )
    parser.add_argument(
        "--bounds",
        type=_bounds,
        help="XMIN,YMIN,XMAX,YMAX in metres (default: unbounded, tiles made as readings arrive)",
    )
    parser.add_argument(
        "--margin",
        type=float,
        default=0.5,
        help="unbounded maps: border in metres around the explored extent (default 0.5)",
    )
    parser.add_argument(
        "--beam-width-deg", type=float, default=20.0, help="full beam width in degrees (default 20)"
    )
    parser.add_argument(
        "--max-range",
        type=float,
        default=10.0,
        help="metres; ranges at or above mean no echo (default 10)",
    )
    parser.add_argument(
        "--min-range",
        type=float,
        default=0.1,
        help="metres; nearer cells are not updated (default 0.1)",
    )
    parser.add_argument(
        "--alpha",
        type=_alpha,
        default="per-metre",
        help="eq. 10's alpha: metres, per-metre or per-cell (default per-metre)",
    )
    parser.add_argument(
        "--tol", type=float, default=None, help="arc half-width in metres (default half a cell)"
    )
    parser.add_argument(
        "--half-life", type=float, default=None, metavar="SECONDS",
        help="forget evidence with this half-life in log seconds (default: never, the paper's)",
    )  # fmt: skip
    parser.add_argument(
        "--no-echo",
        choices=("free", "ignore"),
        default="free",
        help="what a no-echo reading does (default free)",
    )


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 (got {text!r})")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"expected a number > 0 (got {text!r})")
    return value


def _add_scale_options(parser: argparse.ArgumentParser) -> None:
    """Unbounded maps, checkpoints and fleet builds (``build``)."""
    group = parser.add_argument_group("large builds")
    group.add_argument(
        "--tile-cells", type=_positive_int, default=256,
        help="unbounded maps (no --bounds): tile side in cells (default 256)",
    )  # fmt: skip
    group.add_argument(
        "--checkpoint-every", type=_positive_int, metavar="N",
        help="write a checkpoint every N readings",
    )  # fmt: skip
    group.add_argument(
        "--checkpoint-seconds", type=_positive_float, metavar="S",
        help="write a checkpoint every S seconds",
    )  # fmt: skip
    group.add_argument(
        "--checkpoint", metavar="PATH", help="checkpoint file (default PREFIX.checkpoint.npz)"
    )
    group.add_argument(
        "--resume", action="store_true",
        help="continue from the checkpoint of an interrupted build (same input and options)",
    )  # fmt: skip
    group.add_argument(
        "--workers", type=_positive_int, metavar="N",
        help="build on a local Dask cluster of N worker processes (extra [dask])",
    )  # fmt: skip
    group.add_argument(
        "--scheduler", metavar="ADDRESS",
        help="build on an existing Dask cluster, e.g. tcp://host:8786 (extra [dask])",
    )  # fmt: skip
    group.add_argument(
        "--shards", type=_positive_int, metavar="K",
        help="fleet builds: split the readings into K shards by time (default 2 per worker)",
    )  # fmt: skip


def _sonar_from_args(args: argparse.Namespace) -> SonarModel:
    beam = args.beam_width_deg
    if not (math.isfinite(beam) and 0.0 < beam < 180.0):
        raise ConfigError(f"--beam-width-deg must be in (0, 180) degrees (got {beam:g})")
    return SonarModel(
        beam_width=math.radians(beam), max_range=args.max_range, min_range=args.min_range,
        alpha=args.alpha, tol=args.tol, no_echo=args.no_echo,
    )  # fmt: skip


def _add_log_options(parser: argparse.ArgumentParser) -> None:
    """Options for robot logs and bags (``build`` and ``info``)."""
    from respgrid.io.rigs import BUILTIN_RIGS

    rigs = "|".join(sorted(BUILTIN_RIGS))
    group = parser.add_argument_group("robot logs and bags")
    group.add_argument("--rig", help=f"sensor mounts: {rigs} or a rig TOML file")
    group.add_argument(
        "--topic", action="append", default=[], help="bag topic to read (repeatable; default: all)"
    )
    group.add_argument("--poses", help="column logs: the poses file (t x y yaw), ranges in INPUT")
    group.add_argument("--length-unit", default="m", help="column logs: m or mm (default m)")
    group.add_argument("--range-unit", help="column logs: m or mm (default: the length unit)")
    group.add_argument("--angle-unit", default="rad", help="column logs: rad, deg or tenth-deg")
    group.add_argument("--time-unit", default="s", help="column logs: s or ms (default s)")
    group.add_argument(
        "--no-echo-value", type=float, help="column logs: a range at or above it means no echo"
    )
    group.add_argument(
        "--time-tolerance", type=float, default=0.1,
        help="seconds between a reading and its nearest pose (default 0.1)",
    )  # fmt: skip
    group.add_argument(
        "--keep-repeats", action="store_true", help="RosAria: keep stale repeated sonar values"
    )
    group.add_argument("--robot-frame", default="base_link", help="tf frame of the robot")


def _transform(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,YAW_DEG (metres, degrees), got {text!r}")
    return values[0], values[1], values[2]


def _waypoints(text: str) -> list[tuple[float, float]]:
    try:
        points = [tuple(float(v) for v in pair.split(",")) for pair in text.split()]
    except ValueError:
        points = []
    if not points or any(len(p) != 2 for p in points):
        raise argparse.ArgumentTypeError(f"expected waypoints 'X,Y X,Y ...' (got {text!r})")
    return [(p[0], p[1]) for p in points]
