"""Stage `simulate`: map + truth -> a real robot log, and the true route beside it.

The log holds what a robot would record (odometry, laser scans or sonar ranges, the sensor
mounts on /tf_static); the true route never goes into it but into a Parquet file next to
it, `<log stem>.route.parquet`, one row per odometry sample, for scoring localisation.
The same seed gives the same messages in every container format.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.errors import GrowbwError
from pipeline.logs.writer import FORMATS, LogWriter
from pipeline.model.topomap import Heading, load_map
from pipeline.model.truth import load_truth
from pipeline.sim.profiles import robot_profile
from pipeline.sim.rangesensors import SonarRing
from pipeline.sim.simulator import (
    SENSORS,
    Event,
    OdometryEvent,
    RangeEvent,
    ScanEvent,
    SimChunk,
    SimulationSettings,
    TransformsEvent,
    TruePoses,
    prepare,
    run,
    simulation_events,
)
from pipeline.sim.variants import building_variant
from pipeline.sim.world import CORRIDOR, REGION, World, build_world
from pipeline.tables import table_schema, write_table

__all__ = [
    "format_for", "ROUTE_SCHEMA", "SimulationSummary", "route_path_for", "write_events", "route_table", "simulate_log"]

ROUTE_SCHEMA = table_schema("route")


@dataclass(frozen=True)
class SimulationSummary:
    """What a simulated run did; `steps` counts control steps of the true motion."""

    log_path: Path
    route_path: Path
    fmt: str
    sensor: str
    duration_s: float
    distance_m: float
    steps: int
    corridors_traversed: int
    route: tuple[str, ...]
    messages: Mapping[str, int]
    seconds: float

    def line(self) -> str:
        """One line for the terminal."""
        total = sum(self.messages.values())
        return (
            f"{self.log_path}: {self.duration_s:.0f} s simulated, {self.distance_m:.0f} m driven, "
            f"{self.corridors_traversed} corridor traversals, {total} messages "
            f"({self.seconds:.1f} s); true route in {self.route_path}"
        )


def route_path_for(log_path: Path) -> Path:
    """Where the true route of a log goes: `<log stem>.route.parquet` beside it."""
    return log_path.with_name(f"{log_path.stem}.route.parquet")


def write_events(writer: LogWriter, events: Iterable[Event], settings: SimulationSettings) -> Counter[str]:
    """Feed simulation events to a log writer; returns the number of messages per topic."""
    laser, ring = settings.laser, settings.sonar
    counts: Counter[str] = Counter()
    for event in events:
        if isinstance(event, OdometryEvent):
            writer.odometry(event.t_ns, event.x_m, event.y_m, event.yaw_rad, event.vx_mps, event.wz_radps)
            counts["/odom"] += 1
        elif isinstance(event, ScanEvent):
            writer.laser_scan(
                event.t_ns,
                event.ranges_m,
                laser.angle_min_rad,
                laser.angle_increment_rad,
                laser.range_min_m,
                laser.range_max_m,
                topic=laser.topic,
                frame_id=laser.mount.frame_id,
            )
            counts[laser.topic] += 1
        elif isinstance(event, RangeEvent):
            topic = ring.topic(event.sonar)
            writer.sonar_range(
                event.t_ns,
                event.range_m,
                topic,
                ring.mounts[event.sonar].frame_id,
                ring.range_min_m,
                ring.range_max_m,
                ring.field_of_view_rad,
            )
            counts[topic] += 1
        elif isinstance(event, TransformsEvent):
            writer.static_transforms(event.t_ns, event.transforms)
            counts["/tf_static"] += 1
    return counts


def route_table(world: World, truth: Iterable[TruePoses]) -> pa.Table:
    """The true route as a table (`ROUTE_SCHEMA`), from the truth of every chunk. Off the
    map, `kind` says room, alcove, open (an open area) or bend (a diagonal bend's passage)
    and `region` names it (`NODE:SIDE` behind a node's opening, `NODE:open`, `NODE:bend`)."""
    parts = list(truth)
    cat = {name: np.concatenate([getattr(p, name) for p in parts]) for name in TruePoses.__dataclass_fields__}
    kind, index = cat["kind"], cat["index"]
    names = np.array([*world.node_names, *world.corridor_names, ""], dtype=object)
    on_map = (kind >= 0) & (kind != REGION)
    offset = np.where(kind == CORRIDOR, len(world.node_names), 0)
    place = names[np.where(on_map, index + offset, len(names) - 1)]
    region_kinds = np.array([r.kind for r in world.regions] + ["outside"], dtype=object)
    region_names = np.array([r.name for r in world.regions] + [""], dtype=object)
    in_region = kind == REGION
    at = np.where(in_region, index, len(world.regions))
    kind_names = np.array(["outside", "node", "corridor", "outside"], dtype=object)[kind + 1]
    kind_names = np.where(in_region, region_kinds[at], kind_names)
    headings = np.array([h.name for h in Heading], dtype=object)[cat["heading"]]
    position = cat["position_m"]
    columns = [
        pa.array(cat["t_ns"], pa.int64()),
        pa.array(cat["x_m"], pa.float64()),
        pa.array(cat["y_m"], pa.float64()),
        pa.array(cat["yaw_rad"], pa.float64()),
        pa.array(kind_names, pa.string()),
        pa.array(place, pa.string(), mask=~on_map),
        pa.array(position, pa.float64(), mask=kind != CORRIDOR),
        pa.array(headings, pa.string()),
        pa.array(region_names[at], pa.string(), mask=~in_region),
    ]
    return pa.Table.from_arrays(columns, schema=ROUTE_SCHEMA)


class _Totals:
    """Keeps the truth of every chunk and the size of the run while chunks pass by."""

    def __init__(self) -> None:
        self.truth: list[TruePoses] = []
        self.steps = 0
        self.stop_ns = 0
        self.distance_m = 0.0

    def tap(self, chunks: Iterable[SimChunk]) -> Iterator[SimChunk]:
        for chunk in chunks:
            traj = chunk.trajectory
            self.truth.append(chunk.truth)
            self.steps += len(traj)
            self.stop_ns = traj.stop_ns
            self.distance_m = float(traj.s_m[-1] + traj.v_mps[-1] * traj.dt_ns * 1e-9)
            yield chunk


_SUFFIX_OF_FORMAT = {"mcap": ".mcap", "ros1": ".bag", "ros2": "", "ros2db3": ""}


def format_for(out_path: Path, fmt: str | None) -> str:
    """The container to write: `fmt`, or the one `out_path`'s name says; a one-line error
    when the two disagree (a .bag that holds MCAP would fool every tool that opens it)."""
    suffix = Path(out_path).suffix
    if fmt is None:
        guessed = {".mcap": "mcap", ".bag": "ros1", "": "ros2"}.get(suffix)
        if guessed is None:
            raise GrowbwError(f"--out {out_path}: name a .mcap or .bag file or a directory, or give --format")
        return guessed
    if fmt in _SUFFIX_OF_FORMAT and suffix in (".mcap", ".bag") and suffix != _SUFFIX_OF_FORMAT[fmt]:
        raise GrowbwError(f"--out {out_path}: a {fmt} log is not a {suffix} file")
    return fmt


def _check_options(coverage: int, sensor: str, fmt: str) -> None:
    if sensor not in SENSORS:
        raise GrowbwError(f"--sensor: {sensor!r} is not one of {', '.join(SENSORS)}")
    if fmt not in FORMATS:
        raise GrowbwError(f"--format: {fmt!r} is not one of {', '.join(FORMATS)}")
    if coverage < 1:
        raise GrowbwError(f"--coverage: {coverage} must be at least 1")


def simulate_log(
    map_path: Path | str,
    truth_path: Path | str,
    out_path: Path | str,
    seed: int,
    coverage: int = 1,
    sensor: str = "laser",
    fmt: str = "mcap",
    robot_seed: int | None = None,
    dead_sonars: tuple[int, ...] = (),
    profile: str = "default",
    building: str = "plain",
) -> SimulationSummary:
    """Simulate the robot driving every corridor `coverage` times from a random start;
    write the log at `out_path` in container `fmt` and the true route beside it.

    `robot_seed` draws the robot's odometry errors apart from the run's seed, so that one
    machine can drive many runs (a fleet's robot, night after night); `dead_sonars` lists
    transducers that have failed (they never hear an echo); `profile` names the robot
    (`pipeline.sim.profiles`) and `building` the way the building is drawn
    (`pipeline.sim.variants`)."""
    started = time.perf_counter()
    _check_options(coverage, sensor, fmt)
    robot_kind, variant = robot_profile(profile), building_variant(building)
    map_path, truth_path, out_path = Path(map_path), Path(truth_path), Path(out_path)
    topomap = load_map(map_path)
    truth = load_truth(truth_path, topomap)
    world_rng, plan_rng, run_rng = np.random.default_rng(seed).spawn(3)
    world = build_world(topomap, truth, world_rng, source=str(truth_path), variant=variant)
    settings = robot_kind.settings(SimulationSettings(coverage=coverage, sensor=sensor, sonar=SonarRing(dead=tuple(dead_sonars))))
    robot = settings.odometry.draw(np.random.default_rng(robot_seed)) if robot_seed is not None else None
    sim = prepare(world, plan_rng, settings, robot)
    totals = _Totals()
    with LogWriter(out_path, fmt) as writer:
        chunks = totals.tap(run(sim, run_rng, settings))
        counts = write_events(writer, simulation_events(chunks, settings), settings)
    route_path = write_table(route_table(world, totals.truth), route_path_for(out_path))
    return SimulationSummary(
        log_path=out_path,
        route_path=route_path,
        fmt=fmt,
        sensor=sensor,
        duration_s=(totals.stop_ns - settings.start_time_ns) * 1e-9,
        distance_m=totals.distance_m,
        steps=totals.steps,
        corridors_traversed=len(sim.route) - 1 + (sim.start.corridor is not None),
        route=sim.route,
        messages=dict(counts),
        seconds=time.perf_counter() - started,
    )
