"""The sensor interpretation module on hand-built motion and a hand-built corridor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.discretise import grid
from pipeline.discretise import (
    DiscretiseSettings,
    Odometry,
    RayBatch,
    ahead_ranges,
    discretise,
    odometry_scale,
    reference,
    sonar_rounds,
)
from pipeline.model.params import Action, Report
from pipeline.model.traces import NO_READING

F, L, R = Action.FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT


def drive(legs, rate_hz=20.0, speed=0.5, turn_rate=math.radians(45)):
    """Odometry for a list of legs: ('go', metres), ('turn', degrees), ('arc', degrees, radius)."""
    x = y = yaw = 0.0
    t = 0.0
    out = [(t, x, y, yaw)]
    dt = 1.0 / rate_hz
    for leg in legs:
        if leg[0] == "go":
            n = int(round(abs(leg[1]) / (speed * dt)))
            for _ in range(n):
                x += math.copysign(speed * dt, leg[1]) * math.cos(yaw)
                y += math.copysign(speed * dt, leg[1]) * math.sin(yaw)
                t += dt
                out.append((t, x, y, yaw))
        elif leg[0] == "turn":
            n = int(round(abs(math.radians(leg[1])) / (turn_rate * dt)))
            for _ in range(n):
                yaw += math.copysign(turn_rate * dt, leg[1])
                t += dt
                out.append((t, x, y, yaw))
        elif leg[0] == "arc":
            angle, radius = math.radians(leg[1]), leg[2]
            n = int(round(abs(angle) * radius / (speed * dt)))
            for _ in range(n):
                yaw += angle / n
                x += speed * dt * math.cos(yaw)
                y += speed * dt * math.sin(yaw)
                t += dt
                out.append((t, x, y, yaw))
        elif leg[0] == "wait":
            for _ in range(int(leg[1] * rate_hz)):
                t += dt
                out.append((t, x, y, yaw))
    a = np.array(out)
    return Odometry.from_arrays((a[:, 0] * 1e9).astype(np.int64), a[:, 1], a[:, 2], a[:, 3])


def no_rays() -> list[RayBatch]:
    return []


def actions_of(odometry, rays=None):
    return list(discretise(odometry, rays if rays is not None else no_rays()).actions)


def test_a_forward_report_per_metre():
    assert actions_of(drive([("go", 5.2)])) == [F] * 5


def test_progress_is_rounded_at_a_turn():
    assert actions_of(drive([("go", 4.6), ("turn", 90)])) == [F] * 5 + [L]
    assert actions_of(drive([("go", 4.4), ("turn", -90)])) == [F] * 4 + [R]


def test_wobble_and_wide_turns_give_exactly_one_report():
    wobbly = drive([("go", 2), ("turn", 40), ("go", 0.5), ("turn", -70), ("go", 0.5), ("turn", 30), ("go", 2)])
    assert L not in actions_of(wobbly) and R not in actions_of(wobbly)
    arc = actions_of(drive([("go", 3), ("arc", 90, 1.5), ("go", 3)]))
    assert arc.count(L) == 1 and R not in arc


def test_a_turn_around_is_two_turns():
    a = actions_of(drive([("go", 3), ("turn", 180), ("go", 3)]))
    assert a == [F] * 3 + [L, L] + [F] * 3


def test_heading_drift_is_followed_without_the_grid():
    # 1 degree of heading drift per metre over 80 m never adds up to a turn
    legs = [step for _ in range(80) for step in (("go", 1.0), ("turn", 1.0))]
    assert actions_of(drive(legs, turn_rate=math.radians(20))).count(L) == 0


# -- features: a corridor along +x, walls at y = +-1 --------------------------------------

WALLS = [
    ((-1, 1), (4, 1)), ((6, 1), (12, 1)),           # left wall, a side corridor at x in [4, 6]
    ((4, 1), (4, 6)), ((6, 1), (6, 6)),             # the side corridor's walls
    ((-1, -1), (8.5, -1)), ((9.5, -1), (12, -1)),   # right wall, a door at x in [8.5, 9.5]
    ((8.5, -1), (8.5, -4)), ((9.5, -1), (9.5, -4)), ((8.5, -4), (9.5, -4)),  # the room behind
    ((12, -1), (12, 1)),                            # the end wall
    ((-1, -1), (-1, 1)),
]


def cast(px, py, angles, walls, max_range=8.0, specular_deg=90.0):
    """Distance from (px, py) along each angle to the nearest wall (NaN: none in range);
    a wall met further than `specular_deg` from its normal reflects a sonar's ping away."""
    d = np.full(len(angles), np.inf)
    dx, dy = np.cos(angles), np.sin(angles)
    for (ax, ay), (bx, by) in walls:
        ex, ey = bx - ax, by - ay
        den = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((ax - px) * ey - (ay - py) * ex) / den
            u = ((ax - px) * dy - (ay - py) * dx) / den
        hit = (np.abs(den) > 1e-12) & (t > 1e-9) & (u >= 0) & (u <= 1)
        echo = np.abs(den) / math.hypot(ex, ey) >= math.cos(math.radians(specular_deg)) - 1e-12
        d = np.where(hit & (t < d), np.where(echo, t, np.inf), d)
    return np.where(d <= max_range, d, np.nan)


