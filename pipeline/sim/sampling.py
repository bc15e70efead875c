"""Traces sampled from a POMDP itself: the easy, known-model case (issue: learning core).

The robot is guided along a route of nodes: at every step a guide that knows the true state
picks the action that heads for the next node of the route; the true successor is drawn
from the transition probabilities (so the actuator sometimes ends in an unintended
orientation, and the guide corrects it), and each virtual sensor's report is drawn from
the sensor model for the true class on its side.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.model.params import (
    N_SENSORS,
    Action,
    LengthBounds,
    ModelParams,
    factory_actuator_model,
    factory_sensor_model,
)
from pipeline.model.pomdp import Pomdp, compile_pomdp
from pipeline.model.topomap import Heading, TopoMap
from pipeline.model.traces import Trace
from pipeline.sim.routes import corridor_between, coverage_walk
from pipeline.settings import DEFAULT_Q

__all__ = ["SampledTrace", "true_model", "sample_trace", "sample_traces"]


@dataclass(frozen=True)
class SampledTrace:
    """A trace and the true states behind it, shape (T,) (state after each step)."""

    trace: Trace
    states: np.ndarray
    start_state: int


def true_model(
    topomap: TopoMap,
    truth: Mapping[str, int],
    sensor: np.ndarray | None = None,
    actuator: np.ndarray | None = None,
    q: float = DEFAULT_Q,
) -> tuple[Pomdp, ModelParams]:
    """The POMDP with each corridor's true length as its only chain."""
    bounds = {}
    for g in topomap.groups:
        length = truth[g.corridors[0]]
        bounds[g.name] = LengthBounds(length, length, open_ended=False)
    pomdp = compile_pomdp(topomap, bounds, q=q)
    params = ModelParams(
        lengths={g: np.ones(1) for g in bounds},
        sensor=factory_sensor_model() if sensor is None else sensor,
        actuator=factory_actuator_model() if actuator is None else actuator,
    )
    return pomdp, params


def _turn_towards(heading: int, wanted: int, rng: np.random.Generator) -> Action:
    diff = (wanted - heading) % 4
    if diff == 1:
        return Action.TURN_RIGHT
    if diff == 3:
        return Action.TURN_LEFT
    return Action.TURN_LEFT if rng.random() < 0.5 else Action.TURN_RIGHT


def _guide(pomdp: Pomdp, state: int, target: str, rng: np.random.Generator) -> Action:
    """The action that heads from the true `state` towards node `target`."""
    topomap = pomdp.topomap
    loc, heading = state // 4, int(pomdp.heading[state])
    node_names = list(topomap.nodes)
    node = int(pomdp.locations.node[loc])
    if node >= 0:
        here = node_names[node]
        corridor = topomap.corridors[corridor_between(topomap, here, target)]
        wanted = corridor.heading if corridor.start == here else corridor.heading.opposite
    else:
        corridor = topomap.corridors[list(topomap.corridors)[int(pomdp.locations.corridor[loc])]]
        if target not in (corridor.start, corridor.end):
            msg = f"guide: target {target} is not an end of corridor {corridor.name}"
            raise ValueError(msg)
        wanted = corridor.heading if target == corridor.end else corridor.heading.opposite
    if heading == wanted:
        return Action.FORWARD
    return _turn_towards(heading, int(wanted), rng)


def _draw_successor(pomdp: Pomdp, values: np.ndarray, state: int, action: Action,
                    rng: np.random.Generator) -> int:
    t = pomdp.transitions
    row = int(action) * pomdp.n_states + state
    lo, hi = t.row_ptr[row], t.row_ptr[row + 1]
    p = values[lo:hi]
    return int(t.dst[lo + rng.choice(hi - lo, p=p / p.sum())])


