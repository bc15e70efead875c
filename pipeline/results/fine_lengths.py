"""Corridor lengths finer than a metre: the calibrated odometry between a corridor's end
nodes over the traversals the learned model localises (issue 12, CONTRACT section 5).

The model's 1 m cells are its resolution, not the robot's. The Viterbi route of each trace
under the learned model says which steps were at which node; a traversal is a node, then
steps in one corridor only, then the corridor's other end node. Its length is the distance
on the odometer (`Trace.odometer_m`) between where the robot was at the centres of the two
nodes, placed by the best evidence each visit has:

- a turn at the node: the robot turns where the corridors cross (`TURN_SD_M`), unless its
  turns there cancel (a right then a left, weaving through a rotunda: no corner);
- else the middle of the corridor-sized side opening nearest the visit, within
  `MOUTH_SEARCH_M` (the route may put the node a metre off): the crossing corridor's
  mouth (`OPENING_SD_M`);
- else the step that reached the node: somewhere in its metre (`STEP_SD_M`, a uniform
  metre's spread).

A group's length is the inverse-variance mean of its members' traversals, the outliers (a
mislocalised pass) left out; its 90 % interval is widened by the traversals' own scatter
when they disagree more than their spreads say. A group with no usable traversal (a trace
without odometry, a corridor never driven end to end) falls back on the learned length
distribution: its median and 5-95 % quantiles, each metre's mass spread over its metre.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.learn.localize import decoded
from pipeline.model.params import Action, LengthBounds, ModelParams
from pipeline.model.pomdp import Pomdp
from pipeline.model.traces import Trace

__all__ = [
    "FineLength",
    "Traversal",
    "traversals",
    "measured_traversals",
    "fine_length",
    "length_from_distribution",
    "fine_lengths",
    "TURN_SD_M",
    "OPENING_SD_M",
    "STEP_SD_M",
]

TURN_SD_M = 0.15
"""Spread of where a robot turns about a node's centre."""
OPENING_SD_M = 0.2
"""Spread of the middle of a side opening about the crossing corridor's centre line."""
STEP_SD_M = 1.0 / math.sqrt(12.0)
"""Spread of a position known only to its metre (uniform over the metre)."""
ODOMETRY_SD_PER_M = 0.02
"""Odometry's spread per square-root metre driven, after calibration."""
Z90 = 1.6448536269514722
"""The standard normal's 95 % quantile: a two-sided 90 % interval is mean +- Z90 sd."""
MOUTH_SEARCH_M = 2.0
"""How far from the step that reached a node its crossing corridor's mouth is looked for."""
OUTLIER_M = 1.5
"""A traversal further than this (or 4 MADs) from the median is a mislocalised pass."""


@dataclass(frozen=True)
class Traversal:
    """One drive along `corridor` from end node to end node: its odometer length and spread."""

    corridor: str
    length_m: float
    sd_m: float


@dataclass(frozen=True)
class FineLength:
    """A group's length finer than a metre and its 90 % interval; `traversals` is how
    many measured it (0: from the learned distribution alone)."""

    length_m: float
    lo_m: float
    hi_m: float
    traversals: int


@dataclass(frozen=True)
class _Visit:
    """Consecutive steps [first, last] at one node, and where its centre is on the odometer."""

    node: int
    first: int
    last: int
    centre_m: float
    sd_m: float


def _visit(node: int, first: int, last: int, trace: Trace, previous_m: float = math.nan) -> _Visit:
    """A node's visit, its centre placed (see the module docstring); a crossing's mouth
    must lie nearer this node than the previous visit's centre `previous_m`."""
    steps = range(first, last + 1)
    turns = [k for k in steps if trace.actions[k] != Action.FORWARD and not math.isnan(trace.odometer_m[k])]
    quarter_turns = sum(1 if trace.actions[k] == Action.TURN_LEFT else -1 for k in turns)
    if turns and quarter_turns % 4:  # turns that cancel (a weave through a rotunda) are no corner
        return _Visit(node, first, last, float(trace.odometer_m[turns[0]]), TURN_SD_M)
    arrived = float(trace.odometer_m[first])
    mouth = _nearest_mouth(trace, first, arrived, previous_m)
    if mouth is not None:
        return _Visit(node, first, last, mouth, OPENING_SD_M)
    return _Visit(node, first, last, arrived, STEP_SD_M)


def _nearest_mouth(trace: Trace, at: int, arrived_m: float, previous_m: float) -> float | None:
    """The middle of the corridor-sized side opening nearest the step that reached a node,
    within `MOUTH_SEARCH_M` on the odometer (the route may put the node a metre off; a
    door is too small to be a crossing corridor's mouth) and nearer it than `previous_m`."""
    best: float | None = None
    taken = 0.5 * abs(arrived_m - previous_m) if not math.isnan(previous_m) else -1.0
    k = at
    while k > 0 and abs(trace.odometer_m[k - 1] - arrived_m) <= MOUTH_SEARCH_M + 1.0:
        k -= 1
    while k < len(trace) and trace.odometer_m[k] - arrived_m <= MOUTH_SEARCH_M + 1.0:
        middle = trace.opening_m[k]  # a corridor-sized opening's: a door's is not recorded
        if not math.isnan(middle) and abs(middle - arrived_m) <= MOUTH_SEARCH_M and not abs(middle - previous_m) <= taken:
            if best is None or abs(middle - arrived_m) < abs(best - arrived_m):
                best = float(middle)
        k += 1
    return best


