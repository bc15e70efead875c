"""Robot profiles: named robots and the ways they are driven and logged (`--profile`).

A profile is what differs between the robots of real logs that a learner must survive:

| profile | what |
|---|---|
| `default` | today's simulated robot: heading drift 0.1-0.4 deg/m, scans at 10 Hz, never enters a room |
| `worn-pioneer` | a worn Pioneer: heading drift 2-3 deg/m, distance 2-5 % off, turns 1-3 % off |
| `room-visitor` | drives into the room behind a door at a fifth of the doors it passes and into open areas at half of them (about a third of its time off the map in the hallway) |
| `keyframes` | range data only once a metre driven (or half a radian turned), as a SLAM logger keeps it |
| `real` | all three at once, like the real logs that fail |

The true route beside the log (`LOG.route.parquet`) says where the robot was at every
odometry sample, in a room, an open area or a bend as well as on the map.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from pipeline.errors import GrowbwError
from pipeline.sim.robot import DrivingStyle, OdometryRanges
from pipeline.sim.simulator import SimulationSettings

__all__ = ["RobotProfile", "PROFILES", "robot_profile"]


@dataclass(frozen=True)
class RobotProfile:
    """A named robot: its odometry's error ranges, its driving style, its logging."""

    name: str
    description: str
    odometry: OdometryRanges = field(default_factory=OdometryRanges)
    style: DrivingStyle = field(default_factory=DrivingStyle)
    keyframe_m: float | None = None

    def settings(self, base: SimulationSettings | None = None) -> SimulationSettings:
        """Simulation settings for this robot (the rest from `base`)."""
        return replace(base or SimulationSettings(), odometry=self.odometry, style=self.style, keyframe_m=self.keyframe_m)


_WORN = OdometryRanges(scale=(0.02, 0.05), yaw_bias_deg_per_m=(2.0, 3.0), turn_scale=(0.01, 0.03))
_VISITS = DrivingStyle(room_visit_probability=0.2, open_visit_probability=0.5, visit_points=(1, 2), visit_pause_s=(1.0, 4.0))

PROFILES: dict[str, RobotProfile] = {
    p.name: p
    for p in (
        RobotProfile("default", "heading drift 0.1-0.4 deg/m, scans at 10 Hz, stays in the corridors"),
        RobotProfile("worn-pioneer", "heading drift 2-3 deg/m, distance 2-5 % and turns 1-3 % off", odometry=_WORN),
        RobotProfile("room-visitor", "into the room at a fifth of the doors it passes, into open areas at half", style=_VISITS),
        RobotProfile("keyframes", "range data once a metre driven or half a radian turned", keyframe_m=1.0),
        RobotProfile("real", "worn odometry, room visits and keyframes at once", odometry=_WORN, style=_VISITS, keyframe_m=1.0),
    )
}


def robot_profile(name: str) -> RobotProfile:
    """The profile of that name; a one-line error naming the known ones otherwise."""
    if name not in PROFILES:
        raise GrowbwError(f"--profile: {name!r} is not one of {', '.join(PROFILES)}")
    return PROFILES[name]
