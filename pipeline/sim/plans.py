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
from pipeline.sim.features import Region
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
    """A random node or 1 m corridor cell, uniformly, with a random heading (never at a
    diagonal bend's node or in the stretch of corridor the bend cuts off)."""
    topomap = world.topomap
    cells = [(None, n, 0) for n in world.node_names if n not in world.bends]
    cells += [(c, None, p) for c in world.corridor_names for p in range(1, world.lengths_m[c]) if not _cut_off(world, c, p)]
    corridor, node, position = cells[int(rng.integers(len(cells)))]
    yaw = float(rng.uniform(-math.pi, math.pi))
    jitter = rng.normal(0.0, 0.1, size=2)
    if corridor is None:
        return StartPose(world.xy(node) + jitter, yaw, node)
    c = topomap.corridors[corridor]
    unit = np.asarray(c.heading.unit, dtype=float)
    xy = world.xy(c.start) + unit * position + np.array([-unit[1], unit[0]]) * jitter[0]
    if corridor in world.sagitta_m:  # on the curve, not its chord
        xy = xy + world.centre_line(corridor, position) - world.xy(c.start) - unit * position
    first = c.start if rng.random() < 0.5 else c.end
    return StartPose(xy, yaw, first, corridor)


def _cut_off(world: World, corridor: str, position_m: float) -> bool:
    """Whether a place along a corridor lies in what a diagonal bend at its end cuts off."""
    c = world.topomap.corridors[corridor]
    for node, t in ((c.start, position_m), (c.end, world.lengths_m[corridor] - position_m)):
        bend = world.bends.get(node)
        if bend is not None and t <= float(np.hypot(*(bend.points[corridor] - world.xy(node)))) + 0.5:
            return True
    return False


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


def _leg_places(world: World, start: StartPose, route: Sequence[str]) -> list[tuple[str, str]]:
    """The (corridor, node it ends at) of every leg of `route_legs`."""
    places = [(start.corridor, start.first_node)] if start.corridor is not None else []
    return places + [(corridor_between(world.topomap, a, b), b) for a, b in zip(route, route[1:])]


def _on_curve(world: World, corridor: str, point: np.ndarray) -> np.ndarray:
    """A point of a corridor's straight chord moved onto its curved centre line (kept
    as it is in a straight corridor)."""
    if corridor not in world.sagitta_m:
        return point
    c = world.topomap.corridors[corridor]
    u = np.asarray(c.heading.unit, dtype=float)
    t = float(np.dot(point - world.xy(c.start), u))
    side = point - world.xy(c.start) - u * t  # what it was off the chord stays
    return world.centre_line(corridor, t) + side


