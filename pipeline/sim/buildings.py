"""Generated buildings: corridors on a grid, for benchmarks of big maps.

Junctions sit on a grid whose column and row spacings are drawn from a range of lengths;
corridors join neighbouring junctions, and some are left out (at random, keeping the
building connected) until the wanted number remains. Corridors between the same two
columns (or rows) are equally long, which the map declares as `equal_length` groups, as a
person reading a floor plan would. Some junctions get a door.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.model.topomap import TopoMap, parse_map

__all__ = ["GeneratedBuilding", "grid_building"]


@dataclass(frozen=True)
class GeneratedBuilding:
    """A map (as the YAML mapping a person would write), its truth, and the parsed map."""

    spec: dict
    truth: dict[str, int]
    topomap: TopoMap


def _connected(nodes: set[str], edges: dict[str, tuple[str, str]]) -> bool:
    adjacent: dict[str, set[str]] = {n: set() for n in nodes}
    for a, b in edges.values():
        adjacent[a].add(b)
        adjacent[b].add(a)
    start = next(iter(nodes))
    seen, todo = {start}, [start]
    while todo:
        for m in adjacent[todo.pop()] - seen:
            seen.add(m)
            todo.append(m)
    return seen == nodes and all(adjacent[n] for n in nodes)


def grid_building(
    n_corridors: int,
    rng: np.random.Generator,
    length_range_m: tuple[int, int] = (10, 50),
    door_share: float = 0.2,
    sketch_error: float | None = None,
    name: str = "grid",
) -> GeneratedBuilding:
    """A grid building with exactly `n_corridors` corridors, lengths in `length_range_m`.

    With `sketch_error`, nodes carry sketch coordinates off the truth by that share of
    each spacing (a person's rough floor plan); without, the map is topology only.
    """
    side = 2
    while 2 * side * (side - 1) < n_corridors:
        side += 1
    lo, hi = length_range_m
    dx = rng.integers(lo, hi + 1, side - 1)
    dy = rng.integers(lo, hi + 1, side - 1)
    xs, ys = np.concatenate([[0], np.cumsum(dx)]), np.concatenate([[0], np.cumsum(dy)])
    node = lambda i, j: f"N{i}_{j}"
    edges: dict[str, tuple[str, str]] = {}
    kind: dict[str, tuple[str, int]] = {}
    for j in range(side):
        for i in range(side - 1):
            name_ = f"h{i}_{j}"
            edges[name_] = (node(i, j), node(i + 1, j))
            kind[name_] = ("E", i)
    for i in range(side):
        for j in range(side - 1):
            name_ = f"v{i}_{j}"
            edges[name_] = (node(i, j), node(i, j + 1))
            kind[name_] = ("N", j)
    nodes = {n for e in edges.values() for n in e}
    order = list(edges)
    rng.shuffle(order)
    for corridor in order:
        if len(edges) <= n_corridors:
            break
        kept = {k: v for k, v in edges.items() if k != corridor}
        if _connected(nodes, kept):
            edges = kept
    if len(edges) != n_corridors:
        msg = f"could not leave exactly {n_corridors} corridors on a {side}x{side} grid"
        raise ValueError(msg)

    truth: dict[str, int] = {}
    corridors: dict[str, dict] = {}
    groups: dict[tuple[str, int], list[str]] = {}
    for corridor in sorted(edges):
        a, b = edges[corridor]
        heading, span = kind[corridor]
        truth[corridor] = int(dx[span] if heading == "E" else dy[span])
        corridors[corridor] = {"from": a, "to": b, "heading": heading}
        groups.setdefault((heading, span), []).append(corridor)
    used = sorted({n for e in edges.values() for n in e})
    sides = {n: set() for n in used}
    for a, b in edges.values():
        heading = "E" if a.split("_")[1] == b.split("_")[1] else "N"
        sides[a].add(heading)
        sides[b].add("W" if heading == "E" else "S")
    spec_nodes: dict[str, dict] = {}
    for n in used:
        entry: dict = {}
        free = [s for s in "NESW" if s not in sides[n]]
        if free and rng.random() < door_share:
            entry["openings"] = [str(rng.choice(free))]
        if sketch_error is not None:
            i, j = (int(v) for v in n[1:].split("_"))
            jitter = rng.normal(0.0, sketch_error, 2) * np.array([np.mean(dx), np.mean(dy)])
            entry["xy"] = [round(float(xs[i] + jitter[0]), 1), round(float(ys[j] + jitter[1]), 1)]
        spec_nodes[n] = entry
    spec = {
        "name": name,
        "nodes": spec_nodes,
        "corridors": corridors,
        "equal_length": [members for members in groups.values() if len(members) > 1],
    }
    return GeneratedBuilding(spec, truth, parse_map(spec, source=f"<{name}>"))
