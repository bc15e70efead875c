"""Compiled loops over time: odometry integrated into steps, the grid's orientation
low-passed over scans, a sonar ring's readings grouped into rounds (see `kernels` for the
loops over beams). Each is the loop of a numpy or Python function of `reference`."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["grid_low_pass", "integrate_motion", "open_area_steps", "ring_rounds", "side_wall_codes"]


@njit(cache=True, nogil=True, error_model="numpy")
def grid_low_pass(rotor: np.ndarray, weight: np.ndarray, gain: float) -> np.ndarray:
    """Circular low-pass of the grid's 90-degree-periodic orientation: `rotor` is
    exp(4i g) per observation, `weight` its resultant; returns the filtered rotors."""
    out = np.empty(len(rotor), dtype=np.complex128)
    if len(rotor) == 0:
        return out
    z = rotor[0]
    for k in range(len(rotor)):
        z = (1 - gain * weight[k]) * z + gain * weight[k] * rotor[k]
        out[k] = z
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def integrate_motion(
    x_m: np.ndarray,
    y_m: np.ndarray,
    yaw_rad: np.ndarray,
    ref0_rad: float,
    grid_at_rad: np.ndarray,
    have_grid: np.ndarray,
    use_grid: bool,
    step_m: float,
    turn_rad: float,
    axis_tolerance_rad: float,
    drift_gain_per_m: float,
    forward: int,
    turn_left: int,
    turn_right: int,
) -> tuple:
    """Odometry -> steps along a reference heading (see `motion.segment_motion`).

    Returns per step (sample index, action, segment, s, off-axis flag, odometer) and per
    sample (segment, s, reference heading), and the number of segments. The odometer is
    the progress along the reference summed over the whole log (s never resets in it).
    """
    n = len(x_m)
    quarter = 0.5 * math.pi
    sample_segment = np.zeros(n, dtype=np.int64)
    sample_s = np.zeros(n)
    sample_ref = np.zeros(n)
    steps = [(0, 0, 0, 0.0, False, 0.0)]  # (sample, action, segment, s, off axis, odometer); typed by this
    steps.pop()
    ref = ref0_rad
    segment, s, acc, travel = 0, 0.0, 0.0, 0.0
    off_axis_m = 0.0
    for k in range(n):
        if k > 0:
            dx = x_m[k] - x_m[k - 1]
            dy = y_m[k] - y_m[k - 1]
            ds = dx * math.cos(ref) + dy * math.sin(ref)
            s += ds
            acc += ds
            travel += ds
            dist = math.hypot(dx, dy)
            dev = yaw_rad[k] - ref
            if abs(dev) > axis_tolerance_rad:
                off_axis_m += dist
            while acc >= step_m:
                acc -= step_m
                steps.append((k, forward, segment, s - acc, off_axis_m > 0.5 * step_m, travel - acc))
                off_axis_m = 0.0
            while abs(dev) > turn_rad:
                if acc >= 0.5 * step_m:
                    steps.append((k, forward, segment, s - acc + step_m, False, travel))
                turn = turn_left if dev > 0 else turn_right
                ref += quarter if dev > 0 else -quarter
                segment += 1
                s, acc = 0.0, 0.0
                steps.append((k, turn, segment, 0.0, False, travel))
                dev = yaw_rad[k] - ref
            if abs(dev) < axis_tolerance_rad:
                if use_grid and have_grid[k]:
                    g = grid_at_rad[k]
                    ref = g + quarter * round((ref - g) / quarter)
                elif dist > 0:
                    ref += drift_gain_per_m * dist * dev
        sample_segment[k] = segment
        sample_s[k] = s
        sample_ref[k] = ref
    if n > 0 and acc >= 0.5 * step_m:  # the log ends mid-metre: round as at a turn
        steps.append((n - 1, forward, segment, s - acc + step_m, False, travel))
    n_steps = len(steps)
    step_k = np.empty(n_steps, dtype=np.int64)
    step_action = np.empty(n_steps, dtype=np.int8)
    step_segment = np.empty(n_steps, dtype=np.int64)
    step_s = np.empty(n_steps)
    step_off = np.empty(n_steps, dtype=np.bool_)
    step_odometer = np.empty(n_steps)
    for i in range(n_steps):
        step_k[i], step_action[i], step_segment[i], step_s[i], step_off[i], step_odometer[i] = steps[i]
    return (step_k, step_action, step_segment, step_s, step_off, step_odometer), sample_segment, sample_s, sample_ref, segment + 1


@njit(cache=True, nogil=True, error_model="numpy")
def ring_rounds(sensor: np.ndarray, n_sensors: int) -> np.ndarray:
    """Round ids of time-ordered sonar readings (`sensor`: 0..n_sensors-1): a round ends
    where a transducer fires again (see `records.sonar_rounds`)."""
    out = np.empty(len(sensor), dtype=np.int64)
    fired = np.zeros(max(n_sensors, 1), dtype=np.bool_)
    members = np.empty(max(n_sensors, 1), dtype=np.int64)
    n_members = 0
    round_id = 0
    for i in range(len(sensor)):
        key = sensor[i]
        if fired[key]:
            round_id += 1
            for m in range(n_members):
                fired[members[m]] = False
            n_members = 0
        fired[key] = True
        members[n_members] = key
        n_members += 1
        out[i] = round_id
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def side_wall_codes(
    open_count: np.ndarray,
    closed_count: np.ndarray,
    offset: np.ndarray,
    n_bins: np.ndarray,
    s_lo: np.ndarray,
    step_segment: np.ndarray,
    step_s: np.ndarray,
    step_m: float,
    bin_m: float,
    wall_fraction: float,
    wall: int,
    nothing: int,
    out: np.ndarray,
) -> None:
    """One side's wall or nothing per step, from its segment's bins over the step's metre:
    where at least 30 % of them were observed, `wall` if at least `wall_fraction` of those
    saw more closed than open rays (see `reports.make_reports`); `out` is left elsewhere."""
    for i in range(len(step_s)):
        seg = step_segment[i]
        lo, n, s0, s = offset[seg], n_bins[seg], s_lo[seg], step_s[i]
        a = max(int(math.floor((s - 0.5 * step_m - s0) / bin_m)), 0)
        b = min(max(int(math.ceil((s + 0.5 * step_m - s0) / bin_m)), 0), n)
        if b <= a:
            continue
        observed, closed = 0, 0
        for j in range(lo + a, lo + b):
            if open_count[j] + closed_count[j] > 0:
                observed += 1
                if closed_count[j] > open_count[j]:
                    closed += 1
        if observed / (b - a) < 0.3:
            continue
        out[i] = wall if closed / observed >= wall_fraction else nothing


@njit(cache=True, nogil=True, error_model="numpy")
def open_area_steps(
    open_count: np.ndarray,
    closed_count: np.ndarray,
    offset: np.ndarray,
    n_bins: np.ndarray,
    s_lo: np.ndarray,
    wall_m: np.ndarray,
    step_forward: np.ndarray,
    step_segment: np.ndarray,
    step_s: np.ndarray,
    bin_m: float,
    open_area_m: float,
) -> np.ndarray:
    """Per forward step, whether both sides look like an open area within a metre of it:
    open and never closed, or walls beyond `open_area_m` (see `reports._usable`)."""
    out = np.zeros(len(step_s), dtype=np.bool_)
    for i in range(len(step_s)):
        if not step_forward[i]:
            continue
        seg = step_segment[i]
        lo, n, s0, s = offset[seg], n_bins[seg], s_lo[seg], step_s[i]
        a = max(int((s - 1.0 - s0) / bin_m), 0)
        b = min(int((s + 1.0 - s0) / bin_m), n)
        both = True
        for side in range(2):
            closed_sum, open_sum = 0.0, 0.0
            for j in range(lo + a, lo + b):
                closed_sum += closed_count[side, j]
                open_sum += open_count[side, j]
            if not ((closed_sum <= 0 and open_sum > 0) or wall_m[seg, side] >= open_area_m):
                both = False
        out[i] = both
    return out
