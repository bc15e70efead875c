"""The realistic simulator as a stream: a building, a robot and its sensors -> events.

Like the paper's Xavier simulator (section 6) it knows nothing of the POMDP: the robot
drives continuous space, its odometry drifts, its sensors see walls, doors and junctions
through noise, and consecutive readings are correlated as in reality.

`prepare` draws the robot, its start and its route; `run` yields the simulation in
chunks (a few seconds each) holding the true motion, the odometry, the sensor readings and
the true place of every odometry sample; `simulation_events` turns the chunks into one
time-ordered stream of messages for a log writer. Times are int nanoseconds.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from pipeline.sim.frames import compass_of_yaw, wrap_angle
from pipeline.sim.motion import Trajectory, drive, pose_at
from pipeline.sim.odometry import (
    OdometrySamples,
    odometry_samples,
    sample_times,
    start_odometry,
)
from pipeline.sim.plans import StartPose, Step, draw_start, plan_route
from pipeline.sim.rangesensors import (
    LaserConfig,
    Mount,
    SonarRing,
    laser_scans,
    sonar_ranges,
)
from pipeline.sim.robot import DrivingStyle, OdometryRanges, RobotModel
from pipeline.sim.routes import coverage_walk
from pipeline.sim.world import World, locate

__all__ = [
    "SENSORS",
    "SimulationSettings",
    "Simulation",
    "TruePoses",
    "SimChunk",
    "TransformsEvent",
    "OdometryEvent",
    "ScanEvent",
    "RangeEvent",
    "Event",
    "KeyframeGate",
    "prepare",
    "run",
    "mounts",
    "chunk_events",
    "simulation_events",
]

SENSORS = ("laser", "sonar")


@dataclass(frozen=True)
class SimulationSettings:
    """What to simulate and at which rates."""

    coverage: int = 1
    sensor: str = "laser"
    start_time_ns: int = 1_704_067_200_000_000_000  # 2024-01-01T00:00:00Z
    control_dt_ns: int = 20_000_000
    odometry_period_ns: int = 50_000_000
    chunk_steps: int = 250
    style: DrivingStyle = field(default_factory=DrivingStyle)
    odometry: OdometryRanges = field(default_factory=OdometryRanges)
    laser: LaserConfig = field(default_factory=LaserConfig)
    sonar: SonarRing = field(default_factory=SonarRing)
    keyframe_m: float | None = None
    """Record range data only at keyframes, as a SLAM logger does: a laser scan (or a
    round of the sonar ring) once the robot has driven this far or turned `keyframe_rad`
    since the last one; None records at the sensor's rate."""
    keyframe_rad: float = 0.5

    def __post_init__(self) -> None:
        if self.sensor not in SENSORS:
            msg = f"sensor {self.sensor!r} is not one of {', '.join(SENSORS)}"
            raise ValueError(msg)
        if self.coverage < 1:
            msg = f"coverage {self.coverage} must be at least 1"
            raise ValueError(msg)


@dataclass(frozen=True)
class Simulation:
    """One simulated run before it is driven: building, robot, start, route and plan."""

    world: World
    robot: RobotModel
    start: StartPose
    route: tuple[str, ...]
    plan: tuple[Step, ...]


def prepare(
    world: World, rng: np.random.Generator, settings: SimulationSettings, robot: RobotModel | None = None
) -> Simulation:
    """Draw the robot's odometry errors (unless a robot is given: the same machine on
    another day), its start, a route covering every corridor `settings.coverage` times,
    and the plan that drives it."""
    robot_rng, start_rng, route_rng, plan_rng = rng.spawn(4)
    robot = robot if robot is not None else settings.odometry.draw(robot_rng)
    start = draw_start(world, start_rng)
    route = coverage_walk(
        world.topomap, start.first_node, route_rng, times=settings.coverage, lengths=world.lengths_m
    )
    plan = plan_route(world, start, route, settings.style, plan_rng)
    return Simulation(world, robot, start, tuple(route), tuple(plan))


