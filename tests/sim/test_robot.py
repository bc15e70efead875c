"""The simulated robot: route following, driving behaviours, exact motion, odometry errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.sim.motion import Trajectory, drive, pose_at
from pipeline.sim.odometry import odometry_samples, sample_times, start_odometry
from pipeline.sim.plans import (
    Drive,
    Pause,
    Rotate,
    StartPose,
    draw_start,
    plan_route,
    route_corridors,
)
from pipeline.sim.robot import DrivingStyle, OdometryErrors, RobotModel, draw_robot
from pipeline.sim.routes import coverage_walk
from pipeline.sim.world import CORRIDOR, build_world, locate
from tests.helpers import tiny_map


def concat(chunks: list[Trajectory]) -> Trajectory:
    """One trajectory from consecutive chunks."""
    cat = {k: np.concatenate([getattr(c, k) for c in chunks]) for k in ("t_ns", "x_m", "y_m", "yaw_rad", "s_m", "v_mps", "w_radps")}
    return Trajectory(dt_ns=chunks[0].dt_ns, **cat)


def odometry_of(chunks: list[Trajectory], robot: RobotModel, rng: np.random.Generator, yaw0: float):
    """Odometry at 20 Hz over a run, and the true trajectory."""
    state = start_odometry(0, yaw0)
    parts = []
    for traj in chunks:
        samples, state = odometry_samples(traj, sample_times(traj.start_ns, traj.stop_ns, 50_000_000), state, robot, rng)
        parts.append(samples)
    cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in ("t_ns", "x_m", "y_m", "yaw_rad", "vx_mps", "wz_radps")}
    return cat, concat(chunks)


def wall_distance(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance from each point (N, 2) to the nearest wall segment, shape (N,)."""
    a, ab = walls[:, :2], walls[:, 2:] - walls[:, :2]
    t = np.clip(((points[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1), 0, 1)
    return np.linalg.norm(points[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(axis=1)


def drive_example(topomap, truth, seed: int, style: DrivingStyle = DrivingStyle(), coverage: int = 1):
    world_rng, start_rng, route_rng, plan_rng, drive_rng = np.random.default_rng(seed).spawn(5)
    world = build_world(topomap, truth, world_rng)
    start = draw_start(world, start_rng)
    route = coverage_walk(topomap, start.first_node, route_rng, times=coverage, lengths=truth)
    plan = plan_route(world, start, route, style, plan_rng)
    return world, start, route, plan, concat(list(drive(plan, start, style, drive_rng)))


def test_route_covers_every_corridor_end_to_end(koenig96, koenig96_truth):
    world, _, route, _, traj = drive_example(koenig96, koenig96_truth, seed=11)
    assert all(n >= 1 for n in route_corridors(world, route).values())
    place = locate(world, np.column_stack([traj.x_m, traj.y_m]))
    for ci, name in enumerate(world.corridor_names):
        inside = (place.kind == CORRIDOR) & (place.index == ci)
        assert place.position_m[inside].min() < 1.2 and place.position_m[inside].max() > koenig96_truth[name] - 1.2, name


def test_robot_keeps_to_free_space_away_from_walls(koenig96, koenig96_truth):
    world, _, _, _, traj = drive_example(koenig96, koenig96_truth, seed=12)
    points = np.column_stack([traj.x_m, traj.y_m])[::10]
    assert (locate(world, points).kind >= 0).all()
    assert wall_distance(points, world.walls).min() > RobotModel().radius_m + 0.1


def test_it_turns_sharp_and_wide_stops_turns_around_and_varies_speed(koenig96, koenig96_truth):
    style = DrivingStyle(stop_probability=0.25, turn_around_probability=0.25)
    world, _, route, plan, traj = drive_example(koenig96, koenig96_truth, seed=13, style=style)
    stops = [p for p in plan if isinstance(p, Pause) and p.duration_s != style.settle_s]
    assert stops and all(1.0 <= p.duration_s <= 6.0 for p in stops)
    speeds = np.concatenate([p.speeds_mps for p in plan if isinstance(p, Drive)])
    assert 0.3 <= speeds.min() < 0.45 and 0.65 < speeds.max() <= 0.8
    assert traj.v_mps.max() <= 0.8 + 1e-9
    moving_turn = (traj.v_mps > 0.15) & (np.abs(traj.w_radps) > 0.25)  # arcs of wide turns
    in_place = (traj.v_mps == 0) & (np.abs(traj.w_radps) > 0.3)  # sharp turns, turn-arounds
    assert moving_turn.sum() > 50 and in_place.sum() > 50
    # turn-arounds: rotating in place by about pi in the middle of a corridor
    place = locate(world, np.column_stack([traj.x_m, traj.y_m]))
    rotations = [p for p in plan if isinstance(p, Rotate)]
    assert len(rotations) >= 2
    spins = _spins(traj)
    mid_corridor = [(a, b) for a, b in spins if place.kind[a] == CORRIDOR and abs(traj.yaw_rad[b] - traj.yaw_rad[a]) > 2.8]
    assert mid_corridor
    assert all(n >= 1 for n in route_corridors(world, route).values())


def _spins(traj: Trajectory) -> list[tuple[int, int]]:
    """(first, last) step of every in-place rotation."""
    rotating = (traj.v_mps == 0) & (np.abs(traj.w_radps) > 1e-3)
    edges = np.flatnonzero(np.diff(rotating.astype(int)))
    starts = edges[::2] + 1 if not rotating[0] else np.r_[0, edges[1::2] + 1]
    ends = edges[1::2] if not rotating[0] else edges[::2]
    return list(zip(starts, ends))


def test_pose_at_is_exact_between_control_steps():
    traj = Trajectory(
        t_ns=np.array([0, 100_000_000]),
        dt_ns=100_000_000,
        x_m=np.array([1.0, 0.0]),
        y_m=np.array([2.0, 0.0]),
        yaw_rad=np.array([0.3, 0.0]),
        s_m=np.array([0.0, 0.0]),
        v_mps=np.array([0.5, 0.0]),
        w_radps=np.array([0.8, 0.0]),
    )
    tau = np.linspace(0, 0.1, 100_001)
    dt = np.diff(tau)
    yaw = 0.3 + 0.8 * tau[:-1] + 0.4 * dt  # midpoint rule, fine steps
    x = 1.0 + np.sum(0.5 * dt * np.cos(yaw))
    y = 2.0 + np.sum(0.5 * dt * np.sin(yaw))
    px, py, pyaw, ps = pose_at(traj, np.array([100_000_000 - 1]))
    np.testing.assert_allclose([px[0], py[0], pyaw[0], ps[0]], [x, y, 0.38, 0.05], atol=1e-8)


def test_sample_times_lie_on_their_grid():
    t = sample_times(1_000, 200_000_000, 50_000_000, origin_ns=7)
    np.testing.assert_array_equal(t, [50_000_007, 100_000_007, 150_000_007])
    assert t.dtype == np.int64


def straight_run(errors: OdometryErrors, length_m: int, seed: int, turns: int = 0):
    """Drive a straight hallway end to end (then spin `turns` quarter turns) with odometry."""
    topomap = tiny_map((length_m,), openings=False)
    world = build_world(topomap, {"c0": length_m}, np.random.default_rng(seed))
    start = StartPose(world.xy("J0"), 0.0, "J0")
    style = DrivingStyle()
    plan = [
        Pause(1.0),
        Drive(np.array([world.xy("J0"), world.xy("J1")]), np.array([0.6]), 0.8),
        *[Rotate(math.pi / 2 * (k + 1)) for k in range(turns)],
        Pause(1.0),
    ]
    chunks = list(drive(plan, start, style, np.random.default_rng(seed)))
    return odometry_of(chunks, RobotModel(errors=errors), np.random.default_rng(seed + 1), 0.0)


def test_perfect_odometry_follows_the_true_path():
    odo, traj = straight_run(OdometryErrors(), 12, seed=1, turns=2)
    x, y, yaw, _ = pose_at(traj, odo["t_ns"])  # start pose (0, 0, 0): odom frame = building frame
    # only the midpoint integration of 20 Hz increments separates them
    np.testing.assert_allclose(odo["x_m"], x, atol=1e-3)
    np.testing.assert_allclose(odo["y_m"], y, atol=1e-3)
    np.testing.assert_allclose(np.unwrap(odo["yaw_rad"]), yaw, atol=1e-6)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_odometry_drifts_with_the_configured_scale_and_heading_errors(sign):
    bias = sign * math.radians(0.3)
    odo, traj = straight_run(OdometryErrors(scale=sign * 0.02, yaw_bias_rad_per_m=bias), 20, seed=2)
    x, y, yaw, s = pose_at(traj, odo["t_ns"])
    travelled = np.hypot(np.diff(odo["x_m"]), np.diff(odo["y_m"])).sum()
    true_travelled = s[-1] - s[0]
    assert true_travelled > 18.0
    np.testing.assert_allclose(travelled / true_travelled, 1 + sign * 0.02, atol=2e-4)
    drift = np.unwrap(odo["yaw_rad"])[-1] - (yaw[-1] - yaw[0])
    np.testing.assert_allclose(drift, bias * true_travelled, atol=1e-4)
    # against the true path: the end point is off by the heading drift over the run
    error = math.hypot(odo["x_m"][-1] - x[-1], odo["y_m"][-1] - y[-1])
    assert error > 0.5 * abs(bias) * true_travelled**2 / 2


def test_rotations_are_scaled_by_the_turn_error():
    odo, traj = straight_run(OdometryErrors(turn_scale=0.02), 6, seed=3, turns=4)
    _, _, yaw, _ = pose_at(traj, odo["t_ns"])
    np.testing.assert_allclose(np.unwrap(odo["yaw_rad"])[-1], 1.02 * (yaw[-1] - yaw[0]), atol=1e-4)


def test_jitter_is_random_and_grows_with_distance():
    odo, traj = straight_run(OdometryErrors(wheel_noise_m=0.005), 20, seed=4)
    x, y, _, _ = pose_at(traj, odo["t_ns"])
    err = np.hypot(odo["x_m"] - x, odo["y_m"] - y)
    assert 0 < err[len(err) // 4] < err[-1] < 1.0


def test_robots_draw_errors_in_range_with_either_sign():
    errors = [draw_robot(np.random.default_rng(s)).errors for s in range(40)]
    scales = np.array([e.scale for e in errors])
    biases = np.degrees([e.yaw_bias_rad_per_m for e in errors])
    assert ((np.abs(scales) >= 0.01) & (np.abs(scales) <= 0.03)).all() and (scales > 0).any() and (scales < 0).any()
    assert ((np.abs(biases) >= 0.1) & (np.abs(biases) <= 0.4)).all() and (biases > 0).any() and (biases < 0).any()


def test_driving_is_reproducible_for_a_seed(koenig96, koenig96_truth):
    *_, a = drive_example(koenig96, koenig96_truth, seed=21)
    *_, b = drive_example(koenig96, koenig96_truth, seed=21)
    *_, c = drive_example(koenig96, koenig96_truth, seed=22)
    np.testing.assert_array_equal(a.x_m, b.x_m)
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    assert len(a) != len(c) or not np.array_equal(a.x_m, c.x_m)