def sample_trace(
    pomdp: Pomdp,
    params: ModelParams,
    route: Sequence[str],
    start_state: int,
    rng: np.random.Generator,
    name: str = "trace",
    max_steps: int = 100_000,
) -> SampledTrace:
    """Guide the robot from `start_state` through the nodes of `route`, recording reports.

    The first node of `route` must be the start state's node or an end of its corridor.
    """
    values = pomdp.transition_values(params)
    classes = pomdp.state_classes()
    node_names = list(pomdp.topomap.nodes)
    state = start_state
    targets = list(route)
    actions: list[int] = []
    reports: list[np.ndarray] = []
    states: list[int] = []
    while targets:
        loc = state // 4
        node = int(pomdp.locations.node[loc])
        if node >= 0 and node_names[node] == targets[0]:
            targets.pop(0)
            continue
        action = _guide(pomdp, state, targets[0], rng)
        state = _draw_successor(pomdp, values, state, action, rng)
        cls = classes[state]
        report = np.array(
            [rng.choice(params.sensor.shape[-1], p=params.sensor[k, cls[k]]) for k in range(N_SENSORS)]
        )
        actions.append(int(action))
        reports.append(report)
        states.append(state)
        if len(actions) >= max_steps:
            msg = f"{name}: the route was not finished within {max_steps} steps"
            raise RuntimeError(msg)
    trace = Trace(
        name,
        np.asarray(actions, dtype=np.int8),
        np.asarray(reports, dtype=np.int8).reshape(-1, N_SENSORS),
        np.arange(len(actions), dtype=np.int64) * 1_000_000_000,
    )
    return SampledTrace(trace, np.asarray(states, dtype=np.int64), start_state)


def _start_node(pomdp: Pomdp, state: int, rng: np.random.Generator) -> str:
    """The node to head for first from a start state: its own, or an end of its corridor."""
    topomap = pomdp.topomap
    loc = state // 4
    node = int(pomdp.locations.node[loc])
    if node >= 0:
        return list(topomap.nodes)[node]
    c = topomap.corridors[list(topomap.corridors)[int(pomdp.locations.corridor[loc])]]
    heading = Heading(int(pomdp.heading[state]))
    if heading == c.heading:
        return c.end
    if heading == c.heading.opposite:
        return c.start
    return c.start if rng.random() < 0.5 else c.end


def sample_traces(
    topomap: TopoMap,
    truth: Mapping[str, int],
    rng: np.random.Generator,
    n_traces: int = 2,
    coverage: int = 1,
    name: str = "trace",
    params: ModelParams | None = None,
) -> list[SampledTrace]:
    """Traces that together traverse every corridor `coverage` times, each from its own
    random start state (the paper's experiment: two traces, every corridor once)."""
    pomdp, true_params = true_model(topomap, truth)
    params = params or true_params
    remaining = {c: coverage for c in topomap.corridors}
    out = []
    for i in range(n_traces):
        start_state = int(rng.integers(pomdp.n_states))
        first = _start_node(pomdp, start_state, rng)
        walk = coverage_walk(topomap, first, rng, times=remaining, lengths=dict(truth))
        if i < n_traces - 1:  # this trace's share of what is left, then the next trace
            share = int(np.ceil(sum(remaining.values()) / (n_traces - i)))
            walk = _first_traversals(topomap, walk, remaining, share)
        for a, b in zip(walk, walk[1:]):
            corridor = corridor_between(topomap, a, b)
            remaining[corridor] = max(0, remaining[corridor] - 1)
        out.append(sample_trace(pomdp, params, walk, start_state, rng, f"{name}-{i + 1}"))
    return out


def _first_traversals(
    topomap: TopoMap, walk: list[str], remaining: Mapping[str, int], share: int
) -> list[str]:
    """The beginning of `walk` that makes `share` of the still needed traversals."""
    left = dict(remaining)
    done = 0
    for k, (a, b) in enumerate(zip(walk, walk[1:]), start=1):
        corridor = corridor_between(topomap, a, b)
        if left[corridor] > 0:
            left[corridor] -= 1
            done += 1
        if done >= share:
            return walk[: k + 1]
    return walk
