"""How a log's reports become the traces the learner sees.

The discretiser flags steps that a corridor map cannot explain (a diagonal bend, a moment
in an open area). Cutting the log into pieces at every such stretch, each piece starting
from an unknown pose, throws away what ties one traversal to the next: the robot is still
where it was a few metres ago and still faces the way it turned. On a symmetric building
the pieces can then each be read rotated or mirrored, and the lengths are learned from a
mixture of readings (on ACES the true lengths explain the cut log 6.6 nats worse than
wrong ones, and 15.9 nats better once its four short stretches are bridged).

So a short stretch is bridged: its actions stay (the robot moved, and odometry says how),
its reports become no evidence. Only a stretch longer than `max_gap_steps` (a room, a long
detour) cuts the log, where the pose after it is truly unknown.
"""

from __future__ import annotations

import numpy as np

from pipeline.model.traces import NO_READING, Trace

__all__ = ["DEFAULT_BRIDGE_STEPS", "bridged_pieces"]

DEFAULT_BRIDGE_STEPS = 4
"""Longest off-map stretch (steps) bridged by default: a bend or a junction's slant."""


def bridged_pieces(log: Trace, max_gap_steps: int = DEFAULT_BRIDGE_STEPS, min_steps: int = 2) -> list[Trace]:
    """The log's usable runs, joined across unusable stretches of at most `max_gap_steps`
    steps (their reports blanked, their actions kept); longer stretches cut it. Pieces
    shorter than `min_steps` go; with `max_gap_steps` 0 this is `Trace.usable_pieces`."""
    if max_gap_steps <= 0:
        return log.usable_pieces(min_steps)
    spans = log.usable_spans(1)
    joined: list[list[int]] = []
    for start, stop in spans:
        if joined and start - joined[-1][1] <= max_gap_steps:
            joined[-1][1] = stop
        else:
            joined.append([start, stop])
    kept = [(a, b) for a, b in joined if b - a >= min_steps]
    reports = log.reports.copy()
    reports[~log.usable] = NO_READING
    bridged = Trace(log.name, log.actions, reports, log.t_ns, np.ones(len(log), dtype=bool), log.odometer_m, log.opening_m)
    if kept == [(0, len(log))]:
        return [bridged]
    return [bridged.window(a, b, f"{log.name}#{k + 1}") for k, (a, b) in enumerate(kept)]
