"""The simulator: buildings in continuous space, a robot that drives them, and its log.

- `world` (with `layout`, `openings`, `geometry`, `rays`, `frames`): the building laid out
  from a map and its true lengths; `build_world`, `locate`, `cast_rays`.
- `robot` (odometry errors, driving style), `plans` (routes driven as motion primitives),
  `motion` (the exact true motion), `odometry` (what the wheels report), `rangesensors`
  (laser and sonar): the robot; `simulator` puts them together as a stream of messages.
- `routes` (coverage walks), `sampling` (traces sampled from a known POMDP), `buildings`
  (generated grid buildings).
"""

from pipeline.sim.buildings import GeneratedBuilding, grid_building
from pipeline.sim.rangesensors import LaserConfig, SonarRing
from pipeline.sim.rays import cast_rays
from pipeline.sim.robot import DrivingStyle, OdometryErrors, RobotModel, draw_robot
from pipeline.sim.routes import coverage_walk
from pipeline.sim.sampling import sample_traces, true_model
from pipeline.sim.simulator import (
    SimChunk,
    Simulation,
    SimulationSettings,
    TruePoses,
    prepare,
    run,
    simulation_events,
)
from pipeline.sim.world import World, WorldParams, build_world, locate

__all__ = [
    "GeneratedBuilding",
    "grid_building",
    "LaserConfig",
    "SonarRing",
    "cast_rays",
    "DrivingStyle",
    "OdometryErrors",
    "RobotModel",
    "draw_robot",
    "coverage_walk",
    "sample_traces",
    "true_model",
    "Simulation",
    "SimulationSettings",
    "SimChunk",
    "TruePoses",
    "prepare",
    "run",
    "simulation_events",
    "World",
    "WorldParams",
    "build_world",
    "locate",
]