def traversals(pomdp: Pomdp, trace: Trace, route: np.ndarray) -> list[Traversal]:
    """The end-to-end traversals of corridors in one trace's Viterbi route (state per step,
    -1 where no state explains a step)."""
    if len(trace) == 0 or np.all(np.isnan(trace.odometer_m)):
        return []
    loc = pomdp.location[np.maximum(route, 0)]
    node = np.where(route >= 0, pomdp.locations.node[loc], -2)
    corridor = np.where(route >= 0, pomdp.locations.corridor[loc], -2)
    names = list(pomdp.topomap.corridors)
    ends = [(list(pomdp.topomap.nodes).index(c.start), list(pomdp.topomap.nodes).index(c.end))
            for c in pomdp.topomap.corridors.values()]
    out: list[Traversal] = []
    previous: _Visit | None = None
    k, n = 0, len(trace)
    while k < n:
        if node[k] < 0:
            k += 1
            continue
        stop = k
        while stop + 1 < n and node[stop + 1] == node[k]:
            stop += 1
        current = _visit(int(node[k]), k, stop, trace, math.nan if previous is None else previous.centre_m)
        if previous is not None and math.isfinite(current.centre_m) and math.isfinite(previous.centre_m):
            between = corridor[previous.last + 1 : current.first]
            turned = np.any(trace.actions[previous.last + 1 : current.first] != Action.FORWARD)
            if len(between) and not turned and np.all(between == between[0]) and between[0] >= 0:
                c = int(between[0])
                if {previous.node, current.node} == set(ends[c]) and previous.node != current.node:
                    length = abs(current.centre_m - previous.centre_m)
                    sd = math.sqrt(previous.sd_m**2 + current.sd_m**2 + ODOMETRY_SD_PER_M**2 * length)
                    out.append(Traversal(names[c], length, sd))
        previous = current
        k = stop + 1
    return out


def measured_traversals(pomdp: Pomdp, params: ModelParams, traces: Sequence[Trace]) -> list[Traversal]:
    """The traversals of every trace that has odometry, along its Viterbi route under the
    learned model."""
    out: list[Traversal] = []
    for trace in traces:
        if len(trace) and not np.all(np.isnan(trace.odometer_m)):
            out += traversals(pomdp, trace, decoded(pomdp, params, trace))
    return out


def fine_length(measured: Sequence[Traversal]) -> FineLength | None:
    """The inverse-variance mean of some traversals of one group and its 90 % interval,
    outliers left out; None if there are none."""
    if not measured:
        return None
    lengths = np.array([t.length_m for t in measured])
    sds = np.array([t.sd_m for t in measured])
    median = float(np.median(lengths))
    mad = float(np.median(np.abs(lengths - median)))
    keep = np.abs(lengths - median) <= max(OUTLIER_M, 4.0 * 1.4826 * mad)
    lengths, sds = lengths[keep], sds[keep]
    weights = 1.0 / sds**2
    mean = float(np.sum(weights * lengths) / np.sum(weights))
    variance = 1.0 / float(np.sum(weights))
    if len(lengths) >= 3:  # scatter beyond the stated spreads: widen by it
        chi2 = float(np.sum(weights * (lengths - mean) ** 2)) / (len(lengths) - 1)
        variance *= max(1.0, chi2)
    half = Z90 * math.sqrt(variance)
    return FineLength(mean, mean - half, mean + half, int(len(lengths)))


def length_from_distribution(pmf: np.ndarray, bounds: LengthBounds, q: float) -> FineLength:
    """A group's length from its learned distribution alone: its median and 5-95 %
    quantiles, each whole length's mass spread uniformly over its metre [l - 0.5, l + 0.5),
    the open-ended chain's mass beyond lmax geometrically (the self-loop Q) over the metres
    after it (the median, not the mean: that tail can be long)."""
    lengths = np.asarray(bounds.lengths, dtype=float)
    mass = np.asarray(pmf, dtype=float)
    if bounds.open_ended and q > 0:  # the open chain: lmax + j with mass (1 - q) q^j
        extra = np.arange(1, 200)
        tail = mass[-1] * (1 - q) * q ** extra
        lengths = np.concatenate([lengths, lengths[-1] + extra])
        mass = np.concatenate([mass[:-1], [mass[-1] * (1 - q)], tail])
    mass = mass / mass.sum()
    cumulative = np.cumsum(mass)

    def quantile(p: float) -> float:
        k = int(np.searchsorted(cumulative, p))
        k = min(k, len(lengths) - 1)
        below = cumulative[k - 1] if k else 0.0
        return float(lengths[k] - 0.5 + (p - below) / mass[k])

    return FineLength(quantile(0.5), quantile(0.05), quantile(0.95), 0)


def fine_lengths(
    pomdp: Pomdp,
    lengths: Mapping[str, np.ndarray],
    measured: Sequence[Traversal],
) -> dict[str, FineLength]:
    """Per length group: its length from the traversals of its members, else from its
    learned distribution (`lengths`: group -> pmf over the group's bounds)."""
    topomap = pomdp.topomap
    by_group: dict[str, list[Traversal]] = {}
    for t in measured:
        by_group.setdefault(topomap.group_of(t.corridor).name, []).append(t)
    out = {}
    for group in topomap.groups:
        found = fine_length(by_group.get(group.name, []))
        out[group.name] = found or length_from_distribution(lengths[group.name], pomdp.bounds[group.name], pomdp.q)
    return out