def laser(odometry, every=2, beams=181, walls=WALLS):
    angles = np.linspace(-math.pi / 2, math.pi / 2, beams)
    t, ang, rng, scan = [], [], [], []
    for k in range(0, len(odometry), every):
        x, y, yaw = odometry.x_m[k], odometry.y_m[k], odometry.yaw_rad[k]
        r = cast(x, y, yaw + angles, walls)
        t.append(np.full(beams, odometry.t_ns[k]))
        ang.append(angles)
        rng.append(r)
        scan.append(np.full(beams, k))
    n = sum(len(a) for a in ang)
    return [RayBatch(np.concatenate(t), np.zeros(n), np.zeros(n), np.concatenate(ang), np.concatenate(rng), np.full(n, 8.0), np.concatenate(scan))]


def test_openings_walls_and_the_end_of_the_corridor():
    odometry = drive([("go", 11.0), ("wait", 1.0), ("turn", 90), ("wait", 1.0)])
    out = discretise(odometry, laser(odometry))
    assert list(out.actions) == [F] * 11 + [L]
    left, right, front = out.reports[:, 1], out.reports[:, 2], out.reports[:, 0]
    assert left[4] == Report.MEDIUM  # step 5 ends at x = 5, the side corridor's middle
    assert right[8] in (Report.SMALL,)  # step 9 ends at x = 9, the door's middle
    opened = {i for i in range(11) if left[i] in (Report.SMALL, Report.MEDIUM, Report.LARGE)}
    assert opened == {4}
    assert {i for i in range(11) if right[i] >= Report.SMALL} == {8}
    assert (left[[1, 2, 7, 8]] == Report.WALL).all() and (right[[1, 2, 5, 6]] == Report.WALL).all()
    assert front[10] == Report.WALL and (front[:8] == Report.NOTHING).all()
    assert out.usable.all()


def test_without_scans_there_is_no_reading():
    odometry = drive([("go", 4.0)])
    out = discretise(odometry, [])
    assert (out.reports == NO_READING).all()


def test_a_sparse_laser_still_sees_the_side_corridor():
    odometry = drive([("go", 11.0)])
    out = discretise(odometry, laser(odometry, every=40))  # one scan per metre, like ACES
    assert out.reports[4, 1] == Report.MEDIUM


def test_a_stretch_in_an_open_area_is_not_usable():
    """A corridor that opens into a hall 12 m wide: the steps in the hall are left out."""
    hall = [
        ((-1, 1), (6, 1)), ((-1, -1), (6, -1)), ((-1, -1), (-1, 1)),  # corridor x in [-1, 6]
        ((6, 1), (6, 6)), ((6, -1), (6, -6)), ((6, 6), (20, 6)), ((6, -6), (20, -6)), ((20, -6), (20, 6)),
    ]
    odometry = drive([("go", 16.0)])
    out = discretise(odometry, laser(odometry, walls=hall))
    assert out.usable[:5].all()  # the corridor
    assert not out.usable[9:14].any()  # deep in the hall


