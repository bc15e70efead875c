"""The POMDP compiler: a topological map and length bounds -> states and sparse transitions.

Paper sections 3 and 5. A state is a location (a node, or a 1 m cell of a corridor) and one
of four compass orientations, numbered `4 * location + heading`. A corridor with lengths
[lmin, lmax] is a set of parallel chains sharing their end nodes: chain l has l - 1 interior
cells, so exactly l forward actions carry the robot from one end node to the other. Forward
out of a node branches into the chains by the group's length distribution p_c(l); a robot
that turns around inside a chain stays on it. When the bounds are open-ended, one cell of
the longest chain has a self-transition of probability Q for travel in either direction, so
p_c(l) = p_c(lmax-chain) (1 - Q) Q^(l - lmax) for every l >= lmax.

Every transition's probability is a product of tied parameters: an actuator parameter
p(outcome | action) (the robot may end in any of the three unintended orientations), for a
branch out of a node a length parameter p_c(l), and for the looping cell a fixed Q or 1 - Q.
The transitions record those indices, so that Baum-Welch can pool expected counts by them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pipeline.model import (
    N_ACTIONS,
    N_CLASSES,
    N_OUTCOMES,
    Action,
    LengthBounds,
    ModelParams,
    SensorClass,
)
from pipeline.topomap import Heading, TopoMap

__all__ = ["Locations", "Transitions", "Pomdp", "compile_pomdp", "N_COMBOS"]

N_COMBOS = N_CLASSES**3
"""Number of (front, left, right) true-class triples a state can have."""


@dataclass(frozen=True)
class Locations:
    """One row per location (a node, or a corridor cell of one chain). Shapes (L,).

    node: node index, or -1 for a corridor cell.
    corridor: corridor index, or -1 for a node.
    length_m: the chain's length (0 for a node).
    position_m: metres from the corridor's `from` node along the chain (0 for a node).
    side_class: true SensorClass on each compass side, shape (L, 4).
    """

    node: np.ndarray
    corridor: np.ndarray
    length_m: np.ndarray
    position_m: np.ndarray
    side_class: np.ndarray

    def __len__(self) -> int:
        return len(self.node)


@dataclass(frozen=True)
class Transitions:
    """Every action's transitions as one CSR matrix over rows `action * S + state`.

    row_ptr: shape (N_ACTIONS * S + 1,), int64.
    dst: successor state per transition, shape (nnz,), uint32.
    actuator_index: flat index `action * N_OUTCOMES + outcome`, shape (nnz,).
    length_index: index into the flat length parameters, or -1, shape (nnz,).
    fixed: constant factor (Q, 1 - Q or 1), shape (nnz,).
    """

    row_ptr: np.ndarray
    dst: np.ndarray
    actuator_index: np.ndarray
    length_index: np.ndarray
    fixed: np.ndarray

    @property
    def nnz(self) -> int:
        return len(self.dst)

    def src(self, n_states: int) -> np.ndarray:
        """Source state per transition, shape (nnz,)."""
        rows = np.repeat(np.arange(len(self.row_ptr) - 1), np.diff(self.row_ptr))
        return rows % n_states

    def action(self, n_states: int) -> np.ndarray:
        """Action per transition, shape (nnz,)."""
        rows = np.repeat(np.arange(len(self.row_ptr) - 1), np.diff(self.row_ptr))
        return rows // n_states


@dataclass(frozen=True)
class Pomdp:
    """A compiled POMDP: structure only; probabilities come from `ModelParams`."""

    topomap: TopoMap
    bounds: Mapping[str, LengthBounds]
    q: float
    locations: Locations
    heading: np.ndarray
    """Orientation per state, shape (S,)."""
    combo: np.ndarray
    """True-class triple per state, `front * 9 + left * 3 + right`, shape (S,), uint8."""
    transitions: Transitions
    length_offset: Mapping[str, int]
    """Where each group's chain probabilities start in the flat length vector."""

    @property
    def n_states(self) -> int:
        return len(self.heading)

    @property
    def n_transitions(self) -> int:
        return self.transitions.nnz

    @property
    def n_length_params(self) -> int:
        return sum(b.n_chains for b in self.bounds.values())

    @property
    def location(self) -> np.ndarray:
        """Location per state, shape (S,)."""
        return np.arange(self.n_states) // 4

    def flat_lengths(self, params: ModelParams) -> np.ndarray:
        """The length parameters as one vector, in `length_offset` order."""
        out = np.empty(self.n_length_params)
        for group, offset in self.length_offset.items():
            pmf = np.asarray(params.lengths[group], dtype=float)
            if pmf.shape != (self.bounds[group].n_chains,):
                msg = (
                    f"group {group}: {pmf.shape[0]} length probabilities for "
                    f"{self.bounds[group].n_chains} chains"
                )
                raise ValueError(msg)
            out[offset : offset + len(pmf)] = pmf
        return out

    def unflatten_lengths(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        return {
            g: np.array(flat[o : o + self.bounds[g].n_chains]) for g, o in self.length_offset.items()
        }

    def transition_values(self, params: ModelParams) -> np.ndarray:
        """Probability of every transition under `params`, shape (nnz,)."""
        t = self.transitions
        values = params.actuator.reshape(-1)[t.actuator_index] * t.fixed
        has_length = t.length_index >= 0
        values[has_length] *= self.flat_lengths(params)[t.length_index[has_length]]
        return values

    def state_classes(self) -> np.ndarray:
        """True class per state and sensor, shape (S, 3)."""
        return np.stack([self.combo // 9, (self.combo // 3) % 3, self.combo % 3], axis=1)

    def uniform_belief(self) -> np.ndarray:
        """Equal belief in every state (the start pose is unknown), shape (S,)."""
        return np.full(self.n_states, 1.0 / self.n_states)

    def describe_state(self, state: int) -> str:
        """A readable name, e.g. `J2 facing N` or `c3 (chain 7) at 4 m facing E`."""
        loc = state // 4
        heading = Heading(int(self.heading[state])).name
        node = int(self.locations.node[loc])
        if node >= 0:
            return f"{list(self.topomap.nodes)[node]} facing {heading}"
        corridor = list(self.topomap.corridors)[int(self.locations.corridor[loc])]
        length = int(self.locations.length_m[loc])
        position = int(self.locations.position_m[loc])
        return f"{corridor} (chain {length}) at {position} m facing {heading}"


def looping_cell(length_m: int) -> int:
    """The cell of an open-ended chain that carries the self-transition: its middle."""
    return length_m // 2


def compile_pomdp(
    topomap: TopoMap, bounds: Mapping[str, LengthBounds], q: float = 0.05
) -> Pomdp:
    """Compile the map into a POMDP with the given per-group length bounds.

    `bounds` maps every `LengthGroup.name` to its modelled lengths; `q` is the probability of
    the self-transition of open-ended chains.
    """
    if not 0.0 < q < 1.0:
        msg = f"Q must be in (0, 1), got {q}"
        raise ValueError(msg)
    missing = [g.name for g in topomap.groups if g.name not in bounds]
    if missing:
        msg = f"no length bounds for group(s) {', '.join(missing)}"
        raise ValueError(msg)

    node_index = {name: i for i, name in enumerate(topomap.nodes)}
    corridor_names = list(topomap.corridors)
    length_offset: dict[str, int] = {}
    offset = 0
    for g in topomap.groups:
        length_offset[g.name] = offset
        offset += bounds[g.name].n_chains

    # Locations: nodes first, then every chain's interior cells, 1 m apart.
    loc_node = list(range(len(node_index)))
    loc_corridor = [-1] * len(node_index)
    loc_length = [0] * len(node_index)
    loc_position = [0] * len(node_index)
    chain_start: dict[tuple[int, int], int] = {}
    for ci, name in enumerate(corridor_names):
        b = bounds[topomap.group_of(name).name]
        for length in range(b.lmin, b.lmax + 1):
            chain_start[(ci, length)] = len(loc_node)
            for position in range(1, length):
                loc_node.append(-1)
                loc_corridor.append(ci)
                loc_length.append(length)
                loc_position.append(position)
    n_loc = len(loc_node)

    side_class = np.full((n_loc, 4), SensorClass.WALL, dtype=np.int8)
    for name, node in topomap.nodes.items():
        ni = node_index[name]
        for side in node.openings:
            side_class[ni, side] = SensorClass.DOOR
        for side in topomap.exits(name):
            side_class[ni, side] = SensorClass.CORRIDOR
    for ci, name in enumerate(corridor_names):
        heading = topomap.corridors[name].heading
        cells = np.asarray(loc_corridor) == ci
        side_class[cells, heading] = SensorClass.CORRIDOR
        side_class[cells, heading.opposite] = SensorClass.CORRIDOR

    def cell(ci: int, length: int, position: int) -> int:
        """Location of a chain position; positions 0 and `length` are the end nodes."""
        c = topomap.corridors[corridor_names[ci]]
        if position == 0:
            return node_index[c.start]
        if position == length:
            return node_index[c.end]
        return chain_start[(ci, length)] + position - 1

    # Forward moves between locations: (src location, travel heading, dst location,
    # length parameter index or -1, fixed factor).
    moves: list[tuple[int, int, int, int, float]] = []
    for name, c in topomap.corridors.items():
        ci = corridor_names.index(name)
        g = topomap.group_of(name).name
        b = bounds[g]
        for end, travel, step in ((c.start, c.heading, +1), (c.end, c.heading.opposite, -1)):
            for k, length in enumerate(range(b.lmin, b.lmax + 1)):
                first = cell(ci, length, 1 if step > 0 else length - 1)
                moves.append((node_index[end], travel, first, length_offset[g] + k, 1.0))
        for length in range(b.lmin, b.lmax + 1):
            loops = b.open_ended and length == b.lmax
            for position in range(1, length):
                here = cell(ci, length, position)
                for travel, step in ((c.heading, +1), (c.heading.opposite, -1)):
                    ahead = cell(ci, length, position + step)
                    if loops and position == looping_cell(length):
                        moves.append((here, travel, here, -1, q))
                        moves.append((here, travel, ahead, -1, 1.0 - q))
                    else:
                        moves.append((here, travel, ahead, -1, 1.0))

    outcomes = np.arange(N_OUTCOMES)
    # Turns: every state, every outcome stays in place.
    src_loc = np.repeat(np.arange(n_loc), 4)
    src_heading = np.tile(np.arange(4), n_loc)
    turn_parts = []
    for action in (Action.TURN_LEFT, Action.TURN_RIGHT):
        src = np.repeat(4 * src_loc + src_heading, N_OUTCOMES)
        new_heading = (np.repeat(src_heading, N_OUTCOMES) + np.tile(outcomes, 4 * n_loc)) % 4
        dst = 4 * np.repeat(src_loc, N_OUTCOMES) + new_heading
        act = action * N_OUTCOMES + np.tile(outcomes, 4 * n_loc)
        turn_parts.append((action, src, dst, act, np.full(len(src), -1), np.ones(len(src))))

    m = np.array(moves, dtype=np.float64).reshape(-1, 5)
    m_src, m_head, m_dst = m[:, 0].astype(np.int64), m[:, 1].astype(np.int64), m[:, 2].astype(np.int64)
    m_len, m_fixed = m[:, 3].astype(np.int64), m[:, 4]
    n_moves = len(m)
    fwd_src = np.repeat(4 * m_src + m_head, N_OUTCOMES)
    fwd_out = np.tile(outcomes, n_moves)
    fwd_dst = 4 * np.repeat(m_dst, N_OUTCOMES) + (np.repeat(m_head, N_OUTCOMES) + fwd_out) % 4
    parts = [
        (
            Action.FORWARD,
            fwd_src,
            fwd_dst,
            Action.FORWARD * N_OUTCOMES + fwd_out,
            np.repeat(m_len, N_OUTCOMES),
            np.repeat(m_fixed, N_OUTCOMES),
        ),
        *turn_parts,
    ]

    n_states = 4 * n_loc
    rows = np.concatenate([p[0] * n_states + p[1] for p in parts])
    dst = np.concatenate([p[2] for p in parts])
    act = np.concatenate([p[3] for p in parts])
    lidx = np.concatenate([p[4] for p in parts])
    fixed = np.concatenate([p[5] for p in parts])
    order = np.lexsort((dst, rows))
    counts = np.bincount(rows, minlength=N_ACTIONS * n_states)
    row_ptr = np.zeros(N_ACTIONS * n_states + 1, dtype=np.int64)
    np.cumsum(counts, out=row_ptr[1:])
    transitions = Transitions(
        row_ptr=row_ptr,
        dst=dst[order].astype(np.uint32),
        actuator_index=act[order].astype(np.int32),
        length_index=lidx[order].astype(np.int32),
        fixed=fixed[order].astype(np.float64),
    )

    locations = Locations(
        node=np.asarray(loc_node, dtype=np.int32),
        corridor=np.asarray(loc_corridor, dtype=np.int32),
        length_m=np.asarray(loc_length, dtype=np.int32),
        position_m=np.asarray(loc_position, dtype=np.int32),
        side_class=side_class,
    )
    heading = np.tile(np.arange(4, dtype=np.int8), n_loc)
    state_loc = np.repeat(np.arange(n_loc), 4)
    front = side_class[state_loc, heading]
    left = side_class[state_loc, (heading + 3) % 4]
    right = side_class[state_loc, (heading + 1) % 4]
    combo = (front * 9 + left * 3 + right).astype(np.uint8)
    return Pomdp(
        topomap=topomap,
        bounds=dict(bounds),
        q=q,
        locations=locations,
        heading=heading,
        combo=combo,
        transitions=transitions,
        length_offset=length_offset,
    )
