"""Odometry -> forward and turn steps along a drift-corrected reference heading."""

from __future__ import annotations

import math

import numpy as np

from pipeline.discretise.grid import GridTrack
from pipeline.discretise.records import Motion, Odometry
from pipeline.discretise.settings import DiscretiseSettings
from pipeline.model.params import Action

__all__ = ['QUARTER', 'segment_motion']


QUARTER = math.pi / 2


def segment_motion(
    odometry: Odometry, grid: GridTrack | None, settings: DiscretiseSettings
) -> Motion:
    """Integrate odometry into forward and turn steps along a drift-corrected reference."""
    n = len(odometry)
    sample_segment = np.zeros(n, dtype=np.int64)
    sample_s = np.zeros(n)
    sample_ref = np.zeros(n)
    steps: list[tuple[int, int, int, float, bool]] = []
    if n == 0:
        return _motion(steps, sample_segment, sample_s, sample_ref, 0)
    yaw = odometry.yaw_rad
    ref = yaw[0]
    if grid is not None:
        g0 = np.interp(odometry.t_ns[0], grid.t_ns, grid.g_rad)
        ref = _snap(ref, g0)
    grid_at = (
        np.interp(odometry.t_ns, grid.t_ns, grid.g_rad) if grid is not None else None
    )
    have_grid = (
        (odometry.t_ns >= grid.t_ns[0] - 5_000_000_000) if grid is not None else np.zeros(n, bool)
    )
    segment, s, acc = 0, 0.0, 0.0
    off_axis_m = 0.0
    for k in range(n):
        if k > 0:
            dx = odometry.x_m[k] - odometry.x_m[k - 1]
            dy = odometry.y_m[k] - odometry.y_m[k - 1]
            ds = dx * math.cos(ref) + dy * math.sin(ref)
            s += ds
            acc += ds
            dist = math.hypot(dx, dy)
            dev = yaw[k] - ref
            if abs(dev) > settings.motion.axis_tolerance_rad:
                off_axis_m += dist
            while acc >= settings.motion.step_m:
                acc -= settings.motion.step_m
                steps.append((k, Action.FORWARD, segment, s - acc, off_axis_m > 0.5 * settings.motion.step_m))
                off_axis_m = 0.0
            while abs(dev) > settings.motion.turn_rad:
                if acc >= 0.5 * settings.motion.step_m:
                    steps.append((k, Action.FORWARD, segment, s - acc + settings.motion.step_m, False))
                turn = Action.TURN_LEFT if dev > 0 else Action.TURN_RIGHT
                ref += QUARTER if dev > 0 else -QUARTER
                segment += 1
                s, acc = 0.0, 0.0
                steps.append((k, turn, segment, 0.0, False))
                dev = yaw[k] - ref
            if abs(dev) < settings.motion.axis_tolerance_rad:
                if grid_at is not None and have_grid[k]:
                    ref = _snap(ref, grid_at[k])
                elif dist > 0:
                    ref += settings.motion.drift_gain_per_m * dist * dev
        sample_segment[k] = segment
        sample_s[k] = s
        sample_ref[k] = ref
    if acc >= 0.5 * settings.motion.step_m:  # the log ends mid-metre: round as at a turn
        steps.append((n - 1, Action.FORWARD, segment, s - acc + settings.motion.step_m, False))
    return _motion(steps, sample_segment, sample_s, sample_ref, segment + 1, odometry)


def _snap(ref: float, g: float) -> float:
    """The grid direction (g + k * 90 degrees) nearest the reference heading."""
    return g + QUARTER * round((ref - g) / QUARTER)


def _motion(steps, sample_segment, sample_s, sample_ref, n_segments, odometry=None) -> Motion:
    k = np.array([st[0] for st in steps], dtype=np.int64)
    t = odometry.t_ns[k] if odometry is not None and len(k) else np.zeros(0, dtype=np.int64)
    return Motion(
        step_t_ns=t,
        step_action=np.array([st[1] for st in steps], dtype=np.int8),
        step_segment=np.array([st[2] for st in steps], dtype=np.int64),
        step_s_m=np.array([st[3] for st in steps], dtype=float),
        step_off_axis=np.array([st[4] for st in steps], dtype=bool),
        sample_segment=sample_segment,
        sample_s_m=sample_s,
        sample_ref_rad=sample_ref,
        n_segments=n_segments,
    )