def test_a_one_shot_iterator_of_rays_is_refused():
    odometry = drive([("go", 4.0)])
    with pytest.raises(TypeError, match="read only once"):
        discretise(odometry, iter(laser(odometry)))


# -- a Pioneer-like sonar ring: 8 cones of 25 degrees, fired one after another ------------

RING_DEG = (-90, -50, -30, -10, 10, 30, 50, 90)


def sonar(odometry, walls=WALLS, period_s=0.04):
    """The ring's readings: each transducer in turn, the nearest echo in its cone."""
    cone = np.radians(np.linspace(-12.5, 12.5, 7))
    t_end = odometry.t_ns[-1]
    times = np.arange(odometry.t_ns[0], t_end, int(period_s * 1e9))
    k = np.searchsorted(odometry.t_ns, times)
    mount = np.radians(np.array(RING_DEG, dtype=float))[np.arange(len(times)) % len(RING_DEG)]
    ranges = np.array([
        np.nanmin(np.append(cast(odometry.x_m[i], odometry.y_m[i], odometry.yaw_rad[i] + a + cone, walls, 5.0, 40.0), np.inf))
        for i, a in zip(k, mount)
    ])
    ranges = np.where(np.isfinite(ranges), ranges, np.nan)
    sensor = np.arange(len(times)) % len(RING_DEG)
    n = len(times)
    return [RayBatch(times, np.zeros(n), np.zeros(n), mount, ranges, np.full(n, 5.0), sonar_rounds(sensor), laser=False)]


@settings(deadline=None)  # the first call compiles the kernel
@given(st.lists(st.integers(0, 7), max_size=60))
def test_a_round_of_the_ring_ends_where_a_sonar_fires_again(sensor: list[int]) -> None:
    rounds = sonar_rounds(np.array(sensor, dtype=np.int64))
    assert (rounds == reference.sonar_rounds(np.array(sensor, dtype=np.int64))).all()
    assert (np.diff(rounds) >= 0).all() and (np.diff(rounds) <= 1).all()
    for r in np.unique(rounds):
        fired = np.array(sensor)[rounds == r]
        assert len(set(fired.tolist())) == len(fired)  # no transducer twice in a round
        if r + 1 in rounds:  # a round ends only because its next reading repeats one
            assert np.array(sensor)[rounds == r + 1][0] in fired


def test_the_range_ahead_calibrates_the_odometry_scale():
    """Odometry reading 3 % long: the shrinking range to the end wall says so, with a
    laser and with the sonar ring."""
    truth = drive([("go", 11.0), ("turn", 180), ("go", 11.0), ("turn", 180), ("go", 11.0)], speed=0.25)
    long = truth.scaled(1.03)
    want = 1 / 1.03
    for rays in (laser(truth), sonar(truth)):
        assert abs(odometry_scale(long, ahead_of(rays), DiscretiseSettings()) - want) < 0.003
    assert discretise(long, sonar(truth)).odometry_scale == pytest.approx(want, abs=0.003)
    assert list(discretise(long, sonar(truth)).actions[:11]) == [F] * 11  # not 11.33 m


def ahead_of(rays: list[RayBatch]):
    parts = [ahead_ranges(b, DiscretiseSettings()) for b in rays]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


DOOR_AHEAD = [w for w in WALLS if w != ((12, -1), (12, 1))] + [
    ((12, -1), (12, -0.5)), ((12, 0.5), (12, 1)),  # the end wall, a door in its middle
    ((12, -0.5), (14, -0.5)), ((12, 0.5), (14, 0.5)), ((14, -0.5), (14, 0.5)),  # the room
]


