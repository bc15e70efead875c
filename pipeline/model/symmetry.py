"""A map's symmetries: the turns of the compass that, with a renaming of its nodes, map
the map onto itself (its corridors and their headings, its openings, its equality groups,
and what the prior says of each group).

Logs start from an unknown pose, and the robot's compass is its own; on a symmetric map
(a square floor with a door in the middle of each side) a reading of the logs and its
turned twin explain them exactly as well, and EM settles in one of them. A group's length
is then known only up to the symmetry, and a probability that ignores the twin reading
claims more than the logs say (`pipeline.results.learned`). A mirror image is no twin: it
swaps the robot's left and right, its turns and its side sensors, which the log tells apart.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable

from pipeline.model.topomap import Heading, LengthGroup, TopoMap

__all__ = ["COMPASS_TURNS", "group_symmetries"]

COMPASS_TURNS: tuple[tuple[Heading, ...], ...] = tuple(tuple(h.turned(k) for h in Heading) for k in range(4))
"""The 4 turns of the compass, each as the images of N, E, S, W; the first is the identity."""


def _corridor_map(topomap: TopoMap, compass: tuple[Heading, ...], first: str, image: str) -> dict[str, str] | None:
    """The corridors' images under the renaming of nodes that sends `first` to `image`
    and every corridor leaving a node at side h to one leaving the node's image at side
    compass[h], its openings turned alike; None where there is no such renaming (on a
    connected map there is at most one)."""
    nodes = {first: image}
    corridors: dict[str, str] = {}
    todo = [first]
    while todo:
        a = todo.pop()
        b = nodes[a]
        if {compass[h] for h in topomap.nodes[a].openings} != set(topomap.nodes[b].openings):
            return None
        exits_a, exits_b = topomap.exits(a), topomap.exits(b)
        if {compass[h] for h in exits_a} != set(exits_b):
            return None
        for side, name in exits_a.items():
            c, d = topomap.corridors[name], topomap.corridors[exits_b[compass[side]]]
            if corridors.setdefault(name, d.name) != d.name:
                return None
            beyond = c.end if c.start == a else c.start
            there = d.end if d.start == b else d.start
            if beyond not in nodes:
                nodes[beyond] = there
                todo.append(beyond)
            elif nodes[beyond] != there:
                return None
    if len(nodes) != len(topomap.nodes) or len(set(nodes.values())) != len(nodes):
        return None  # a map in pieces, or two nodes sent to one
    return corridors


def group_symmetries(topomap: TopoMap, prior: Callable[[LengthGroup], Hashable]) -> list[dict[str, str]]:
    """The map's symmetries other than the identity, each as the permutation of its
    equality groups it makes (group -> its image), among those that move a group:
    corridors of a group go to corridors of one group, whose `prior` (bounds, sketch) is
    the same. A map in pieces is treated as having none."""
    if not topomap.nodes:
        return []
    first = next(iter(topomap.nodes))
    by_name = {g.name: g for g in topomap.groups}
    found: list[dict[str, str]] = []
    for compass in COMPASS_TURNS:
        for image in topomap.nodes:
            corridors = _corridor_map(topomap, compass, first, image)
            if corridors is None or len(set(corridors.values())) != len(topomap.corridors):
                continue
            groups: dict[str, str] = {}
            for name, to in corridors.items():
                g, h = topomap.group_of(name).name, topomap.group_of(to).name
                if groups.setdefault(g, h) != h:
                    groups = {}
                    break
            if (
                len(groups) == len(by_name) and len(set(groups.values())) == len(groups)
                and all(prior(by_name[g]) == prior(by_name[h]) for g, h in groups.items())
                and any(g != h for g, h in groups.items()) and groups not in found
            ):
                found.append(groups)
    return found
