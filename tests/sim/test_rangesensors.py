"""Laser and sonar readings against hand-computed geometry, and their noise models."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.sim.rangesensors import (
    LaserConfig,
    SonarRing,
    echo_probability,
    laser_scans,
    sensor_poses,
    sonar_ranges,
)
from pipeline.sim.world import World, build_world
from tests.helpers import tiny_map

N = 400  # readings per pose


def hallway(length_m: int, openings: bool = False, seed: int = 0) -> tuple[World, float]:
    """A straight east-west hallway J0 -> J1 and its width."""
    world = build_world(tiny_map((length_m,), openings=openings), {"c0": length_m}, np.random.default_rng(seed))
    return world, float(world.corridor_width_m[0])


def poses(x_m: float, y_m: float, yaw_rad: float, n: int = N) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.full(n, x_m), np.full(n, y_m), np.full(n, yaw_rad)


def test_sensor_poses_compose_the_mount():
    x, y, yaw = sensor_poses(np.array([1.0]), np.array([2.0]), np.array([math.pi / 2]), 0.2, 0.1, 0.5)
    np.testing.assert_allclose([x[0], y[0], yaw[0]], [0.9, 2.2, math.pi / 2 + 0.5])


def test_laser_ranges_match_the_walls(rng):
    world, width = hallway(20)
    config = LaserConfig()
    scans = laser_scans(world.walls, *poses(14.0, 0.0, 0.0), config, rng)
    assert scans.shape == (N, 181) and scans.dtype == np.float32
    half = width / 2
    end_wall = 20 + half  # J1's junction square ends the hallway
    beam = {-90: 0, -30: 60, 0: 90, 30: 120, 90: 180}
    expected = {-90: half, -30: half / math.sin(math.radians(30)), 0: end_wall - 14.15, 30: 2 * half, 90: half}
    for angle, i in beam.items():
        got = scans[:, i][np.isfinite(scans[:, i])]
        assert abs(np.median(got) - expected[angle]) < 0.005, angle
        assert 0.01 < np.std(got) < 0.02
    dropped = ~np.isfinite(scans)
    assert 0.01 < dropped.mean() < 0.03
    assert 0.3 < np.isnan(scans).sum() / dropped.sum() < 0.7  # NaN and +inf alike


def test_laser_reports_inf_beyond_its_range(rng):
    world, _ = hallway(30)
    config = LaserConfig()
    scans = laser_scans(world.walls, *poses(2.0, 0.0, 0.0, 50), config, rng)
    assert np.isposinf(scans[:, 90]).all()
    finite = scans[np.isfinite(scans)]
    assert finite.min() >= config.range_min_m and finite.max() <= config.range_max_m


def test_laser_turns_with_the_robot(rng):
    world, width = hallway(20)
    scans = laser_scans(world.walls, *poses(6.0, 0.1, math.pi), LaserConfig(), rng)
    left = scans[:, 180][np.isfinite(scans[:, 180])]  # facing west, the left beam looks south
    assert abs(np.median(left) - (width / 2 + 0.1)) < 0.005
    front = scans[:, 90][np.isfinite(scans[:, 90])]
    assert abs(np.median(front) - (6.0 - 0.15 + width / 2)) < 0.005  # the west end behind J0


def test_sonar_ring_mounts():
    ring = SonarRing()
    mounts = ring.mounts
    assert [m.frame_id for m in mounts] == [f"sonar_{i}" for i in range(8)]
    assert ring.topic(3) == "/sonar/3"
    np.testing.assert_allclose([math.hypot(m.x_m, m.y_m) for m in mounts], 0.2)
    np.testing.assert_allclose(np.degrees([m.yaw_rad for m in mounts]), [-90, -50, -30, -10, 10, 30, 50, 90])
    assert ring.ring_period_ns == 320_000_000  # about 3 Hz


def test_echo_probability_falls_at_grazing_angles():
    ring = SonarRing()
    p = echo_probability(np.array([0.0, 30.0, 40.0, 45.0, 80.0]), ring)
    np.testing.assert_allclose(p, [0.97, 0.97, (0.97 + 0.007) / 2, 0.007, 0.007])


def sonar(world: World, x_m: float, y_m: float, yaw_rad: float, index: int, rng: np.random.Generator) -> np.ndarray:
    return sonar_ranges(world.walls, *poses(x_m, y_m, yaw_rad), np.full(N, index), SonarRing(), rng)


def test_side_sonars_read_the_wall_distance(rng):
    world, width = hallway(20)
    for index in (0, 7):
        r = sonar(world, 8.0, 0.0, 0.0, index, rng)
        assert abs(np.median(r) - (width / 2 - 0.2)) < 0.02
        assert 0.005 < np.mean(r < width / 2 - 0.2 - 0.1) < 0.05  # cross-talk: spurious short readings
        assert r.min() >= 0.1 and r.max() <= 5.0


def test_sonars_along_a_corridor_miss_the_grazed_walls(rng):
    world, _ = hallway(30)
    for index in (3, 4):  # +-10 degrees: every ray meets the side walls beyond 40 degrees
        assert np.mean(sonar(world, 2.0, 0.0, 0.0, index, rng) == 5.0) > 0.85


def test_sonar_cones_find_a_wall_ahead_at_its_normal(rng):
    world, width = hallway(10)
    end_wall = 10 + width / 2
    for index in (3, 4):  # the cone (+-12.5 degrees about +-10) contains the wall's normal
        r = sonar(world, 7.0, 0.0, 0.0, index, rng)
        assert abs(np.median(r) - (end_wall - 7.0 - 0.2 * math.cos(math.radians(10)))) < 0.05


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sonar_sees_through_a_door(seed, rng):
    world, width = hallway(10, openings=True, seed=seed)  # J0 has an opening on its north side
    through = sonar(world, 0.0, 0.0, 0.0, 7, rng)  # the left sonar faces north
    wall = sonar(world, 5.0, 0.0, 0.0, 7, rng)
    assert np.median(through) > width / 2 - 0.2 + 0.4
    assert abs(np.median(wall) - (width / 2 - 0.2)) < 0.02