def test_the_sonar_ring_sees_walls_beside_it_and_a_door_ahead():
    odometry = drive([("go", 11.0), ("wait", 1.0), ("turn", 180), ("wait", 1.0)], speed=0.5)
    out = discretise(odometry, sonar(odometry, DOOR_AHEAD))
    assert list(out.actions) == [F] * 11 + [L, L]
    front, left, right = out.reports[:11, 0], out.reports[:11, 1], out.reports[:11, 2]
    assert front[10] in (Report.SMALL, Report.MEDIUM)  # the door ahead
    assert not np.isin(front[:9], [Report.SMALL, Report.MEDIUM, Report.LARGE]).any()
    assert (left[[1, 2, 7, 8]] == Report.WALL).all() and (right[[1, 2, 5, 6]] == Report.WALL).all()
    assert left[4] >= Report.SMALL and left[4] != NO_READING  # the side corridor


# -- a worn robot's heading drift, without a laser ----------------------------------------

LONG_CORRIDOR = [((-1, 1), (41, 1)), ((-1, -1), (41, -1)), ((41, -1), (41, 1)), ((-1, -1), (-1, 1))]


def drifting(truth: Odometry, drift_rad_per_m: float) -> Odometry:
    """The odometry of a robot whose heading drifts by `drift_rad_per_m` per metre driven
    along the true motion `truth` (distances right, heading wrong)."""
    step = np.hypot(np.diff(truth.x_m), np.diff(truth.y_m))
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    yaw = truth.yaw_rad + drift_rad_per_m * travelled
    mid = 0.5 * (yaw[1:] + yaw[:-1])
    x = np.concatenate([[0.0], np.cumsum(step * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(step * np.sin(mid))])
    return Odometry.from_arrays(truth.t_ns, x, y, yaw)


def test_a_sonar_ring_follows_the_walls_where_the_heading_drifts_3_degrees_a_metre():
    """40 m down a straight corridor, the odometry's heading turning 3 degrees a metre
    (120 degrees in all): the side sonars' echoes line up along the walls, so the grid is
    tracked within a few degrees, every step is a forward step on the axis, and the log is
    usable. The odometry's headings alone (averaged over 30 m of driving) lose the grid."""
    truth = drive([("go", 40.0)], speed=0.5)
    worn = drifting(truth, math.radians(3.0))
    rays = sonar(truth, LONG_CORRIDOR)
    settings = DiscretiseSettings()
    obs = grid.sonar_wall_observations(worn, rays, settings)
    assert len(obs[0]) > 100
    track = grid.unwrapped(grid.grid_track(worn, obs, settings))
    assert track is not None
    # the corridor runs along x: the grid, in the odometry's frame, is its heading's error
    error = np.interp(worn.t_ns, track.t_ns, track.g_rad) - (worn.yaw_rad - truth.yaw_rad)
    folded = np.degrees(np.angle(np.exp(4j * error)) / 4)
    late = worn.t_ns >= track.t_ns[0] + 2_000_000_000
    assert np.percentile(np.abs(folded[late]), 95) < 3.0
    out = discretise(worn, rays)
    assert list(out.actions) == [F] * 40
    assert out.usable.all()
    by_heading = grid.odometry_grid(worn, settings)
    lost = np.interp(worn.t_ns, by_heading.t_ns, by_heading.g_rad) - (worn.yaw_rad - truth.yaw_rad)
    assert np.percentile(np.abs(np.degrees(np.angle(np.exp(4j * lost)) / 4)), 95) > 10.0


def test_a_corridor_with_a_door_a_side_corridor_and_a_turn_gives_its_walls_direction():
    """Along the corridor with a door on one side and a corridor on the other, ending in
    a turn on the spot: the side sonars' pairs of echoes say the walls run along x, within
    2 degrees for 95 % of them (the gaps' jumps in range and the turn give none, or ones
    square to the walls, the same direction modulo 90 degrees)."""
    odometry = drive([("go", 11.0), ("turn", 90), ("go", 0.5)], speed=0.5)
    obs = grid.sonar_wall_observations(odometry, sonar(odometry), DiscretiseSettings())
    yaw = np.interp(obs[0], odometry.t_ns, odometry.yaw_rad)
    wall = np.degrees(np.angle(np.exp(4j * (yaw + obs[1]))) / 4)
    assert len(wall) > 50 and np.percentile(np.abs(wall), 95) < 2.0  # the walls run along x
