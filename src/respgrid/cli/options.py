"""Argument types and the option groups shared by the subcommands."""

from __future__ import annotations

import argparse
import math
import os
import re
import sys

from respgrid.core.sonar import SonarModel
from respgrid.core.text import printable
from respgrid.errors import ConfigError
from respgrid.fusion import Method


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


def check_prefix(text: str, *, writes: str = "PREFIX.npz and PREFIX.png") -> None:
    """Refuse an ``--out`` prefix that names no file: empty, ``.``, ``..`` or a folder/."""
    base = os.path.basename(text)
    if base in ("", ".", ".."):
        example = "map" if not text.strip() else os.path.join(os.path.normpath(text), "map")
        what = "is empty" if not text.strip() else "names a folder"
        raise ConfigError(
            f"--out {text!r} {what}, not a prefix: give a prefix such as {example!r} "
            f"(writes {writes.replace('PREFIX', example)})"
        )


def check_file(text: str, example: str) -> None:
    """Refuse an ``--out`` file that is empty, ``.``, ``..`` or ends in a slash."""
    base = os.path.basename(text)
    if base in ("", ".", ".."):
        suggestion = example if not text.strip() else os.path.join(os.path.normpath(text), example)
        raise ConfigError(f"--out {text!r} names no file: give one such as {suggestion!r}")


def check_folder(text: str) -> None:
    """Refuse an empty ``--out`` folder (``.`` is the current folder)."""
    if not text.strip():
        raise ConfigError(f"--out {text!r} is empty: give a folder such as 'out' ('.' for here)")


def check_bag_folder(text: str) -> None:
    """Refuse an ``--out`` bag folder that is empty, ``.`` or ``..`` (a bag needs a new name)."""
    base = os.path.basename(text.rstrip("/"))
    if base in ("", ".", ".."):
        example = "map_bag" if not text.strip() else os.path.join(os.path.normpath(text), "map_bag")
        raise ConfigError(
            f"--out {text!r} names no new folder: a ROS 2 bag is a folder of its own; "
            f"give one such as {example!r}"
        )


#: Options whose value may start with a minus sign (a negative coordinate).
NUMERIC_LIST_OPTIONS = ("--bounds", "--transform", "--path")
_NUMERIC_START = re.compile(r"^-(\d|\.\d)")


def join_negative_values(argv: list[str]) -> list[str]:
    """``--bounds -1,-1,7,5`` as ``--bounds=-1,-1,7,5``: argparse would take the value for an
    option because it starts with a minus sign.

    Examples
    --------
    >>> join_negative_values(["build", "a.csv", "--bounds", "-1,-1,7,5"])
    ['build', 'a.csv', '--bounds=-1,-1,7,5']
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--":
            out += argv[i:]
            break
        if arg in NUMERIC_LIST_OPTIONS and i + 1 < len(argv) and _NUMERIC_START.match(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def _add_map_options(parser: argparse.ArgumentParser) -> None:
    """Method, grid and sonar-model options shared by every command that builds a map."""
    methods = ", ".join(m.value for m in Method)
    parser.add_argument(
        "--method",
        default="bayes",
        help=f"fusion method: {methods} (default bayes); build also takes forward, the "
        "forward-model map of the whole log (docs/forward-map.md)",
    )
    parser.add_argument(
        "--directions", "-n", type=int, default=8, help="direction bins per cell (default 8)"
    )
    parser.add_argument(
        "--resolution", type=float, default=0.04, help="cell size in metres (default 0.04)"
    )
    parser.add_argument(
        "--bounds",
        type=_bounds,
        metavar="XMIN,YMIN,XMAX,YMAX",
        help="in metres, negative values as written (--bounds -1,-1,7,5); "
        "default: unbounded, tiles made as readings arrive",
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
        "--half-life",
        type=float,
        default=None,
        metavar="SECONDS",
        help="forget evidence with this half-life in log seconds (default: never, the paper's)",
    )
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


def _seed(text: str) -> int:
    """A random seed: an integer >= 0 (numpy's generators take no negative seed)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0 (got {text!r})")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"expected a number > 0 (got {text!r})")
    return value


def _add_tile_option(group: argparse._ActionsContainer) -> None:
    group.add_argument(
        "--tile-cells",
        type=_positive_int,
        default=256,
        help="unbounded maps (no --bounds): tile side in cells (default 256)",
    )


def _add_scale_options(parser: argparse.ArgumentParser) -> None:
    """Unbounded maps, checkpoints and fleet builds (``build``)."""
    group = parser.add_argument_group("large builds")
    _add_tile_option(group)
    group.add_argument(
        "--checkpoint-every",
        type=_positive_int,
        metavar="N",
        help="write a checkpoint every N readings",
    )
    group.add_argument(
        "--checkpoint-seconds",
        type=_positive_float,
        metavar="S",
        help="write a checkpoint every S seconds",
    )
    group.add_argument(
        "--checkpoint", metavar="PATH", help="checkpoint file (default PREFIX.checkpoint.npz)"
    )
    group.add_argument(
        "--resume",
        action="store_true",
        help="continue from the checkpoint of an interrupted build (same input and options)",
    )
    group.add_argument(
        "--workers",
        type=_positive_int,
        metavar="N",
        help="build on a local Dask cluster of N worker processes (extra [dask])",
    )
    group.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="build on an existing Dask cluster, e.g. tcp://host:8786 (extra [dask])",
    )
    group.add_argument(
        "--shards",
        type=_positive_int,
        metavar="K",
        help="fleet builds: split the readings into K shards by time (default 2 per worker)",
    )


def _sonar_from_args(args: argparse.Namespace) -> SonarModel:
    beam = args.beam_width_deg
    if not (math.isfinite(beam) and 0.0 < beam < 180.0):
        raise ConfigError(f"--beam-width-deg must be in (0, 180) degrees (got {beam:g})")
    return SonarModel(
        beam_width=math.radians(beam),
        max_range=args.max_range,
        min_range=args.min_range,
        alpha=args.alpha,
        tol=args.tol,
        no_echo=args.no_echo,
    )


def _add_robot_options(group: argparse._ActionsContainer) -> None:
    """The rig, frames and pose matching of robot logs, bags and the live node."""
    from respgrid.io.rigs import BUILTIN_RIGS

    rigs = "|".join(sorted(BUILTIN_RIGS))
    group.add_argument("--rig", help=f"sensor mounts: {rigs} or a rig TOML file")
    group.add_argument(
        "--time-tolerance",
        type=float,
        default=0.1,
        help="seconds between a reading and its nearest pose (default 0.1)",
    )
    group.add_argument(
        "--keep-repeats", action="store_true", help="RosAria: keep stale repeated sonar values"
    )
    group.add_argument("--robot-frame", default="base_link", help="tf frame of the robot")
    group.add_argument(
        "--map-frame",
        metavar="FRAME",
        help="compose the robot poses up the tf chain to this frame (e.g. map above odom; "
        "default: the poses' own frame)",
    )


def _add_log_options(parser: argparse.ArgumentParser) -> None:
    """Options for robot logs and bags (``build`` and ``info``)."""
    group = parser.add_argument_group("robot logs and bags")
    _add_robot_options(group)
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


def _warn(warnings: list[str]) -> None:
    """Print each warning as ``warning: ...`` on stderr (the command goes on)."""
    for text in warnings:
        print(f"warning: {printable(text)}", file=sys.stderr)
