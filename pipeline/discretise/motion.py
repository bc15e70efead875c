"""Odometry -> forward and turn steps along a drift-corrected reference heading."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pipeline.discretise import time_kernels
from pipeline.discretise.grid import GridTrack
from pipeline.discretise.records import Motion, Odometry
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.params import Action

__all__ = ['QUARTER', 'segment_motion']


QUARTER = math.pi / 2


def segment_motion(
    odometry: Odometry, grid: GridTrack | None, settings: DiscretiseSettings
) -> Motion:
    """Integrate odometry into forward and turn steps along a drift-corrected reference.

    A forward step for every `step_m` of progress along the reference heading; a turn
    when the heading has left it by more than `turn_rad` (the reference then turns by 90
    degrees, and a new segment starts at s = 0). On the axis the reference snaps to the
    grid's nearest direction where the grid is known, else follows the heading slowly.
    """
    n = len(odometry)
    if n == 0:
        empty = np.zeros(0)
        return _motion([], np.zeros(0, dtype=np.int64), empty, empty, 0)
    ref0 = float(odometry.yaw_rad[0])
    if grid is not None:
        ref0 = _snap(ref0, float(np.interp(odometry.t_ns[0], grid.t_ns, grid.g_rad)))
        grid_at = np.interp(odometry.t_ns, grid.t_ns, grid.g_rad)
        have_grid = odometry.t_ns >= grid.t_ns[0] - 5_000_000_000
    else:
        grid_at, have_grid = np.zeros(n), np.zeros(n, dtype=bool)
    m = settings.motion
    steps, sample_segment, sample_s, sample_ref, n_segments = time_kernels.integrate_motion(
        odometry.x_m, odometry.y_m, odometry.yaw_rad, ref0, grid_at, have_grid, grid is not None,
        m.step_m, m.turn_rad, m.axis_tolerance_rad, m.drift_gain_per_m,
        int(Action.FORWARD), int(Action.TURN_LEFT), int(Action.TURN_RIGHT),
    )
    step_k, action, segment, s_m, off_axis, odometer_m = steps
    return Motion(
        step_t_ns=odometry.t_ns[step_k],
        step_action=action,
        step_segment=segment,
        step_s_m=s_m,
        step_off_axis=off_axis,
        step_odometer_m=odometer_m,
        sample_segment=sample_segment,
        sample_s_m=sample_s,
        sample_ref_rad=sample_ref,
        n_segments=n_segments,
    )


def _snap(ref: float, g: float) -> float:
    """The grid direction (g + k * 90 degrees) nearest the reference heading."""
    return g + QUARTER * round((ref - g) / QUARTER)


def _motion(
    steps: Sequence[tuple[int, int, int, float, bool, float]],
    sample_segment: np.ndarray,
    sample_s: np.ndarray,
    sample_ref: np.ndarray,
    n_segments: int,
    odometry: Odometry | None = None,
) -> Motion:
    k = np.array([st[0] for st in steps], dtype=np.int64)
    t = odometry.t_ns[k] if odometry is not None and len(k) else np.zeros(0, dtype=np.int64)
    return Motion(
        step_t_ns=t,
        step_action=np.array([st[1] for st in steps], dtype=np.int8),
        step_segment=np.array([st[2] for st in steps], dtype=np.int64),
        step_s_m=np.array([st[3] for st in steps], dtype=float),
        step_off_axis=np.array([st[4] for st in steps], dtype=bool),
        step_odometer_m=np.array([st[5] for st in steps], dtype=float),
        sample_segment=sample_segment,
        sample_s_m=sample_s,
        sample_ref_rad=sample_ref,
        n_segments=n_segments,
    )
