"""Where the logs point at the map: expected counts, under the run's learned model, of what
the robot saw and did at each side of each node.

The candidate edits of `growbw check` come from these (they are then scored by the
log-likelihood, `pipeline.check.evidence`):

- `side_open` / `side_seen`: per node and compass side, the expected number of reports of
  an opening (small, medium, large) and of any reading by the virtual sensor looking at
  that side (smoothed beliefs);
- `blocked_forward`: the expected number of forward moves tried at a node facing a side
  the map gives no corridor (filtered belief before the move): the robot drove where the
  map says it cannot;
- `left_and_back`: stretches that no state explains, or that the discretiser flags
  unusable, which begin with the robot at a node facing a side and end with it at the
  same node facing back out of that side;
- `corridor_steps`: the expected steps spent in each corridor (unused corridors).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.errors import UnexplainedStep
from pipeline.learn.inference import Posterior, resume_after, smooth
from pipeline.model.params import Action, ModelParams, Report
from pipeline.model.pomdp import Pomdp
from pipeline.model.traces import NO_READING, Trace

__all__ = ["SENSOR_SIDE_OFFSET", "Votes", "collect_votes"]

SENSOR_SIDE_OFFSET = (0, 3, 1)
"""Quarter turns clockwise from the robot's heading to the side each sensor (front, left,
right) looks at."""

_WINDOW = 3000
"""Longest stretch smoothed at once (its beliefs are T x S numbers)."""


@dataclass
class Votes:
    """Expected counts per node and side, shape (n_nodes, 4), and per corridor."""

    side_open: np.ndarray
    side_seen: np.ndarray
    blocked_forward: np.ndarray
    left_and_back: np.ndarray
    corridor_steps: np.ndarray
    breaks: int = 0

    @classmethod
    def empty(cls, n_nodes: int, n_corridors: int) -> Votes:
        return cls(
            np.zeros((n_nodes, 4)), np.zeros((n_nodes, 4)), np.zeros((n_nodes, 4)), np.zeros((n_nodes, 4)),
            np.zeros(n_corridors),
        )


def _node_beliefs(beliefs: np.ndarray, n_nodes: int) -> np.ndarray:
    """The belief at each node and heading, shape (T, n_nodes, 4) (nodes are states 0..4N)."""
    return beliefs[:, : 4 * n_nodes].reshape(len(beliefs), n_nodes, 4)


def _segments(pomdp: Pomdp, params: ModelParams, trace: Trace) -> Iterator[tuple[int, Posterior | None, bool]]:
    """The explained stretches of a trace as (start, posterior), and the breaks between
    them: after a step no state explains the pose is unknown again."""
    start = 0
    while start < len(trace):
        stop = min(len(trace), start + _WINDOW)
        piece = trace.window(start, stop)
        try:
            yield start, smooth(pomdp, params, piece), False
            start = stop
        except UnexplainedStep as err:
            if err.step > 0:
                yield start, smooth(pomdp, params, trace.window(start, start + err.step)), True
            else:
                yield start, None, True
            start = resume_after(start + err.step, pomdp.n_states).step  # the one rule; smooth starts unsure


def collect_votes(pomdp: Pomdp, params: ModelParams, logs: Sequence[Trace]) -> Votes:
    """The expected counts of `Votes` over every log's usable pieces."""
    topomap = pomdp.topomap
    n_nodes, names = len(topomap.nodes), list(topomap.nodes)
    votes = Votes.empty(n_nodes, len(topomap.corridors))
    blocked = np.ones((n_nodes, 4), dtype=bool)
    for i, name in enumerate(names):
        for side in topomap.exits(name):
            blocked[i, side] = False
    loc_corridor = pomdp.locations.corridor[pomdp.location]
    open_reports = np.array([Report.SMALL, Report.MEDIUM, Report.LARGE])
    for log in logs:
        left_at: np.ndarray | None = None  # belief at the last step before a stretch off the map
        for piece in log.usable_pieces():
            for start, post, broken in _segments(pomdp, params, piece):
                if post is not None:
                    steps = piece.window(start, start + len(post.smoothed))
                    if left_at is not None:
                        back = _node_beliefs(post.smoothed[:1], n_nodes)[0]
                        # the robot left facing side s and comes back facing its opposite
                        votes.left_and_back += left_at * np.roll(back, 2, axis=1)
                        left_at = None
                    _count_sides(votes, post.smoothed, steps, n_nodes, open_reports)
                    filtered = _node_beliefs(post.filtered, n_nodes)
                    forward = steps.actions[1:] == Action.FORWARD
                    votes.blocked_forward += np.where(blocked, filtered[:-1][forward].sum(axis=0), 0.0)
                    occupancy = post.smoothed.sum(axis=0)
                    inside = loc_corridor >= 0
                    votes.corridor_steps += np.bincount(
                        loc_corridor[inside], weights=occupancy[inside], minlength=len(topomap.corridors)
                    )
                    last = filtered[-1]
                    end = start + len(post.smoothed)
                    if broken and end < len(piece) and piece.actions[end] == Action.FORWARD:
                        votes.blocked_forward += np.where(blocked, last, 0.0)
                    if broken:
                        left_at = last
                if broken:
                    votes.breaks += 1
            if post is not None:  # the discretiser's unusable stretch (or the log's end) follows
                left_at = _node_beliefs(post.filtered[-1:], n_nodes)[0]
    return votes


def _count_sides(votes: Votes, smoothed: np.ndarray, steps: Trace, n_nodes: int, open_reports: np.ndarray) -> None:
    at_node = _node_beliefs(smoothed, n_nodes)
    for sensor, offset in enumerate(SENSOR_SIDE_OFFSET):
        report = steps.reports[:, sensor]
        is_open = np.isin(report, open_reports).astype(float)
        seen = (report != NO_READING).astype(float)
        # belief at (node, heading h) looks at side (h + offset) % 4
        votes.side_open += np.roll(np.einsum("tnh,t->nh", at_node, is_open), offset, axis=1)
        votes.side_seen += np.roll(np.einsum("tnh,t->nh", at_node, seen), offset, axis=1)
