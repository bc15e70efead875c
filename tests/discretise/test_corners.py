"""The odometer moved to the corners: an arc that cuts a corner measures as the corner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.discretise.corners import corner_odometer
from pipeline.discretise.motion import segment_motion
from pipeline.discretise.records import Odometry
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.params import Action


def _l_drive(radius_m: float, left: bool = True, spacing_m: float = 0.05) -> Odometry:
    """East along y = 0 to a corner at the origin, then north (or south) for 6 m; the corner
    cut by a quarter arc of `radius_m` (0: rotate in place)."""
    sign = 1.0 if left else -1.0
    points, yaws = [], []
    for x in np.arange(-8.0, -radius_m, spacing_m):
        points.append((x, 0.0))
        yaws.append(0.0)
    if radius_m > 0:
        for a in np.linspace(0.0, math.pi / 2, 40)[1:-1]:
            points.append((-radius_m + radius_m * math.sin(a), sign * (radius_m - radius_m * math.cos(a))))
            yaws.append(sign * a)
    else:
        for a in np.linspace(0.0, math.pi / 2, 20)[1:-1]:
            points.append((0.0, 0.0))
            yaws.append(sign * a)
    for y in np.arange(radius_m, 6.0 + 1e-9, spacing_m):
        points.append((0.0, sign * y))
        yaws.append(sign * math.pi / 2)
    xy = np.array(points)
    return Odometry.from_arrays(np.arange(len(xy)) * 50_000_000, xy[:, 0], xy[:, 1], yaws)


@pytest.mark.parametrize(("radius_m", "left"), [(0.0, True), (1.0, True), (1.2, False), (0.6, True)])
def test_a_turn_is_moved_to_the_corner_and_the_drive_after_it_measures_from_there(radius_m, left):
    odometry = _l_drive(radius_m, left)
    motion = segment_motion(odometry, None, DiscretiseSettings())
    turns = np.flatnonzero(motion.step_action != Action.FORWARD)
    assert len(turns) == 1
    corrected, starts = corner_odometer(odometry, motion)
    assert corrected[turns[0]] == pytest.approx(8.0, abs=0.05)  # 8 m east to the corner
    raw = motion.step_odometer_m
    raw_end = raw[turns[0]] + motion.sample_s_m[-1]  # the raw odometer where the drive ends, 6 m north
    assert corrected[-1] - raw[-1] == pytest.approx(14.0 - raw_end, abs=0.1)
    # a place seen from the new segment (an opening's middle at its s) measures from the corner too
    assert starts[1] + motion.sample_s_m[-1] == pytest.approx(14.0, abs=0.1)
    if radius_m > 0:  # the raw trigger is short of the corner on both sides
        assert raw_end < 14.0 - 0.3 * radius_m


def test_without_straight_driving_around_it_a_turn_stays_where_it_was():
    odometry = _l_drive(1.0)
    keep = odometry.x_m > -1.3  # the drive starts in the arc: no line before the turn
    short = Odometry(odometry.t_ns[keep], odometry.x_m[keep], odometry.y_m[keep], odometry.yaw_rad[keep])
    motion = segment_motion(short, None, DiscretiseSettings())
    corrected, _ = corner_odometer(short, motion)
    assert np.array_equal(corrected, motion.step_odometer_m)