@dataclass(frozen=True)
class TruePoses:
    """Where the robot truly was at each odometry sample, shapes (n,): pose in the building
    frame (yaw wrapped), the place (`pipeline.sim.world.locate`) and the compass heading."""

    t_ns: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    kind: np.ndarray
    index: np.ndarray
    position_m: np.ndarray
    heading: np.ndarray


@dataclass(frozen=True)
class SimChunk:
    """A few seconds of simulation: true motion, odometry, truth at the odometry times,
    laser scans (times (m,), ranges (m, beams)) and sonar firings (times, transducer,
    range, each (k,)); the sensor not simulated has no rows."""

    trajectory: Trajectory
    odometry: OdometrySamples
    truth: TruePoses
    scan_t_ns: np.ndarray
    scans_m: np.ndarray
    sonar_t_ns: np.ndarray
    sonar_index: np.ndarray
    sonar_range_m: np.ndarray


def run(sim: Simulation, rng: np.random.Generator, settings: SimulationSettings) -> Iterator[SimChunk]:
    """Drive the plan and sense along the way, chunk by chunk, in time order.

    Motion, odometry, laser and sonar draw from separate streams of `rng`, so the same
    generator gives the same motion and odometry whichever sensor is simulated.
    """
    drive_rng, odometry_rng, laser_rng, sonar_rng = rng.spawn(4)
    t0 = settings.start_time_ns
    walls = sim.world.walls
    laser, ring = settings.laser, settings.sonar
    state = start_odometry(t0, sim.start.yaw_rad)
    gate = KeyframeGate(settings.keyframe_m, settings.keyframe_rad)
    for traj in drive(sim.plan, sim.start, settings.style, drive_rng, t0, settings.control_dt_ns, settings.chunk_steps):
        lo, hi = traj.start_ns, traj.stop_ns
        t_odo = sample_times(lo, hi, settings.odometry_period_ns, t0)
        odometry, state = odometry_samples(traj, t_odo, state, sim.robot, odometry_rng)
        truth = _true_poses(sim.world, traj, t_odo)
        empty_t = np.empty(0, dtype=np.int64)
        scan_t, scans = empty_t, np.empty((0, laser.beams), dtype=np.float32)
        sonar_t, sonar_i, sonar_r = empty_t, empty_t, np.empty(0)
        if settings.sensor == "laser":
            scan_t = sample_times(lo, hi, laser.period_ns, t0 + laser.offset_ns)
            if gate.active:
                scan_t = scan_t[gate.keep(traj, scan_t, np.ones(len(scan_t), dtype=bool))]
            x, y, yaw, _ = pose_at(traj, scan_t)
            scans = laser_scans(walls, x, y, yaw, laser, laser_rng)
        else:
            origin = t0 + ring.offset_ns
            sonar_t = sample_times(lo, hi, ring.period_ns, origin)
            sonar_i = ((sonar_t - origin) // ring.period_ns) % len(ring.angles_deg)
            if gate.active:  # a round of the ring is kept or dropped as a whole
                keep = gate.keep(traj, sonar_t, sonar_i == 0)
                sonar_t, sonar_i = sonar_t[keep], sonar_i[keep]
            x, y, yaw, _ = pose_at(traj, sonar_t)
            sonar_r = sonar_ranges(walls, x, y, yaw, sonar_i, ring, sonar_rng)
        yield SimChunk(traj, odometry, truth, scan_t, scans, sonar_t, sonar_i, sonar_r)


class KeyframeGate:
    """Which range readings a keyframing logger keeps: a reading that starts a round is
    kept when the robot has driven `every_m` or turned `every_rad` since the last kept
    round; the rest of a round follows its start. State carries from chunk to chunk."""

    def __init__(self, every_m: float | None, every_rad: float) -> None:
        self.every_m, self.every_rad = every_m, every_rad
        self.last: tuple[float, float] | None = None
        self.keeping = False

    @property
    def active(self) -> bool:
        return self.every_m is not None

    def keep(self, traj: Trajectory, t_ns: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """Mask of the readings at `t_ns` (in the chunk) to keep; `starts` marks round starts."""
        _, _, yaw, s = pose_at(traj, t_ns)
        keep = np.zeros(len(t_ns), dtype=bool)
        for i in range(len(t_ns)):
            if starts[i]:
                due = self.last is None or (
                    s[i] - self.last[0] >= self.every_m or abs(yaw[i] - self.last[1]) >= self.every_rad
                )
                self.keeping = bool(due)
                if due:
                    self.last = (float(s[i]), float(yaw[i]))
            keep[i] = self.keeping
        return keep


def _true_poses(world: World, traj: Trajectory, t_ns: np.ndarray) -> TruePoses:
    x, y, yaw, _ = pose_at(traj, t_ns)
    place = locate(world, np.column_stack([x, y]))
    yaw = np.asarray(wrap_angle(yaw))
    return TruePoses(t_ns, x, y, yaw, place.kind, place.index, place.position_m, compass_of_yaw(yaw))


# --- events: what goes into the log -----------------------------------------------------


@dataclass(frozen=True, slots=True)
class TransformsEvent:
    """Static mounts on /tf_static: (parent, child, x_m, y_m, yaw_rad) each."""

    t_ns: int
    transforms: tuple[tuple[str, str, float, float, float], ...]


@dataclass(frozen=True, slots=True)
class OdometryEvent:
    """A nav_msgs/Odometry message: pose in `odom`, twist in `base_link`."""

    t_ns: int
    x_m: float
    y_m: float
    yaw_rad: float
    vx_mps: float
    wz_radps: float


@dataclass(frozen=True, slots=True)
class ScanEvent:
    """A sensor_msgs/LaserScan message; ranges shape (beams,), float32."""

    t_ns: int
    ranges_m: np.ndarray


@dataclass(frozen=True, slots=True)
class RangeEvent:
    """A sensor_msgs/Range message from sonar `sonar`."""

    t_ns: int
    sonar: int
    range_m: float


Event = TransformsEvent | OdometryEvent | ScanEvent | RangeEvent


def mounts(settings: SimulationSettings) -> tuple[Mount, ...]:
    """The mounts of the simulated sensor(s) on `base_link`."""
    return (settings.laser.mount,) if settings.sensor == "laser" else settings.sonar.mounts


def chunk_events(chunk: SimChunk) -> Iterator[Event]:
    """The messages of one chunk in time order (at equal times: odometry, scan, sonar)."""
    odo, n_scan, n_sonar = len(chunk.odometry), len(chunk.scan_t_ns), len(chunk.sonar_t_ns)
    t = np.concatenate([chunk.odometry.t_ns, chunk.scan_t_ns, chunk.sonar_t_ns])
    kind = np.repeat(np.array([0, 1, 2]), [odo, n_scan, n_sonar])
    row = np.concatenate([np.arange(odo), np.arange(n_scan), np.arange(n_sonar)])
    o = chunk.odometry
    for k in np.lexsort((kind, t)):
        i = int(row[k])
        if kind[k] == 0:
            yield OdometryEvent(
                int(o.t_ns[i]), float(o.x_m[i]), float(o.y_m[i]), float(o.yaw_rad[i]), float(o.vx_mps[i]), float(o.wz_radps[i])
            )
        elif kind[k] == 1:
            yield ScanEvent(int(chunk.scan_t_ns[i]), chunk.scans_m[i])
        else:
            yield RangeEvent(int(chunk.sonar_t_ns[i]), int(chunk.sonar_index[i]), float(chunk.sonar_range_m[i]))


def simulation_events(chunks: Iterable[SimChunk], settings: SimulationSettings) -> Iterator[Event]:
    """Every message of a run in time order: the static mounts first, then each chunk's."""
    yield TransformsEvent(
        settings.start_time_ns,
        tuple(("base_link", m.frame_id, m.x_m, m.y_m, m.yaw_rad) for m in mounts(settings)),
    )
    for chunk in chunks:
        yield from chunk_events(chunk)
