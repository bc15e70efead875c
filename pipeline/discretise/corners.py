"""The odometer with each turn at its corner: where the corridors' centre lines cross.

A turn step is taken where the heading has left the axis by `turn_rad`; a robot that cuts
a corner in an arc is there before the corner on the corridor it leaves and already past
it on the one it enters, so odometer distances between turns come out short by a good
part of the arc's radius. The straight driving before and after each turn says where the
two centre lines run; their crossing is the corner, and the odometer is moved to it: a
turn step's odometer is the corner's, and the steps after it are shifted by what the arc
cut off. A robot that rotates in place turns at its corner already: nothing moves.
"""

from __future__ import annotations

import numpy as np

from pipeline.discretise.records import Motion, Odometry
from pipeline.model.params import Action

__all__ = ["CORNER_MAX_M", "corner_odometer", "corner_offsets"]

LINE_FROM_M = 1.5
"""Straight driving this far (and up to `LINE_TO_M`) from a turn shows the centre line."""
LINE_TO_M = 4.0
CORNER_MAX_M = 1.5
"""A corner further than this from the turn step is not believed (no move)."""


def corner_odometer(odometry: Odometry, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Per step, the odometer with every turn moved to its corner, shape (K,); per segment,
    the corrected odometer of its start (s = 0), shape (n_segments,)."""
    raw = motion.step_odometer_m
    starts = np.zeros(max(motion.n_segments, 1))
    if motion.n_steps == 0 or len(odometry) < 2:
        return raw.copy(), starts
    turns, arrive, depart = corner_offsets(odometry, motion)
    return _corrected(motion, raw, turns, arrive, depart, starts)


def corner_offsets(odometry: Odometry, motion: Motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per turn step (their indices first): how far the corner lies beyond the turn on the
    corridor left (`arrive`), and how far past the corner the turn is on the one entered
    (`depart`), metres; 0 where the driving around the turn does not say."""
    raw = motion.step_odometer_m
    n_seg = max(motion.n_segments, 1)
    seg = motion.sample_segment
    ref = motion.sample_ref_rad
    dx = np.diff(odometry.x_m, prepend=odometry.x_m[0])
    dy = np.diff(odometry.y_m, prepend=odometry.y_m[0])
    first = np.searchsorted(seg, np.arange(n_seg + 1))  # segment g's samples: first[g]:first[g + 1]
    turns = np.flatnonzero(motion.step_action != Action.FORWARD)
    raw_start = np.zeros(n_seg)
    raw_start[motion.step_segment[turns]] = raw[turns]
    arrive, depart = np.zeros(len(turns)), np.zeros(len(turns))
    for j, i in enumerate(turns.tolist()):
        g = int(motion.step_segment[i])
        if g < 1 or first[g] >= len(seg) or first[g - 1] >= first[g]:
            continue
        a, k, b = int(first[g - 1]), int(first[g]), int(first[g + 1])
        old_ref = ref[k - 1]
        lat_old = np.cumsum(-dx[a + 1 : k + 1] * np.sin(old_ref) + dy[a + 1 : k + 1] * np.cos(old_ref))
        u_old = motion.sample_s_m[a + 1 : k]
        u_turn = raw[i] - raw_start[g - 1]
        before = (u_old >= u_turn - LINE_TO_M) & (u_old <= u_turn - LINE_FROM_M)
        new_ref = ref[k]
        lat_new = np.cumsum(-dx[k + 1 : b] * np.sin(new_ref) + dy[k + 1 : b] * np.cos(new_ref))
        u_new = motion.sample_s_m[k + 1 : b]
        after = (u_new >= LINE_FROM_M) & (u_new <= LINE_TO_M)
        if not before.any() or not after.any():
            continue
        sign = 1.0 if motion.step_action[i] == Action.TURN_LEFT else -1.0
        v_in = float(np.median(lat_old[:-1][before]))
        v_turn = float(lat_old[-1])
        v_out = float(np.median(lat_new[after]))
        a_m, d_m = -sign * v_out, sign * (v_turn - v_in)
        if abs(a_m) <= CORNER_MAX_M and abs(d_m) <= CORNER_MAX_M:
            arrive[j], depart[j] = a_m, d_m
    return turns, arrive, depart


def _corrected(
    motion: Motion, raw: np.ndarray, turns: np.ndarray, arrive: np.ndarray, depart: np.ndarray, starts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The odometer with each turn at its corner and every later step shifted by what the
    arcs before it cut off; `starts` filled with each turned-into segment's start."""
    cut = np.zeros(motion.n_steps)
    cut[turns] = arrive + depart
    shift = np.cumsum(cut)  # what the arcs cut off, up to and including each step
    corrected = raw + shift
    corrected[turns] = raw[turns] + shift[turns] - cut[turns] + arrive
    starts[motion.step_segment[turns]] = corrected[turns] + depart
    return corrected, starts
