"""A physically grounded 2-D sonar simulator for specular environments.

Worlds of walls, boxes, doors and poles (:mod:`~respgrid.sim.world`), the echo physics of a
Polaroid 6500-class ranger (:mod:`~respgrid.sim.physics`, :mod:`~respgrid.sim.kernel`),
robot motion with drifting odometry (:mod:`~respgrid.sim.motion`), the run itself
(:mod:`~respgrid.sim.simulate`) and its ground truth (:mod:`~respgrid.sim.truth`).

Examples
--------
>>> from respgrid.sim import load_world, simulate
>>> run = simulate(load_world("paper-lab"), "rotating", rng=0)
>>> sorted(run.cause_counts())[:3]
['corner', 'edge', 'ghost']
"""

from respgrid.sim.kernel import CAUSES
from respgrid.sim.motion import MotionMode, OdometryModel, Trajectory
from respgrid.sim.physics import EchoModel, SideLobes, beam_pattern, plane_visibility_angle
from respgrid.sim.simulate import Echoes, SimRun, echo_paths, first_echoes, simulate
from respgrid.sim.truth import Truth, ground_truth
from respgrid.sim.world import (
    BUNDLED_WORLDS,
    Circle,
    Material,
    Polyline,
    RobotPath,
    World,
    load_world,
    world_from_toml,
    world_to_toml,
)

__all__ = [
    "BUNDLED_WORLDS",
    "CAUSES",
    "Circle",
    "EchoModel",
    "Echoes",
    "Material",
    "MotionMode",
    "OdometryModel",
    "Polyline",
    "RobotPath",
    "SideLobes",
    "SimRun",
    "Trajectory",
    "Truth",
    "World",
    "beam_pattern",
    "echo_paths",
    "first_echoes",
    "ground_truth",
    "load_world",
    "plane_visibility_angle",
    "simulate",
    "world_from_toml",
    "world_to_toml",
]
