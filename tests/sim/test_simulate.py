"""The simulator's event stream, its reproducibility, and `simulate_log` end to end."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.errors import GrowbwError, TruthError
from pipeline.logs.reader import open_log
from pipeline.model.topomap import load_map
from pipeline.model.truth import load_truth
from pipeline.sim.simulator import (
    OdometryEvent,
    RangeEvent,
    ScanEvent,
    SimulationSettings,
    TransformsEvent,
    prepare,
    run,
    simulation_events,
)
from pipeline.sim.world import build_world
from stages.simulate import ROUTE_SCHEMA, format_for, route_path_for, simulate_log
from tests.helpers import EXAMPLES

SMALL_MAP = """\
# small: an L of two corridors, a door opposite the corner's second corridor
name: small
nodes:
  J0: {}
  J1: {openings: [S]}
  J2: {}
corridors:
  c0: {from: J0, to: J1, heading: E}
  c1: {from: J1, to: J2, heading: N}
"""


@pytest.fixture
def small(tmp_path: Path) -> tuple[Path, Path]:
    (tmp_path / "map.yaml").write_text(SMALL_MAP)
    (tmp_path / "truth.csv").write_text("corridor,length_m\nc0,5\nc1,4\n")
    return tmp_path / "map.yaml", tmp_path / "truth.csv"


def events_of(map_path: Path, truth_path: Path, seed: int, sensor: str, limit: int | None = None) -> list:
    topomap = load_map(map_path)
    world_rng, plan_rng, run_rng = np.random.default_rng(seed).spawn(3)
    world = build_world(topomap, load_truth(truth_path, topomap), world_rng)
    settings = SimulationSettings(sensor=sensor)
    sim = prepare(world, plan_rng, settings)
    return list(itertools.islice(simulation_events(run(sim, run_rng, settings), settings), limit))


def same(a: object, b: object) -> bool:
    if isinstance(a, ScanEvent) and isinstance(b, ScanEvent):
        return a.t_ns == b.t_ns and np.array_equal(a.ranges_m, b.ranges_m, equal_nan=True)
    return a == b


def test_events_are_time_ordered_at_their_rates(small):
    events = events_of(*small, seed=1, sensor="laser")
    assert isinstance(events[0], TransformsEvent)
    assert events[0].transforms == (("base_link", "laser", 0.15, 0.0, 0.0),)
    t = np.array([e.t_ns for e in events])
    assert (np.diff(t) >= 0).all()
    odo = np.array([e.t_ns for e in events if isinstance(e, OdometryEvent)])
    scans = np.array([e.t_ns for e in events if isinstance(e, ScanEvent)])
    assert set(np.diff(odo)) == {50_000_000} and set(np.diff(scans)) == {100_000_000}
    assert all(len(e.ranges_m) == 181 for e in events if isinstance(e, ScanEvent))


def test_sonars_fire_in_turn(small):
    events = events_of(*small, seed=1, sensor="sonar", limit=400)
    assert [m[1] for m in events[0].transforms] == [f"sonar_{i}" for i in range(8)]
    firings = [e for e in events if isinstance(e, RangeEvent)]
    assert [e.sonar for e in firings[:16]] == list(range(8)) * 2
    assert set(np.diff([e.t_ns for e in firings])) == {40_000_000}


def test_a_seed_gives_the_same_run_and_both_sensors_the_same_motion(small):
    a = events_of(*small, seed=4, sensor="laser")
    b = events_of(*small, seed=4, sensor="laser")
    assert len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    sonar = events_of(*small, seed=4, sensor="sonar")
    odometry = [e for e in a if isinstance(e, OdometryEvent)]
    assert odometry == [e for e in sonar if isinstance(e, OdometryEvent)]
    other = [e for e in events_of(*small, seed=5, sensor="laser") if isinstance(e, OdometryEvent)]
    assert other != odometry


def test_simulate_writes_the_same_messages_in_every_container(small, tmp_path):
    logs = {}
    for fmt, name in (("mcap", "run.mcap"), ("ros2", "run-ros2"), ("ros2db3", "run-db3"), ("ros1", "run.bag")):
        summary = simulate_log(*small, tmp_path / name, seed=3, fmt=fmt)
        with open_log(summary.log_path) as reader:
            assert reader.selection.sensor == "laser" and not reader.warnings
            logs[fmt] = [(m.topic, m.t_ns, m.record) for m in reader.messages()]
        assert sum(summary.messages.values()) == len(logs[fmt])
    first = logs["mcap"]
    assert {t for t, _, _ in first} == {"/odom", "/scan", "/tf_static"}  # the truth is not in the log
    for fmt, messages in logs.items():
        assert messages == first, fmt


def test_the_true_route_goes_beside_the_log(small, tmp_path):
    out = tmp_path / "logs" / "walk.mcap"
    summary = simulate_log(*small, out, seed=6, sensor="sonar", coverage=2)
    assert summary.route_path == route_path_for(out) == tmp_path / "logs" / "walk.route.parquet"
    route = pq.read_table(summary.route_path)
    assert route.schema.equals(ROUTE_SCHEMA, check_metadata=False)
    assert route.num_rows == summary.messages["/odom"]
    places = set(route.column("place").to_pylist())
    assert {"c0", "c1", "J1"} <= places <= {"J0", "J1", "J2", "c0", "c1"}
    kinds = route.column("kind").to_pylist()
    position = route.column("position_m").to_pylist()
    assert all((p is None) == (k != "corridor") for k, p in zip(kinds, position))
    assert set(route.column("heading").to_pylist()) <= {"N", "E", "S", "W"}
    assert summary.corridors_traversed >= 4 and summary.distance_m > 9.0
    assert summary.duration_s > summary.distance_m / 0.8
    assert len(summary.messages) == 1 + 1 + 8  # /tf_static, /odom, /sonar/0..7


def test_simulate_rejects_bad_options_and_truth(small, tmp_path):
    with pytest.raises(GrowbwError, match="^--sensor: 'radar' is not one of laser, sonar$"):
        simulate_log(*small, tmp_path / "x.mcap", seed=0, sensor="radar")
    with pytest.raises(GrowbwError, match="^--format: 'zip' is not one of mcap, ros2, ros2db3, ros1$"):
        simulate_log(*small, tmp_path / "x.mcap", seed=0, fmt="zip")
    topomap = load_map(EXAMPLES / "hospital" / "map.yaml")
    truth = (EXAMPLES / "hospital" / "truth.csv").read_text().replace("b6,6", "b6,7")
    bad = tmp_path / "truth.csv"
    bad.write_text(truth)
    load_truth(bad, topomap)  # a valid truth file, only its geometry is impossible
    with pytest.raises(TruthError, match=rf"^{bad}: corridor \w+ does not close the loop"):
        simulate_log(EXAMPLES / "hospital" / "map.yaml", bad, tmp_path / "x.mcap", seed=0)
    assert not (tmp_path / "x.mcap").exists()


def test_the_container_follows_the_log_s_name_unless_told():
    assert [format_for(Path(p), None) for p in ("a.mcap", "a.bag", "a")] == ["mcap", "ros1", "ros2"]
    assert format_for(Path("a"), "ros2db3") == "ros2db3"
    with pytest.raises(GrowbwError, match="a ros1 log is not a .mcap file"):
        format_for(Path("run.mcap"), "ros1")
    with pytest.raises(GrowbwError, match="name a .mcap or .bag file or a directory, or give --format"):
        format_for(Path("run.db3"), None)
