"""The ``respgrid`` command line: one small function per subcommand, no algorithm code.

Errors a user can act on (:class:`respgrid.errors.RespgridError`) print ``error: ...`` and
exit with status 1; anything else is a bug and shows its traceback. Ctrl-C prints
``interrupted`` and exits with status 130, after the command's output set
(:mod:`respgrid.core.outputs`) removed what it had staged; a command for which Ctrl-C is
the normal way to stop catches ``KeyboardInterrupt`` itself.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Sequence

from respgrid import _interrupt
from respgrid._version import __version__
from respgrid.cli.build import cmd_build, cmd_info
from respgrid.cli.commands import (
    cmd_demo,
    cmd_export,
    cmd_figures,
    cmd_merge,
    cmd_rig_show,
    cmd_simulate,
    cmd_world_show,
)
from respgrid.cli.live import add_live_parser
from respgrid.cli.options import (
    _add_log_options,
    _add_map_options,
    _add_scale_options,
    _seed,
    _transform,
    _waypoints,
    join_negative_values,
)
from respgrid.core.text import printable
from respgrid.errors import RespgridError

__all__ = ["OUT_TABLE", "build_parser", "main"]

#: What ``--out`` names, per command (``respgrid --help`` and the README show this table).
OUT_TABLE = """\
--out, by command:
  build         PREFIX  PREFIX.npz, PREFIX.png; robot logs also PREFIX.yaml, PREFIX.pgm
  export        PREFIX  map-server: PREFIX.yaml + PREFIX.pgm (scale: .png);
                        png: PREFIX-occupancy.png, ...; diagnostics: PREFIX-coverage.png, ...
  export --format rosbag
                FOLDER  the ROS 2 bag folder
  merge         FILE    the merged state; .npz is appended when missing
  simulate      FOLDER  FOLDER/readings.csv, truth.npz, truth.png, summary.json
  demo          FOLDER  FOLDER/figure2.png, truth.png, metrics.json, report.md
  figures       FOLDER  FOLDER/NAME.png and NAME.json
  rig show, world show
                FILE    the PNG
