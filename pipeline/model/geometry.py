"""The map's geometry: every cycle of straight, axis-aligned corridors closes.

Going round a loop of the map, the metres driven east equal those driven west, and north
equal south. These are linear equations over the corridors' lengths, far more than the
paper's `equal_length` groups: a rectangle's opposite sides are equal, a grid's rows add up.
They follow from the map alone (its headings), with no help from the user.

Each independent cycle of the corridor graph (a fundamental cycle of a spanning forest)
gives one equation per axis: the sum over its corridors of the signed length along that
axis is zero. Written over the length groups (a group's corridors share one length), the
equations form a matrix `A` with `A @ lengths == 0` for every geometrically consistent
assignment; rows that other rows imply are dropped, so its rows are independent.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp

from pipeline.errors import ModelError
from pipeline.model.topomap import Heading, TopoMap

__all__ = ["LoopConstraints", "loop_constraints"]

_AXIS_OF = {Heading.N: ("y", 1), Heading.S: ("y", -1), Heading.E: ("x", 1), Heading.W: ("x", -1)}


@dataclass(frozen=True)
class LoopConstraints:
    """Linear equations `matrix @ lengths == 0` over the map's length groups.

    groups: the column order (group names); members: each group's corridors; matrix:
    shape (K, G), integer coefficients; axes: per row, "x" (east-west) or "y"
    (north-south); cycles: per row, the corridors of the cycle it came from, in order round
    the loop. Lengths are given per group, or per corridor (any member stands for its group).
    """

    groups: tuple[str, ...]
    members: tuple[tuple[str, ...], ...]
    matrix: np.ndarray
    axes: tuple[str, ...]
    cycles: tuple[tuple[str, ...], ...]

    @property
    def n_constraints(self) -> int:
        return int(self.matrix.shape[0])

    def vector(self, lengths: Mapping[str, float]) -> np.ndarray:
        """Group lengths as a vector in column order, shape (G,)."""
        out = np.empty(len(self.groups))
        for i, (group, corridors) in enumerate(zip(self.groups, self.members)):
            name = next((n for n in (group, *corridors) if n in lengths), None)
            if name is None:
                msg = f"no length for group {group!r}"
                raise ModelError(msg)
            out[i] = float(lengths[name])
        return out

    def residuals(self, lengths: Mapping[str, float]) -> np.ndarray:
        """How far each loop is from closing, metres, shape (K,)."""
        return self.matrix @ self.vector(lengths)

    def satisfied(self, lengths: Mapping[str, float], tol_m: float = 1e-9) -> bool:
        """Whether every loop closes within `tol_m`."""
        return bool(np.all(np.abs(self.residuals(lengths)) <= tol_m))

    def _per_group(self, values: Mapping[str, float], default: float) -> np.ndarray:
        out = np.full(len(self.groups), default)
        for i, (group, corridors) in enumerate(zip(self.groups, self.members)):
            name = next((n for n in (group, *corridors) if n in values), None)
            if name is not None:
                out[i] = float(values[name])
        return out

    def nearest(
        self,
        lengths: Mapping[str, float],
        weights: Mapping[str, float] | None = None,
        bounds: Mapping[str, tuple[int, int]] | None = None,
    ) -> dict[str, int] | None:
        """The whole-metre lengths that close every loop and are nearest to `lengths`.

        Nearest in the weighted L1 sense (sum of weight x |difference|), within `bounds`
        per group (default 1 m up to twice the largest wanted length); None when no
        assignment within the bounds closes every loop.
        """
        target = self.vector(lengths)
        g = len(self.groups)
        w = np.ones(g) if weights is None else self._per_group(weights, 1.0)
        top = max(2.0 * float(target.max(initial=1.0)), 2.0)
        lo = np.ones(g)
        hi = np.full(g, np.ceil(top))
        for i, (group, corridors) in enumerate(zip(self.groups, self.members)):
            for name in (group, *corridors):
                if bounds and name in bounds:
                    lo[i], hi[i] = bounds[name]
                    break
        # Variables: lengths l (integer), then deviations e >= |l - target| (continuous).
        cost = np.concatenate([np.zeros(g), w])
        eye = np.eye(g)
        rows = [
            LinearConstraint(np.hstack([eye, -eye]), -np.inf, target),  # l - e <= t
            LinearConstraint(np.hstack([-eye, -eye]), -np.inf, -target),  # -l - e <= -t
        ]
        if self.n_constraints:
            a = np.hstack([self.matrix, np.zeros((self.n_constraints, g))])
            rows.append(LinearConstraint(a, 0.0, 0.0))
        result = milp(
            cost,
            constraints=rows,
            integrality=np.concatenate([np.ones(g), np.zeros(g)]),
            bounds=Bounds(np.concatenate([lo, np.zeros(g)]), np.concatenate([hi, np.full(g, np.inf)])),
        )
        if not result.success:
            return None
        return {name: int(round(v)) for name, v in zip(self.groups, result.x[:g])}


def _fundamental_cycles(topomap: TopoMap) -> list[list[tuple[str, int]]]:
    """One cycle per corridor outside a spanning forest: (corridor, +1 along its heading or
    -1 against it) in order round the loop."""
    parent: dict[str, tuple[str, str, int] | None] = {}  # node -> (parent node, corridor, sign)
    depth: dict[str, int] = {}
    tree: set[str] = set()
    adjacency: dict[str, list[tuple[str, str, int]]] = {n: [] for n in topomap.nodes}
    for c in topomap.corridors.values():
        adjacency[c.start].append((c.end, c.name, 1))
        adjacency[c.end].append((c.start, c.name, -1))
    for root in topomap.nodes:
        if root in parent:
            continue
        parent[root], depth[root] = None, 0
        stack = [root]
        while stack:
            node = stack.pop()
            for other, corridor, sign in adjacency[node]:
                if other not in parent:
                    parent[other], depth[other] = (node, corridor, sign), depth[node] + 1
                    tree.add(corridor)
                    stack.append(other)

    def path_up(node: str, stop: str) -> list[tuple[str, int]]:
        """Corridors from `node` up to its ancestor `stop`, signed in the upward direction."""
        out = []
        while node != stop:
            above, corridor, sign = parent[node]  # type: ignore[misc]
            out.append((corridor, -sign))  # the tree edge was walked above -> node
            node = above
        return out

    def ancestor(a: str, b: str) -> str:
        while depth[a] > depth[b]:
            a = parent[a][0]  # type: ignore[index]
        while depth[b] > depth[a]:
            b = parent[b][0]  # type: ignore[index]
        while a != b:
            a, b = parent[a][0], parent[b][0]  # type: ignore[index]
        return a

    cycles = []
    for c in topomap.corridors.values():
        if c.name in tree:
            continue
        top = ancestor(c.start, c.end)
        # start -(c)-> end -up-> top -down-> start
        down = [(name, -sign) for name, sign in reversed(path_up(c.start, top))]
        cycles.append([(c.name, 1), *path_up(c.end, top), *down])
    return cycles


def _independent_rows(rows: list[np.ndarray]) -> list[int]:
    """Indices of a maximal linearly independent subset of `rows`, in order."""
    kept: list[int] = []
    basis = np.zeros((0, rows[0].size)) if rows else np.zeros((0, 0))
    for i, row in enumerate(rows):
        trial = np.vstack([basis, row])
        if np.linalg.matrix_rank(trial) > basis.shape[0]:
            kept.append(i)
            basis = trial
    return kept


def loop_constraints(topomap: TopoMap) -> LoopConstraints:
    """Every loop of the map closes east-west and north-south: the independent equations
    over its length groups (none for a tree)."""
    groups = tuple(g.name for g in topomap.groups)
    column = {corridor: groups.index(g.name) for g in topomap.groups for corridor in g.corridors}
    rows: list[np.ndarray] = []
    axes: list[str] = []
    cycles: list[tuple[str, ...]] = []
    for cycle in _fundamental_cycles(topomap):
        for axis in ("x", "y"):
            row = np.zeros(len(groups))
            for corridor, sign in cycle:
                along, direction = _AXIS_OF[topomap.corridors[corridor].heading]
                if along == axis:
                    row[column[corridor]] += sign * direction
            if np.any(row):
                rows.append(row)
                axes.append(axis)
                cycles.append(tuple(name for name, _ in cycle))
    keep = _independent_rows(rows)
    matrix = np.array([rows[i] for i in keep], dtype=np.int64).reshape(len(keep), len(groups))
    return LoopConstraints(
        groups=groups,
        members=tuple(tuple(g.corridors) for g in topomap.groups),
        matrix=matrix,
        axes=tuple(axes[i] for i in keep),
        cycles=tuple(cycles[i] for i in keep),
    )
