"""Harder buildings and robots, like real ones: each effect measured where it shows.

Heading drift of a worn Pioneer's odometry against the true motion; 1.1 m corridors with
curved walls in the laser's ranges; diagonal bends the robot drives instead of the corner;
open areas and rooms it visits and leaves through the door; range data once a metre; the
true route naming where it was off the map.
"""

from __future__ import annotations

import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.errors import GrowbwError
from pipeline.model.topomap import load_map, parse_map
from pipeline.model.truth import load_truth
from pipeline.sim.features import centre_offset
from pipeline.sim.motion import drive, pose_at
from pipeline.sim.odometry import odometry_samples, sample_times, start_odometry
from pipeline.sim.plans import Drive, Pause, StartPose, draw_start
from pipeline.sim.profiles import PROFILES, robot_profile
from pipeline.sim.rangesensors import LaserConfig, laser_scans
from pipeline.sim.robot import DrivingStyle
from pipeline.sim.simulator import SimulationSettings, prepare, run
from pipeline.sim.variants import BUILDINGS, BuildingVariant, building_variant
from pipeline.sim.world import CORRIDOR, NODE, REGION, build_world, locate
from stages.simulate import simulate_log
from tests.helpers import EXAMPLES, tiny_map


def l_map():
    """A - a (E, 10 m) - B - b (N, 10 m) - C: one corner, at B."""
    return parse_map(
        {
            "name": "ell",
            "nodes": {"A": {}, "B": {}, "C": {}},
            "corridors": {"a": {"from": "A", "to": "B", "heading": "E"}, "b": {"from": "B", "to": "C", "heading": "N"}},
        }
    )


def true_poses(world, settings, seed):
    """Where the robot truly was every 50 ms of one simulated run (no sensors simulated)."""
    sim = prepare(world, np.random.default_rng(seed), settings)
    parts = []
    for traj in drive(sim.plan, sim.start, settings.style, np.random.default_rng(seed + 1)):
        t = sample_times(traj.start_ns, traj.stop_ns, 50_000_000)
        x, y, _, _ = pose_at(traj, t)
        place = locate(world, np.column_stack([x, y]))
        parts.append((t, x, y, place.kind, place.index))
    cat = {k: np.concatenate([p[i] for p in parts]) for i, k in enumerate(("t_ns", "x_m", "y_m", "kind", "index"))}
    return sim, cat


