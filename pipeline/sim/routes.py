"""Routes over the topological map that traverse every corridor (for the simulators)."""

from __future__ import annotations

import heapq
from collections.abc import Mapping

import numpy as np

from pipeline.model.topomap import TopoMap

__all__ = ["coverage_walk", "shortest_paths", "corridor_between"]


def shortest_paths(
    topomap: TopoMap, start: str, lengths: Mapping[str, float] | None = None
) -> tuple[dict[str, float], dict[str, str]]:
    """Dijkstra from `start`: distance to every reachable node (by length, or by corridor
    count) and each node's predecessor on a shortest path."""
    dist = {start: 0.0}
    back: dict[str, str] = {}
    heap = [(0.0, start)]
    while heap:
        d, node = heapq.heappop(heap)
        if d > dist[node]:
            continue
        for corridor in topomap.exits(node).values():
            nxt = topomap.other_end(corridor, node)
            nd = d + (lengths[corridor] if lengths else 1.0)
            if nd < dist.get(nxt, float("inf")):
                dist[nxt], back[nxt] = nd, node
                heapq.heappush(heap, (nd, nxt))
    return dist, back


def corridor_between(topomap: TopoMap, a: str, b: str) -> str:
    """The corridor joining two adjacent nodes."""
    for corridor in topomap.exits(a).values():
        if topomap.other_end(corridor, a) == b:
            return corridor
    msg = f"map {topomap.name}: no corridor between {a} and {b}"
    raise ValueError(msg)


def coverage_walk(
    topomap: TopoMap,
    start: str,
    rng: np.random.Generator,
    times: int | Mapping[str, int] = 1,
    lengths: Mapping[str, float] | None = None,
) -> list[str]:
    """A walk of nodes from `start` that traverses every corridor at least `times` times
    (or as often as a mapping says): greedily the nearest corridor still to do, ties at
    random."""
    wanted = times if isinstance(times, Mapping) else {c: times for c in topomap.corridors}
    todo = {c: wanted[c] for c in topomap.corridors if wanted.get(c, 0) > 0}  # map order
    walk = [start]
    while any(n > 0 for n in todo.values()):
        dist, back = shortest_paths(topomap, walk[-1], lengths)
        options = [
            (dist[end], float(rng.random()), end, corridor)
            for corridor, n in todo.items()
            if n > 0
            for end in (topomap.corridors[corridor].start, topomap.corridors[corridor].end)
            if end in dist
        ]
        if not options:
            left = sorted(c for c, n in todo.items() if n > 0)
            msg = f"map {topomap.name}: corridors {', '.join(left)} are unreachable from {start}"
            raise ValueError(msg)
        _, _, end, corridor = min(options)
        path = [end]
        while path[-1] != walk[-1]:
            path.append(back[path[-1]])
        for a, b in zip(path[::-1], path[-2::-1]):
            passed = corridor_between(topomap, a, b)
            if passed in todo:
                todo[passed] -= 1
            walk.append(b)
        walk.append(topomap.other_end(corridor, end))
        todo[corridor] -= 1
    return walk