def _curve_points(world: World, corridor: str, a: np.ndarray, b: np.ndarray, step_m: float = 0.5) -> list[np.ndarray]:
    """Points every `step_m` on a curved corridor's centre line strictly between a and b."""
    if corridor not in world.sagitta_m:
        return []
    c = world.topomap.corridors[corridor]
    u = np.asarray(c.heading.unit, dtype=float)
    ta, tb = (float(np.dot(p - world.xy(c.start), u)) for p in (a, b))
    n = int(abs(tb - ta) // step_m)
    return [world.centre_line(corridor, t) for t in np.linspace(ta, tb, n + 2)[1:-1]]


def _visit_spots(region: Region, node_xy: np.ndarray, rng: np.random.Generator, count: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Where a visit of an off-map region goes: a point just inside it, straight in from
    the node through its entry, and `count` random spots in it."""
    away = region.entry_xy - node_xy
    away = away / max(1e-9, float(np.hypot(*away)))
    lo, hi = region.inner[:2], region.inner[2:]
    return region.entry_xy + away * 0.6, [lo + (hi - lo) * rng.random(2) for _ in range(count)]


def plan_route(
    world: World, start: StartPose, route: Sequence[str], style: DrivingStyle, rng: np.random.Generator
) -> list[Step]:
    """The primitives that drive `route` (node names, from `start.first_node`): along
    curved corridors' centre lines, across diagonal bends, and into rooms and open areas
    now and then (`DrivingStyle`)."""
    legs = route_legs(world, start, route)
    places = _leg_places(world, start, route)
    steps: list[Step] = [Pause(style.settle_s)]
    if not legs:
        return steps

    def heading_yaw(h: Heading, extra: float = 0.0) -> float:
        return yaw_of_heading(h) + extra + float(rng.normal(0.0, style.heading_error_rad))

    points: list[np.ndarray] = [np.asarray(start.xy, dtype=float)]
    speeds: list[float] = []

    def add(point: np.ndarray, speed_mps: float, corridor: str | None = None) -> None:
        if corridor is not None:
            for q in _curve_points(world, corridor, points[-1], point):
                points.append(q)
                speeds.append(speed_mps)
        points.append(point)
        speeds.append(speed_mps)

    def flush() -> None:
        if len(points) >= 2:
            steps.append(Drive(np.array(points), np.array(speeds), float(rng.uniform(*style.lookahead_m))))
        del points[:-1]
        speeds.clear()

    def visit(node: str) -> bool:
        """Perhaps drive into a room or open area of `node` and back; whether it did."""
        rooms = [r for r in world.openings_of(node) if r.kind == "room"] if style.room_visit_probability > 0 else []
        areas = [r for r in world.regions if r.node == node and r.kind == "open"] if style.open_visit_probability > 0 else []
        chances = [(style.room_visit_probability, rooms), (style.open_visit_probability, areas)]
        for chance, options in chances:
            if not options or rng.random() >= chance:
                continue
            region = options[int(rng.integers(len(options)))]
            centre = world.xy(node)
            inside, spots = _visit_spots(region, centre, rng, int(rng.integers(style.visit_points[0], style.visit_points[1] + 1)))
            flush()
            # straight in through the door, spot to spot (a pause at the last), straight out
            paths = [[region.entry_xy, inside], *([q] for q in spots), [inside], [region.entry_xy, centre]]
            for j, path in enumerate(paths):
                steps.append(Rotate(_yaw_towards(points[-1], path[0])))
                for q in path:
                    add(q, float(rng.uniform(*style.speed_mps)) * 0.6)
                flush()
                if j == len(spots):
                    steps.append(Pause(float(rng.uniform(*style.visit_pause_s))))
            return True
        return False

    steps.append(Rotate(heading_yaw(legs[0][1])))
    for k, (target, heading) in enumerate(legs):
        corridor, node = places[k]
        nxt = places[k + 1][0] if k + 1 < len(legs) else None
        bend = world.bends.get(node)
        across = bend is not None and nxt is not None and nxt != corridor
        if bend is not None:  # the corner is cut: the leg ends where the diagonal begins
            target = bend.points[corridor]
        here = points[-1]
        length = float(np.hypot(*(target - here)))
        speed = float(rng.uniform(*style.speed_mps))
        event = rng.random()
        cut = float(rng.uniform(0.2, 0.8)) * length
        mid = _on_curve(world, corridor, here + (target - here) * (cut / length if length > 0 else 0.0))
        p_stop = style.stop_probability
        p_turn = p_stop + style.turn_around_probability
        p_speed = p_turn + style.speed_change_probability
        if event < p_stop and length > 1.0:
            add(mid, speed, corridor)
            flush()
            steps.append(Pause(float(rng.uniform(*style.stop_s))))
        elif event < p_turn and cut > 1.5:
            add(mid, speed, corridor)
            flush()
            steps.append(Rotate(heading_yaw(heading, math.pi)))
            back = min(float(rng.uniform(*style.turn_around_back_m)), cut - 0.5)
            unit = (target - here) / length
            add(_on_curve(world, corridor, mid - unit * back), float(rng.uniform(*style.speed_mps)), corridor)
            flush()
            steps.append(Rotate(heading_yaw(heading)))
        elif event < p_speed and length > 1.0:
            add(mid, speed, corridor)
            speed = float(rng.uniform(*style.speed_mps))
        add(target, speed, corridor)
        if across:
            add(bend.points[nxt], speed)  # the diagonal, taken as a wide turn
            continue
        if k + 1 == len(legs):
            break
        visited = bend is None and visit(node)
        turn = (legs[k + 1][1] - heading) % 4
        if visited or turn == 2 or (turn != 0 and rng.random() < style.sharp_turn_probability):
            flush()
            steps.append(Rotate(heading_yaw(legs[k + 1][1])))
    flush()
    steps.append(Pause(style.settle_s))
    return steps


def _yaw_towards(a: np.ndarray, b: np.ndarray) -> float:
    return math.atan2(float(b[1] - a[1]), float(b[0] - a[0]))


def route_corridors(world: World, route: Sequence[str]) -> Mapping[str, int]:
    """How often a route of nodes traverses each corridor."""
    counts = {c: 0 for c in world.corridor_names}
    for a, b in zip(route, route[1:]):
        counts[corridor_between(world.topomap, a, b)] += 1
    return counts