def in_free_space(walls: np.ndarray, xy: np.ndarray) -> bool:
    """Whether a point is inside the walls: a ray east crosses them an odd number of times."""
    x0, y0, x1, y1 = walls.T
    crosses = (y0 > xy[1]) != (y1 > xy[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x0 + (xy[1] - y0) * (x1 - x0) / (y1 - y0)
    return bool(np.sum(crosses & (x_at > xy[0])) % 2 == 1)


# --- odometry of a worn Pioneer ---------------------------------------------------------


@pytest.mark.parametrize("profile, lo_deg, hi_deg", [("worn-pioneer", 2.0, 3.0), ("default", 0.1, 0.4)])
def test_heading_drift_per_metre_is_what_the_profile_says(profile, lo_deg, hi_deg):
    """On a straight 30 m drive, the odometry's heading error grows by the robot's drift per
    metre, within the profile's range."""
    for seed in range(3):
        robot = robot_profile(profile).odometry.draw(np.random.default_rng(seed))
        start = StartPose(np.zeros(2), 0.0, "A")
        plan = [Pause(0.5), Drive(np.array([[0.0, 0.0], [30.0, 0.0]]), np.array([0.6]), 0.8)]
        rng = np.random.default_rng(seed + 10)
        state = start_odometry(0, 0.0)
        s_m, error_rad = [], []
        for traj in drive(plan, start, DrivingStyle(), rng):
            t = sample_times(traj.start_ns, traj.stop_ns, 50_000_000)
            odo, state = odometry_samples(traj, t, state, robot, rng)
            _, _, yaw_true, s = pose_at(traj, t)
            s_m.append(s)
            error_rad.append(np.unwrap(odo.yaw_rad) - yaw_true)
        s_all, err = np.concatenate(s_m), np.unwrap(np.concatenate(error_rad))
        slope = np.polyfit(s_all, err, 1)[0]
        assert math.degrees(abs(slope)) == pytest.approx(math.degrees(abs(robot.errors.yaw_bias_rad_per_m)), abs=0.05)
        assert lo_deg - 0.05 <= math.degrees(abs(slope)) <= hi_deg + 0.05


# --- narrow corridors with curved walls -------------------------------------------------


def test_narrow_curved_corridor_is_seen_in_the_laser_ranges():
    """Along a 1.1 m corridor that bows, the laser's side beams add up to its width at
    every point of the centre line, and the walls' middle is off the straight line by the
    sagitta at mid-corridor and not at its ends."""
    variant = BuildingVariant("bow", "test", params=BUILDINGS["narrow"].params, sagitta_m=(0.3, 0.3))
    world = build_world(tiny_map((12,), openings=False), {"c0": 12}, np.random.default_rng(3), variant=variant)
    sagitta = world.sagitta_m["c0"]
    assert abs(sagitta) == pytest.approx(0.3) and world.corridor_width_m[0] == pytest.approx(1.1)
    t = np.linspace(1.0, 11.0, 21)
    centre = world.centre_line("c0", t)
    slope = np.gradient(centre[:, 1], t)
    yaw = np.arctan2(slope, 1.0)  # facing along the curve
    config = LaserConfig(noise_m=0.0, dropout_probability=0.0)
    ranges = laser_scans(world.walls, centre[:, 0] - 0.15 * np.cos(yaw), centre[:, 1] - 0.15 * np.sin(yaw), yaw, config, np.random.default_rng(0))
    right, left = ranges[:, 0].astype(float), ranges[:, -1].astype(float)
    assert np.allclose(left + right, 1.1, atol=0.03)
    middle_y = centre[:, 1] + (left - right) / 2 * np.cos(yaw)
    assert middle_y[10] == pytest.approx(sagitta, abs=0.03)  # mid-corridor: off by the sagitta
    assert abs(middle_y[0]) < abs(sagitta) / 2  # near the ends: back on the line
    assert np.allclose(middle_y, centre_offset(sagitta, 12, t), atol=0.03)


def test_the_robot_follows_a_curved_corridor():
    """Driving a bowed corridor, the robot stays within it: never more than a wobble away
    from the curved centre line, and off the straight chord by about the sagitta midway."""
    variant = BuildingVariant("bow", "test", params=BUILDINGS["narrow"].params, sagitta_m=(0.35, 0.35))
    world = build_world(tiny_map((14,), openings=False), {"c0": 14}, np.random.default_rng(1), variant=variant)
    style = DrivingStyle(stop_probability=0.0, turn_around_probability=0.0, wobble_m=0.02, wobble_max_m=0.05)
    _, truth = true_poses(world, SimulationSettings(style=style), 4)
    x, y = truth["x_m"], truth["y_m"]
    inside = (x > 2) & (x < 12)
    expected = centre_offset(world.sagitta_m["c0"], 14, x[inside])
    assert np.max(np.abs(y[inside] - expected)) < 0.2
    mid = np.abs(x - 7) < 0.5
    assert np.all(np.sign(y[mid]) == np.sign(world.sagitta_m["c0"])) and np.all(np.abs(y[mid]) > 0.2)


# --- diagonal bends and open areas ------------------------------------------------------


BEND = BuildingVariant("bend", "test", bend_probability=1.0, bend_cut_m=(2.0, 2.0))


def test_a_diagonal_bend_walls_off_the_corner_and_the_robot_cuts_it():
    """At a bend the node's centre is no longer free space: a laser there would be inside a
    wall; the robot drives the diagonal, through the bend's region, and never reaches the
    node's junction rectangle's centre."""
    topomap = l_map()
    world = build_world(topomap, {"a": 10, "b": 10}, np.random.default_rng(0), variant=BEND)
    assert set(world.bends) == {"B"}
    b = world.xy("B")
    # walls cross the line from the corner's centre to the passage's middle: it is cut off
    passage = next(r for r in world.regions if r.kind == "bend")
    middle = passage.polygons[0].mean(axis=0)
    assert locate(world, middle[None]).kind[0] == REGION
    ray = LaserConfig(beams=1, angle_min_rad=0.0, noise_m=0.0, dropout_probability=0.0, mount=LaserConfig().mount.__class__("laser", 0.0, 0.0, 0.0))
    towards = math.atan2(*(middle - b)[::-1])
    seen = laser_scans(world.walls, np.array([b[0]]), np.array([b[1]]), np.array([towards]), ray, np.random.default_rng(0))
    assert seen[0, 0] < float(np.hypot(*(middle - b))) - 0.3
    settings = SimulationSettings(style=DrivingStyle(stop_probability=0.0, turn_around_probability=0.0))
    for seed in range(3):
        sim, truth = true_poses(world, settings, seed)
        if "B" not in sim.route[1:-1]:
            continue
        near = np.hypot(truth["x_m"] - b[0], truth["y_m"] - b[1])
        assert near.min() > 0.6  # it never reached the corner
        assert np.any(truth["kind"] == REGION)


def test_an_open_area_at_a_dead_end_is_seen_and_visited():
    """A dead end with an open area beside it: the laser sees far into it from the node,
    and a robot that wanders into open areas leaves the map there and comes back."""
    variant = BuildingVariant("lobby", "test", open_probability=1.0, open_size_m=(5.0, 5.0))
    world = build_world(tiny_map((8,), openings=False), {"c0": 8}, np.random.default_rng(2), variant=variant)
    areas = [r for r in world.regions if r.kind == "open"]
    assert {r.node for r in areas} == {"J0", "J1"}
    style = DrivingStyle(open_visit_probability=1.0)
    _, truth = true_poses(world, SimulationSettings(style=style), 5)
    regions = set(truth["index"][truth["kind"] == REGION])
    assert regions and all(world.regions[i].kind == "open" for i in regions)


# --- rooms through doors ----------------------------------------------------------------


def test_a_room_visit_leaves_through_the_door_and_comes_back_the_same_way():
    """Each stay in a room is entered from the door's node and left to that node again,
    through the door passage (the robot never crosses a wall)."""
    topomap = tiny_map((6, 6))
    world = build_world(topomap, {"c0": 6, "c1": 6}, np.random.default_rng(1), variant=building_variant("rooms"))
    room = next(r for r in world.regions if r.kind == "room")
    style = DrivingStyle(room_visit_probability=1.0)
    for seed in range(4):
        _, truth = true_poses(world, SimulationSettings(style=style, coverage=2), seed)
        kind, index = truth["kind"], truth["index"]
        inside = kind == REGION
        if not inside.any():
            continue
        edges = np.flatnonzero(np.diff(inside.astype(int)))
        assert len(edges) % 2 == 0 and len(edges) >= 2
        node = world.node_names.index(room.node)
        for enter, leave in zip(edges[::2], edges[1::2]):
            assert kind[enter] == NODE and index[enter] == node  # from the door's node
            assert kind[leave + 1] == NODE and index[leave + 1] == node  # back to it
            assert set(index[enter + 1 : leave + 1]) == {world.regions.index(room)}
        return
    pytest.fail("no seed visited the room")


def test_room_visitor_spends_about_a_third_of_its_time_in_rooms():
    """On the hallway (a door at most nodes) with big rooms, the room visitor is in a room
    for 25-50 % of the odometry samples, over two runs."""
    topomap = load_map(EXAMPLES / "hallway" / "map.yaml")
    truth = load_truth(EXAMPLES / "hallway" / "truth.csv", topomap)
    world = build_world(topomap, truth, np.random.default_rng(0), variant=building_variant("rooms"))
    in_rooms = []
    for seed in (0, 1):
        _, poses = true_poses(world, PROFILES["room-visitor"].settings(), seed)
        in_rooms.append(poses["kind"] == REGION)
    assert 0.25 <= float(np.mean(np.concatenate(in_rooms))) <= 0.5


# --- keyframes --------------------------------------------------------------------------


@pytest.mark.parametrize("sensor", ["laser", "sonar"])
def test_keyframes_record_range_data_once_a_metre(sensor):
    """With keyframes, consecutive scans (or sonar rounds) are at least a metre apart or
    half a radian turned, and not much more than a metre apart while driving straight."""
    world = build_world(tiny_map((10, 10), openings=False), {"c0": 10, "c1": 10}, np.random.default_rng(0))
    settings = PROFILES["keyframes"].settings(SimulationSettings(sensor=sensor))
    sim = prepare(world, np.random.default_rng(2), settings)
    chunks = list(run(sim, np.random.default_rng(3), settings))
    if sensor == "laser":
        t = np.concatenate([c.scan_t_ns for c in chunks])
    else:
        t = np.concatenate([c.sonar_t_ns[c.sonar_index == 0] for c in chunks])
        full = np.concatenate([c.sonar_index for c in chunks])
        assert np.all(np.bincount(full) <= np.bincount(full)[0])  # whole rounds only
    s, yaw = [], []
    for c in chunks:
        ts = t[(t >= c.trajectory.start_ns) & (t < c.trajectory.stop_ns)]
        _, _, y, d = pose_at(c.trajectory, ts)
        s.append(d)
        yaw.append(y)
    s, yaw = np.concatenate(s), np.concatenate(yaw)
    ds, dyaw = np.diff(s), np.abs(np.diff(yaw))
    assert np.all((ds >= 1.0 - 1e-9) | (dyaw >= 0.5 - 1e-9))
    straight = dyaw < 0.1
    assert np.all(ds[straight] < 1.4)
    distance = float(s[-1])
    assert distance / 1.0 * 0.6 <= len(t) <= distance / 1.0 + 40  # about one a metre, turns aside


# --- the true route and the stage -------------------------------------------------------


def test_route_table_names_rooms_off_the_map(tmp_path):
    """The true route beside the log says room and names it where the robot is in one,
    with no place on the map; on the map, no region."""
    map_path = tmp_path / "map.yaml"
    map_path.write_text(
        "name: doors\nnodes:\n  A: {openings: [N]}\n  B: {openings: [S]}\n  C: {}\n"
        "corridors:\n  a: {from: A, to: B, heading: E}\n  b: {from: B, to: C, heading: E}\n"
    )
    truth_path = tmp_path / "truth.csv"
    truth_path.write_text("corridor,length_m\na,6\nb,5\n")
    seen = set()
    for seed in range(6):
        summary = simulate_log(map_path, truth_path, tmp_path / f"run{seed}.mcap", seed, 2, "laser", "mcap", profile="real", building="real")
        route = pq.read_table(summary.route_path).to_pydict()
        for k, p, r in zip(route["kind"], route["place"], route["region"]):
            seen.add(k)
            if k in ("node", "corridor"):
                assert p is not None and r is None
            elif k == "room":
                assert p is None and r in ("A:N", "B:S")
            else:
                assert p is None
        assert summary.messages["/scan"] < summary.distance_m * 2.5  # keyframes, not 10 Hz
        if "room" in seen:
            break
    assert {"node", "corridor", "room"} <= seen


def test_unknown_profile_and_building_are_one_line_errors(tmp_path):
    with pytest.raises(GrowbwError, match="--profile: 'rusty' is not one of default"):
        robot_profile("rusty")
    with pytest.raises(GrowbwError, match="--building: 'castle' is not one of plain"):
        building_variant("castle")


@pytest.mark.parametrize("name", ["koenig96", "hallway", "hospital", "square"])
def test_every_example_building_can_be_drawn_like_a_real_one(name):
    """Each example building draws in every variant for several seeds, and the robot's start
    is always in free space (never in a corner a bend cut off)."""
    topomap = load_map(EXAMPLES / name / "map.yaml")
    truth = load_truth(EXAMPLES / name / "truth.csv", topomap)
    for variant in BUILDINGS.values():
        for seed in range(3):
            world = build_world(topomap, truth, np.random.default_rng(seed), variant=variant)
            for k in range(5):
                start = draw_start(world, np.random.default_rng(100 * seed + k))
                assert locate(world, start.xy[None]).kind[0] in (NODE, CORRIDOR)
                assert in_free_space(world.walls, start.xy)