A PREFIX may not be empty, '.', '..' or end in '/' (maps/ -> give maps/lab). A FOLDER may
be '.'. Outputs are written together at the end: after an error or Ctrl-C none is left.
Negative numbers are taken as written: --bounds -1,-1,7,5.
"""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``respgrid`` command."""
    parser = argparse.ArgumentParser(
        prog="respgrid",
        description="Response-grid sonar mapping for mobile robots (specular rooms).",
        epilog=OUT_TABLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"respgrid {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    build = sub.add_parser("build", help="build a map from readings", description=cmd_build.__doc__)
    build.add_argument(
        "input",
        nargs="+",
        help="readings CSV (t,x,y,theta,range[,sensor]), log spec (.toml), ROS bag "
        "(.bag, ROS 2 bag folder, .db3, .mcap), column log (with --rig) or a folder of "
        "such inputs (a folder holding metadata.yaml is one ROS 2 bag); several are "
        "mapped together, in order",
    )
    build.add_argument(
        "--out",
        required=True,
        metavar="PREFIX",
        help="output prefix: writes PREFIX.npz and PREFIX.png (robot logs: also PREFIX.yaml "
        "and PREFIX.pgm); not a folder: maps/lab, not maps/",
    )
    build.add_argument("--overwrite", action="store_true", help="replace existing output files")
    _add_map_options(build)
    _add_log_options(build)
    _add_scale_options(build)
    build.set_defaults(func=cmd_build)

    info = sub.add_parser("info", help="describe a robot log or bag", description=cmd_info.__doc__)
    info.add_argument("input", help="log spec (.toml), ROS bag, or column log (with --rig)")
    _add_log_options(info)
    info.set_defaults(func=cmd_info)

    add_live_parser(sub)

    export = sub.add_parser("export", help="export a saved map", description=cmd_export.__doc__)
    export.add_argument("state", help="a state file written by build (PREFIX.npz)")
    export.add_argument(
        "--format", required=True, choices=("map-server", "png", "rosbag", "diagnostics")
    )
    export.add_argument(
        "--out",
        required=True,
        metavar="PREFIX",
        help="output prefix (rosbag: the bag folder); see respgrid --help",
    )
    export.add_argument(
        "--mode",
        choices=("trinary", "scale"),
        default="trinary",
        help="map-server and rosbag: trinary (default) or scale (undecided cells in grey)",
    )
    export.add_argument(
        "--storage", choices=("sqlite3", "mcap"), default="sqlite3", help="rosbag storage"
    )
    export.add_argument("--occupied-thresh", type=float, help="occupancy above: occupied")
    export.add_argument("--free-thresh", type=float, help="occupancy below (well measured): free")
    export.add_argument("--coverage", type=float, help="share of direction bins for well measured")
    export.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    export.add_argument(
        "--pool", type=int, default=1, help="diagnostics: specularity over (2k+1)^2 cells (1)"
    )
    export.set_defaults(func=cmd_export)

    merge_cmd = sub.add_parser("merge", help="merge saved maps", description=cmd_merge.__doc__)
    merge_cmd.add_argument("states", nargs="+", help="state files (.npz) to merge")
    merge_cmd.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="the merged state file; .npz is appended when missing (as build does)",
    )
    merge_cmd.add_argument(
        "--transform",
        type=_transform,
        action="append",
        default=[],
        help="X,Y,YAW_DEG of a map's frame in the first map's frame, once per map",
    )
    merge_cmd.add_argument("--overwrite", action="store_true", help="replace an existing file")
    merge_cmd.add_argument(
        "--allow-duplicates",
        action="store_true",
        help="merge maps holding the same state (refused by default: evidence counted twice)",
    )
    merge_cmd.set_defaults(func=cmd_merge)

    figures = sub.add_parser(
        "figures", help="reproduce the figures beyond the paper", description=cmd_figures.__doc__
    )
    figures.add_argument(
        "name", choices=("diagnostics", "forgetting", "headline", "transforms", "corridor", "all")
    )
    figures.add_argument("--out", required=True, help="output folder")
    figures.add_argument(
        "--log", default=None, help="corridor: the log to measure (a log spec, bag or column log)"
    )
    figures.add_argument("--seed", type=_seed, default=0, help="simulation seed (default 0)")
    figures.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    figures.set_defaults(func=cmd_figures)

    rig = sub.add_parser("rig", help="inspect rigs")
    rig_sub = rig.add_subparsers(dest="rig_command", required=True, metavar="COMMAND")
    rig_show = rig_sub.add_parser("show", help="draw a rig", description=cmd_rig_show.__doc__)
    rig_show.add_argument("rig", help="p3dx, rotating or a rig TOML file")
    rig_show.add_argument("--out", required=True, help="PNG to write")
    rig_show.add_argument("--overwrite", action="store_true", help="replace an existing file")
    rig_show.set_defaults(func=cmd_rig_show)

    demo = sub.add_parser(
        "demo", help="reproduce the paper's experiment", description=cmd_demo.__doc__
    )
    demo.add_argument(
        "--out", default="respgrid-demo", help="output folder (default ./respgrid-demo)"
    )
    demo.add_argument("--seeds", type=int, default=3, help="simulated runs per world (default 3)")
    demo.add_argument(
        "--worlds", default="paper-lab", help="comma-separated worlds, or 'all' (default paper-lab)"
    )
    demo.add_argument(
        "--forward",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="score the forward map on every run too (default: in the full study only)",
    )
    demo.set_defaults(func=cmd_demo)

    simulate = sub.add_parser(
        "simulate", help="simulate sonar readings in a world", description=cmd_simulate.__doc__
    )
    simulate.add_argument(
        "world", help="paper-lab, mirror-hallway, office, a .toml or a map_server .yaml"
    )
    simulate.add_argument("--out", required=True, help="output folder")
    simulate.add_argument(
        "--rig", default=None, help="rig name or file (default: the world's, else rotating)"
    )
    simulate.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    simulate.add_argument(
        "--sweeps", type=int, default=None, help="stops along the path (default: the world's)"
    )
    simulate.add_argument(
        "--multipath-order",
        type=int,
        choices=(0, 1, 2),
        default=2,
        help="extra reflections per path (default 2)",
    )
    simulate.add_argument(
        "--path", type=_waypoints, default=None, help="waypoints 'X,Y X,Y ...' in metres"
    )
    simulate.add_argument("--no-multipath", action="store_true", help="direct echoes only")
    simulate.add_argument(
        "--margin-db",
        type=float,
        default=None,
        help="on-axis margin over threshold in dB (default 55, the paper's)",
    )
    simulate.add_argument("--perfect-odometry", action="store_true", help="log the true poses")
    simulate.add_argument(
        "--resolution",
        type=float,
        default=0.04,
        help="truth grid cell size in metres (default 0.04)",
    )
    simulate.add_argument("--no-picture", action="store_true", help="skip truth.png")
    simulate.add_argument("--overwrite", action="store_true", help="replace existing output files")
    simulate.set_defaults(func=cmd_simulate)

    world = sub.add_parser("world", help="inspect simulator worlds")
    world_sub = world.add_subparsers(dest="world_command", required=True, metavar="ACTION")
    show = world_sub.add_parser("show", help="draw a world", description=cmd_world_show.__doc__)
    show.add_argument(
        "world", help="paper-lab, mirror-hallway, office, a .toml or a map_server .yaml"
    )
    show.add_argument("--out", required=True, help="PNG to write")
    show.add_argument("--overwrite", action="store_true", help="replace an existing file")
    show.set_defaults(func=cmd_world_show)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    try:
        return int(args.func(args))
    except RespgridError as exc:
        print(f"error: {printable(exc)}", file=sys.stderr)
        return 1
    except MemoryError as exc:  # an allocation no up-front check foresaw: still no traceback
        detail = printable(exc) or "an allocation failed"
        print(
            f"error: out of memory ({detail}); use coarser cells (--resolution), smaller "
            "--bounds, or fewer readings or sweeps",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:
        # The command's output set removed its staged files on the way out.
        _interrupt.handled()
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (respgrid ... | head): not an error of ours.
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - let interpreter exit flush quietly
        return 0


_interrupt.release()  # imported: from here on Ctrl-C is the command's KeyboardInterrupt
