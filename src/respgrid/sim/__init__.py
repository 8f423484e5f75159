"""A physically grounded 2-D sonar simulator for specular environments.

Worlds of walls, boxes, doors and poles (:mod:`~respgrid.sim.world`, compiled to flat arrays
by :mod:`~respgrid.sim.geometry`, read from map_server maps by :mod:`~respgrid.sim.mapworld`),
the echo physics of a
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

from respgrid.sim import world as _world
from respgrid.sim.geometry import compile_world
from respgrid.sim.kernel import CAUSES
from respgrid.sim.mapworld import world_from_map_server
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

# world.py, the bottom of the simulator, imports none of the modules above it: the compiler of
# World.geometry and the reader of map_server maps that load_world uses are handed down here.
_world.register_geometry_compiler(compile_world)
_world.register_world_reader((".yaml", ".yml"), world_from_map_server)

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
