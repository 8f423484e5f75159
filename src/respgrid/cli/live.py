"""``respgrid live``: the ROS 1 node, with the map options of ``build`` that make sense live."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from respgrid.cli.build import recipe_from_args
from respgrid.cli.options import (
    _add_map_options,
    _add_robot_options,
    _add_tile_option,
    _positive_float,
)
from respgrid.errors import ConfigError

# Methods that need the whole log at once; a node maps reading by reading.
_BATCH_METHODS = ("forward",)


def add_live_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``respgrid live`` to the subcommands."""
    live = sub.add_parser(
        "live", help="map live: a ROS 1 node publishing the map", description=cmd_live.__doc__
    )
    _add_map_options(live)
    robot = live.add_argument_group("robot")
    _add_robot_options(robot)
    _add_tile_option(robot)
    ros = live.add_argument_group("ROS")
    ros.add_argument(
        "--sonar-topic",
        action="append",
        metavar="TOPIC",
        help="sensor_msgs/Range, PointCloud or PointCloud2 topic (repeatable; "
        "default /RosAria/sonar)",
    )
    ros.add_argument(
        "--odom-topic",
        default="/RosAria/pose",
        metavar="TOPIC",
        help="nav_msgs/Odometry topic of the robot poses (default /RosAria/pose)",
    )
    ros.add_argument(
        "--pose-source",
        choices=("odometry", "tf"),
        default="odometry",
        help="robot poses from --odom-topic (default) or from the robot frame's /tf transform",
    )
    ros.add_argument(
        "--map-topic",
        default="/map",
        metavar="TOPIC",
        help="the latched nav_msgs/OccupancyGrid (default /map; updates on TOPIC_updates)",
    )
    ros.add_argument(
        "--rate", type=_positive_float, default=1.0, help="full maps per second (default 1)"
    )
    ros.add_argument(
        "--update-rate",
        type=float,
        default=4.0,
        help="map_msgs/OccupancyGridUpdate messages per second between full maps "
        "(default 4; 0: none)",
    )
    ros.add_argument(
        "--mode",
        choices=("trinary", "scale"),
        default="trinary",
        help="trinary from coverage (default, as export map-server) or scale (grey levels)",
    )
    ros.add_argument(
        "--wait",
        type=_positive_float,
        default=1.0,
        metavar="SECONDS",
        help="wall seconds a reading waits for its pose and a silent sonar topic is waited "
        "for (default 1)",
    )
    ros.add_argument("--save", metavar="PREFIX", help="on shutdown, write the state to PREFIX.npz")
    ros.add_argument("--overwrite", action="store_true", help="replace an existing PREFIX.npz")
    live.set_defaults(func=cmd_live)


def cmd_live(args: argparse.Namespace) -> int:
    """``respgrid live``: a ROS 1 node that maps sonar readings as they arrive and publishes
    the map (latched) on /map, its changes on /map_updates and its counts on /diagnostics.

    Ctrl-C or ``rosnode kill`` stops it: it maps what is still waiting, writes --save
    PREFIX.npz if asked, and exits 0. Needs a ROS master (roscore) and rospy.

    Unless ``RESPGRID_NUMPY_KERNELS`` says otherwise, the node runs the compiled kernels
    from its first reading (``never``, :mod:`respgrid.fusion.dispatch`): on a fresh install
    it compiles while the first messages wait, not minutes into a run when the numpy twin's
    budget runs out, which would stall a map the robot is already using.
    """
    from respgrid.fusion import dispatch
    from respgrid.io.rigs import load_rig
    from respgrid.live.feed import FeedOptions
    from respgrid.live.mapping import MapOptions
    from respgrid.live.node import NodeOptions, run_node

    if args.method in _BATCH_METHODS:
        raise ConfigError(
            f"--method {args.method} is a batch method (it needs the whole log at once); "
            "map live with bayes, dempster-shafer or winner-take-all, or map the bag "
            "afterwards with respgrid build"
        )
    recipe = recipe_from_args(args)
    if dispatch.ENV_VAR not in os.environ:
        dispatch.set_numpy_kernels("never")
    feed = FeedOptions(
        rig=None if args.rig is None else load_rig(args.rig),
        robot_frame=args.robot_frame,
        map_frame=args.map_frame,
        time_tolerance=args.time_tolerance,
        keep_repeats=args.keep_repeats,
        wait=args.wait,
    )
    options = NodeOptions(
        feed=feed,
        map=MapOptions(recipe=recipe, margin=args.margin, mode=args.mode),
        sonar_topics=tuple(args.sonar_topic or ("/RosAria/sonar",)),
        odom_topic=args.odom_topic,
        pose_source=args.pose_source,
        map_topic=args.map_topic,
        rate=args.rate,
        update_rate=args.update_rate,
        save=None if args.save is None else Path(args.save),
        overwrite=args.overwrite,
    )
    return run_node(options)
