"""Plans: the motion primitives that drive a route like a person guiding the robot would.

The robot drives a route of nodes (`pipeline.sim.routes.coverage_walk`): it rotates in place
at sharp turns and at dead ends, cuts the corner in an arc at wide turns (pure pursuit with
a lookahead, `pipeline.sim.motion`), varies its speed, stops now and then, sometimes turns
around in mid-corridor and comes back, and keeps roughly to the corridor's centre with a
slowly wandering lateral offset. Nothing here knows the POMDP.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.model.topomap import Heading
from pipeline.sim.frames import yaw_of_heading
from pipeline.sim.robot import DrivingStyle
from pipeline.sim.routes import corridor_between
from pipeline.sim.world import World

__all__ = [
    "StartPose",
    "Rotate",
    "Pause",
    "Drive",
    "Step",
    "draw_start",
    "route_legs",
    "plan_route",
    "route_corridors",
]


@dataclass(frozen=True)
class StartPose:
    """Where the robot starts: pose, the first node it heads for, and the corridor it starts
    in (None when it starts at that node)."""

    xy: np.ndarray
    yaw_rad: float
    first_node: str
    corridor: str | None = None


def draw_start(world: World, rng: np.random.Generator) -> StartPose:
    """A random node or 1 m corridor cell, uniformly, with a random heading."""
    topomap = world.topomap
    cells = [(None, n, 0) for n in world.node_names]
    cells += [(c, None, p) for c in world.corridor_names for p in range(1, world.lengths_m[c])]
    corridor, node, position = cells[int(rng.integers(len(cells)))]
    yaw = float(rng.uniform(-math.pi, math.pi))
    jitter = rng.normal(0.0, 0.1, size=2)
    if corridor is None:
        return StartPose(world.xy(node) + jitter, yaw, node)
    c = topomap.corridors[corridor]
    unit = np.asarray(c.heading.unit, dtype=float)
    xy = world.xy(c.start) + unit * position + np.array([-unit[1], unit[0]]) * jitter[0]
    first = c.start if rng.random() < 0.5 else c.end
    return StartPose(xy, yaw, first, corridor)


# --- the plan: motion primitives ----------------------------------------------------------


@dataclass(frozen=True)
class Rotate:
    """Rotate in place to an absolute yaw (rad), whichever way is shorter."""

    yaw_rad: float


@dataclass(frozen=True)
class Pause:
    """Stand still."""

    duration_s: float


@dataclass(frozen=True)
class Drive:
    """Follow a polyline by pure pursuit and stop at its end.

    points_m: shape (K, 2); speeds_mps: cruise speed of each segment, shape (K-1,).
    Corners of the polyline are taken as arcs that cut the corner (wide turns).
    """

    points_m: np.ndarray
    speeds_mps: np.ndarray
    lookahead_m: float


Step = Rotate | Pause | Drive


def route_legs(world: World, start: StartPose, route: Sequence[str]) -> list[tuple[np.ndarray, Heading]]:
    """The straight legs of a route: (target node centre, heading of travel) each, starting
    with the stretch from a start in mid-corridor to the first node."""
    topomap = world.topomap
    legs: list[tuple[np.ndarray, Heading]] = []
    if start.corridor is not None:
        c = topomap.corridors[start.corridor]
        legs.append((world.xy(start.first_node), c.heading if start.first_node == c.end else c.heading.opposite))
    for a, b in zip(route, route[1:]):
        c = topomap.corridors[corridor_between(topomap, a, b)]
        legs.append((world.xy(b), c.heading if c.start == a else c.heading.opposite))
    return legs


def plan_route(
    world: World, start: StartPose, route: Sequence[str], style: DrivingStyle, rng: np.random.Generator
) -> list[Step]:
    """The primitives that drive `route` (node names, from `start.first_node`)."""
    legs = route_legs(world, start, route)
    steps: list[Step] = [Pause(style.settle_s)]
    if not legs:
        return steps

    def heading_yaw(h: Heading, extra: float = 0.0) -> float:
        return yaw_of_heading(h) + extra + float(rng.normal(0.0, style.heading_error_rad))

    points: list[np.ndarray] = [np.asarray(start.xy, dtype=float)]
    speeds: list[float] = []

    def add(point: np.ndarray, speed_mps: float) -> None:
        points.append(point)
        speeds.append(speed_mps)

    def flush() -> None:
        if len(points) >= 2:
            steps.append(Drive(np.array(points), np.array(speeds), float(rng.uniform(*style.lookahead_m))))
        del points[:-1]
        speeds.clear()

    steps.append(Rotate(heading_yaw(legs[0][1])))
    for k, (target, heading) in enumerate(legs):
        here = points[-1]
        length = float(np.hypot(*(target - here)))
        speed = float(rng.uniform(*style.speed_mps))
        event = rng.random()
        cut = float(rng.uniform(0.2, 0.8)) * length
        mid = here + (target - here) * (cut / length if length > 0 else 0.0)
        p_stop = style.stop_probability
        p_turn = p_stop + style.turn_around_probability
        p_speed = p_turn + style.speed_change_probability
        if event < p_stop and length > 1.0:
            add(mid, speed)
            flush()
            steps.append(Pause(float(rng.uniform(*style.stop_s))))
        elif event < p_turn and cut > 1.5:
            add(mid, speed)
            flush()
            steps.append(Rotate(heading_yaw(heading, math.pi)))
            back = min(float(rng.uniform(*style.turn_around_back_m)), cut - 0.5)
            unit = (target - here) / length
            add(mid - unit * back, float(rng.uniform(*style.speed_mps)))
            flush()
            steps.append(Rotate(heading_yaw(heading)))
        elif event < p_speed and length > 1.0:
            add(mid, speed)
            speed = float(rng.uniform(*style.speed_mps))
        add(target, speed)
        if k + 1 == len(legs):
            break
        turn = (legs[k + 1][1] - heading) % 4
        if turn == 2 or (turn != 0 and rng.random() < style.sharp_turn_probability):
            flush()
            steps.append(Rotate(heading_yaw(legs[k + 1][1])))
    flush()
    steps.append(Pause(style.settle_s))
    return steps


def route_corridors(world: World, route: Sequence[str]) -> Mapping[str, int]:
    """How often a route of nodes traverses each corridor."""
    counts = {c: 0 for c in world.corridor_names}
    for a, b in zip(route, route[1:]):
        counts[corridor_between(world.topomap, a, b)] += 1
    return counts
