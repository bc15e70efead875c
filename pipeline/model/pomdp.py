"""The POMDP compiler: a topological map and length bounds -> states and sparse transitions.

Paper sections 3 and 5. A state is a location (a node, or a 1 m cell of a corridor) and one
of four compass orientations, numbered `4 * location + heading`. Two corridor models:

- `parallel` (the paper's): a corridor with lengths [lmin, lmax] is a set of parallel
  chains sharing their end nodes: chain l has l - 1 interior cells, so exactly l forward
  actions carry the robot from one end node to the other. Forward out of a node branches
  into the chains by the group's length distribution p_c(l); a robot that turns around
  inside a chain stays on it. When the bounds are open-ended, one cell of the longest
  chain has a self-transition of probability Q for travel in either direction, so
  p_c(l) = p_c(lmax-chain) (1 - Q) Q^(l - lmax) for every l >= lmax. 4 sum_l (l - 1)
  states per corridor: quadratic in lmax - lmin.
- `linear` (after Simmons and Koenig 1995, which the paper cites for it): one chain of
  lmax - 1 cells, numbered by their distance from the corridor's `from` node. Towards
  `to`, the robot in cell i (the `from` node is cell 0) leaves for the `to` node with
  the hazard h(i + 1) = p(i + 1) / P(l >= i + 1) and goes on to cell i + 1 otherwise;
  in the last cell an open-ended group stays with Q and leaves with 1 - Q (the same
  geometric tail), a closed one leaves. Towards `from`, forward out of the `to` node
  enters cell l - 1 with p(l), from where the robot drives one cell a step to `from`.
  Either way exactly l forward actions cross the corridor with probability p(l), but a
  robot that turns around inside the chain forgets the length it entered on: the price
  of 4 (lmax - 1) states per corridor, linear in lmax.

Every transition's probability is a product of tied parameters: an actuator parameter
p(outcome | action) (the robot may end in any of the three unintended orientations), for a
branch out of a node a length parameter p_c(l), for a move of the linear chain towards
`to` the hazard h(l) or 1 - h(l) of a length, and for a looping cell a fixed Q or 1 - Q.
The transitions record those indices, so that Baum-Welch can pool expected counts by them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipeline.model.params import (
    N_ACTIONS,
    N_CLASSES,
    N_OUTCOMES,
    Action,
    LengthBounds,
    ModelParams,
    SensorClass,
)
from pipeline.errors import ModelError
from pipeline.model.topomap import Corridor, Heading, TopoMap
from pipeline.settings import DEFAULT_Q, CorridorModel

__all__ = [
    "Locations",
    "Transitions",
    "Pomdp",
    "compile_pomdp",
    "state_combos",
    "length_hazards",
    "lengths_from_hazards",
    "N_COMBOS",
    "CORRIDOR_MODELS",
    "PomdpSize",
    "estimate_pomdp_size",
    "require_fits",
]

N_COMBOS = N_CLASSES**3
"""Number of (front, left, right) true-class triples a state can have."""

CORRIDOR_MODELS = tuple(CorridorModel)
"""How a corridor's length uncertainty is modelled (see the module docstring)."""


@dataclass(frozen=True)
class Locations:
    """One row per location (a node, or a corridor cell of one chain). Shapes (L,).

    node: node index, or -1 for a corridor cell.
    corridor: corridor index, or -1 for a node.
    length_m: the chain's length (0 for a node; lmax for the linear model's one chain).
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
    hazard_index: index into the flat length parameters of the length l whose hazard
        h(l) = p(l) / P(length >= l) the transition uses, or -1, shape (nnz,). Only the
        linear corridor model has hazards.
    hazard_leave: True where the factor is h(l) (leave the chain for its end node),
        False where it is 1 - h(l) (go on), shape (nnz,), bool.
    """

    row_ptr: np.ndarray
    dst: np.ndarray
    actuator_index: np.ndarray
    length_index: np.ndarray
    fixed: np.ndarray
    hazard_index: np.ndarray
    hazard_leave: np.ndarray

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
    corridor_model: str = "parallel"
    """`parallel` or `linear` (see the module docstring)."""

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
        flat = self.flat_lengths(params)
        has_length = t.length_index >= 0
        values[has_length] *= flat[t.length_index[has_length]]
        has_hazard = t.hazard_index >= 0
        if has_hazard.any():
            leave, go_on = np.empty_like(flat), np.empty_like(flat)
            for group, offset in self.length_offset.items():
                part = slice(offset, offset + self.bounds[group].n_chains)
                leave[part], go_on[part] = length_hazards(flat[part])
            index = t.hazard_index[has_hazard]
            values[has_hazard] *= np.where(t.hazard_leave[has_hazard], leave[index], go_on[index])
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
        chain = "" if self.corridor_model == "linear" else f" (chain {length})"
        return f"{corridor}{chain} at {position} m facing {heading}"


def length_hazards(pmf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per chain l: the hazard h(l) = p(l) / P(length >= l) and 1 - h(l), as
    P(length > l) / P(length >= l). Where no mass is left (P(length >= l) = 0) the robot
    leaves: h = 1. The last chain's hazard is 1. Shapes (n_chains,)."""
    pmf = np.asarray(pmf, dtype=float)
    at_least = np.cumsum(pmf[::-1])[::-1]
    beyond = np.append(at_least[1:], 0.0)
    some = at_least > 0
    leave = np.divide(pmf, at_least, out=np.ones_like(pmf), where=some)
    go_on = np.divide(beyond, at_least, out=np.zeros_like(pmf), where=some)
    return leave, go_on


def lengths_from_hazards(hazard: np.ndarray) -> np.ndarray:
    """The length distribution p(l) = h(l) prod_{k < l} (1 - h(k)) of per-chain hazards,
    shape (n_chains,); the last hazard is taken as 1, so that it sums to one."""
    hazard = np.asarray(hazard, dtype=float).copy()
    hazard[-1] = 1.0
    reached = np.concatenate([[1.0], np.cumprod(1.0 - hazard[:-1])])
    return hazard * reached


def looping_cell(length_m: int) -> int:
    """The cell of an open-ended parallel chain that carries the self-transition: its middle."""
    return length_m // 2


class _Move(NamedTuple):
    """A forward move between locations, before it is spread over the actuator outcomes."""

    src: int
    travel: int
    """The heading the robot drives in (and faces on arrival, when it goes straight)."""
    dst: int
    length: int = -1
    fixed: float = 1.0
    hazard: int = -1
    leave: bool = False


def _looping(onwards: _Move, q: float) -> list[_Move]:
    """A looping cell's moves: stay with Q, else make the move `onwards` (times 1 - Q)."""
    return [
        _Move(onwards.src, onwards.travel, onwards.src, fixed=q),
        onwards._replace(fixed=(1.0 - q) * onwards.fixed),
    ]


@dataclass
class _LocationTable:
    """Locations as they are laid out: the nodes, then every corridor's cells."""

    node: list[int]
    corridor: list[int]
    length_m: list[int]
    position_m: list[int]

    @classmethod
    def of_nodes(cls, n_nodes: int) -> _LocationTable:
        return cls(list(range(n_nodes)), [-1] * n_nodes, [0] * n_nodes, [0] * n_nodes)

    def add_cells(self, corridor: int, length_m: int, positions: range) -> int:
        """Append one cell per position of a chain; the location of the first."""
        first = len(self.node)
        self.node.extend([-1] * len(positions))
        self.corridor.extend([corridor] * len(positions))
        self.length_m.extend([length_m] * len(positions))
        self.position_m.extend(positions)
        return first


_MOVE_FIELDS = len(_Move._fields)


def _move_rows(src: np.ndarray, travel: np.ndarray, dst: np.ndarray, length: np.ndarray | int = -1,
               fixed: np.ndarray | float = 1.0) -> np.ndarray:
    """Moves as rows of `_Move`'s fields (no hazard, not leaving), shape (n, 7)."""
    rows = np.empty((len(src), _MOVE_FIELDS))
    rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4] = src, travel, dst, length, fixed
    rows[:, 5], rows[:, 6] = -1, 0
    return rows


def _parallel_chains(
    ci: int, c: Corridor, b: LengthBounds, param: int, q: float, ends: tuple[int, int],
    table: _LocationTable,
) -> np.ndarray:
    """One chain per length l, of l - 1 cells between the shared end nodes `ends`; forward
    out of an end branches into chain l with the length parameter `param + l - lmin`.
    The moves as `_move_rows`, in the order: out of each end into every chain, then
    each chain's cells, position by position, both ways (a looping cell's stay first)."""
    lengths = np.arange(b.lmin, b.lmax + 1)
    starts = np.array([table.add_cells(ci, int(length), range(1, int(length))) for length in lengths])
    ahead, back = int(c.heading), int(c.heading.opposite)
    # out of `from` into position 1 of each chain (the `to` node for a 1 m chain), and out
    # of `to` into position l - 1 (the `from` node for a 1 m chain)
    into_first = np.where(lengths == 1, ends[1], starts)
    into_last = np.where(lengths == 1, ends[0], starts + lengths - 2)
    params = param + np.arange(len(lengths))
    blocks = [
        _move_rows(np.full(len(lengths), ends[0]), np.full(len(lengths), ahead), into_first, params),
        _move_rows(np.full(len(lengths), ends[1]), np.full(len(lengths), back), into_last, params),
    ]
    # every chain's cells, chain by chain, position by position, both ways
    cells = np.maximum(lengths - 1, 0)
    chain = np.repeat(np.arange(len(lengths)), cells)
    position = np.arange(len(chain)) - np.repeat(np.cumsum(cells) - cells, cells) + 1
    length = lengths[chain]
    here = starts[chain] + position - 1
    src = np.repeat(here, 2)
    travel = np.tile([ahead, back], len(here))
    dst = np.stack([np.where(position + 1 == length, ends[1], here + 1),
                    np.where(position == 1, ends[0], here - 1)], axis=1).ravel()
    if b.open_ended and b.lmax >= 2:  # the longest chain's looping cell: stay with Q, else move on
        k = 2 * (len(chain) - (b.lmax - 1) + looping_cell(b.lmax) - 1)
        fixed = np.ones(len(src))
        fixed[k : k + 2] = 1.0 - q
        stays = _move_rows(src[k : k + 2], travel[k : k + 2], src[k : k + 2], fixed=q)
        moves = _move_rows(src, travel, dst, fixed=fixed)
        blocks += [moves[:k], stays[:1], moves[k : k + 1], stays[1:], moves[k + 1 :]]
    else:
        blocks.append(_move_rows(src, travel, dst))
    return np.concatenate(blocks)


def _linear_chain(
    ci: int, c: Corridor, b: LengthBounds, param: int, q: float, ends: tuple[int, int],
    table: _LocationTable,
) -> list[_Move]:
    """One chain of lmax - 1 cells, position i at i metres from the `from` node (position 0);
    towards `to` the robot leaves at position l - 1 with the hazard h(l), towards `from` it
    enters at position l - 1 with p(l) (length parameter `param + l - lmin`)."""
    first_cell = table.add_cells(ci, b.lmax, range(1, b.lmax))

    def cell(position: int) -> int:
        return ends[0] if position == 0 else first_cell + position - 1

    towards_to, towards_from = int(c.heading), int(c.heading.opposite)
    moves = []
    for position in range(b.lmax):
        here, length = cell(position), position + 1  # leaving now makes `length` metres
        if length < b.lmin:
            moves.append(_Move(here, towards_to, cell(position + 1)))
            continue
        hazard = param + length - b.lmin
        leave = _Move(here, towards_to, ends[1], hazard=hazard, leave=True)
        if length < b.lmax:
            moves += [leave, _Move(here, towards_to, cell(position + 1), hazard=hazard, leave=False)]
        else:
            moves += _looping(leave, q) if b.open_ended else [leave]
    for k, length in enumerate(range(b.lmin, b.lmax + 1)):
        moves.append(_Move(ends[1], towards_from, cell(length - 1), length=param + k))
    for position in range(1, b.lmax):
        move = _Move(cell(position), towards_from, cell(position - 1))
        moves += _looping(move, q) if b.open_ended and position == b.lmax - 1 else [move]
    return moves


COMPILE_BYTES_PER_TRANSITION = 160
"""Peak memory of `compile_pomdp`, per transition: its moves as Python tuples, the COO
arrays and their sort (measured: 158 bytes on hallways of 100 and 400 corridors)."""


@dataclass(frozen=True)
class PomdpSize:
    """What `compile_pomdp` would build, counted without building it."""

    n_states: int
    n_transitions: int

    @property
    def compile_bytes(self) -> int:
        return COMPILE_BYTES_PER_TRANSITION * self.n_transitions


def estimate_pomdp_size(
    topomap: TopoMap, bounds: Mapping[str, LengthBounds], corridor_model: str = "parallel"
) -> PomdpSize:
    """States and transitions of the compiled model, by counting (linear in the corridors):
    4 headings a location; 3 actions x 4 outcomes of turns a state, 4 outcomes a move."""
    locations = len(topomap.nodes)
    moves = 0
    for name in topomap.corridors:
        b = bounds[topomap.group_of(name).name]
        loops = 1 if b.open_ended else 0
        if corridor_model == "linear":
            locations += b.lmax - 1
            moves += (b.lmin - 1) + 2 * (b.lmax - b.lmin) + 1 + loops  # towards `to`
            moves += b.n_chains + (b.lmax - 1) + loops  # towards `from`
        else:
            cells = (b.lmin + b.lmax) * b.n_chains // 2 - b.n_chains  # sum of l - 1
            locations += cells
            moves += 2 * b.n_chains + 2 * cells + 2 * loops
    n_states = 4 * locations
    return PomdpSize(n_states, 2 * N_OUTCOMES * n_states + N_OUTCOMES * moves)


def require_fits(size: PomdpSize, memory_mb: float, source: str = "the map") -> None:
    """ModelError, with the figures, if compiling a model of `size` needs more than `memory_mb`."""
    if size.compile_bytes > memory_mb * 2**20:
        msg = (
            f"{source}: its model would have {size.n_states:,} states and {size.n_transitions:,} transitions; "
            f"compiling it needs about {size.compile_bytes / 2**20:,.0f} MiB, more than --memory-mb {memory_mb:g} "
            "(give more memory, a --max-m cap, or tighter min_m/max_m in the map)"
        )
        raise ModelError(msg)


def state_combos(side_class: np.ndarray) -> np.ndarray:
    """Each state's (front, left, right) true classes as one combo index, shape (4 L,),
    uint8: the locations' side classes (shape (L, 4)) seen from each of the 4 headings."""
    heading = np.tile(np.arange(4, dtype=np.int8), len(side_class))
    loc = np.repeat(np.arange(len(side_class)), 4)
    front = side_class[loc, heading]
    left = side_class[loc, (heading + 3) % 4]
    right = side_class[loc, (heading + 1) % 4]
    return (front * 9 + left * 3 + right).astype(np.uint8)


def compile_pomdp(
    topomap: TopoMap,
    bounds: Mapping[str, LengthBounds],
    q: float = DEFAULT_Q,
    corridor_model: str = CorridorModel.PARALLEL,
) -> Pomdp:
    """Compile the map into a POMDP with the given per-group length bounds.

    `bounds` maps every `LengthGroup.name` to its modelled lengths; `q` is the probability of
    the self-transition of open-ended chains; `corridor_model` is `parallel` (a chain per
    length) or `linear` (one chain of lmax - 1 cells per corridor).
    """
    if not 0.0 < q < 1.0:
        msg = f"Q must be in (0, 1), got {q}"
        raise ValueError(msg)
    if corridor_model not in CORRIDOR_MODELS:
        msg = f"unknown corridor model {corridor_model!r} (use {' or '.join(CORRIDOR_MODELS)})"
        raise ValueError(msg)
    missing = [g.name for g in topomap.groups if g.name not in bounds]
    if missing:
        msg = f"no length bounds for group(s) {', '.join(missing)}"
        raise ValueError(msg)

    node_index = {name: i for i, name in enumerate(topomap.nodes)}
    length_offset: dict[str, int] = {}
    offset = 0
    for g in topomap.groups:
        length_offset[g.name] = offset
        offset += bounds[g.name].n_chains

    # Locations: nodes first, then every corridor's cells, 1 m apart; forward moves.
    table = _LocationTable.of_nodes(len(node_index))
    chains = _linear_chain if corridor_model == "linear" else _parallel_chains
    blocks: list[np.ndarray] = []
    for ci, (name, c) in enumerate(topomap.corridors.items()):
        g = topomap.group_of(name).name
        ends = (node_index[c.start], node_index[c.end])
        moves = chains(ci, c, bounds[g], length_offset[g], q, ends, table)
        blocks.append(moves if isinstance(moves, np.ndarray) else np.array(moves, dtype=np.float64).reshape(-1, _MOVE_FIELDS))
    n_loc = len(table.node)
    loc_corridor = np.asarray(table.corridor)

    side_class = np.full((n_loc, 4), SensorClass.WALL, dtype=np.int8)
    for name, node in topomap.nodes.items():
        ni = node_index[name]
        for side in node.openings:
            side_class[ni, side] = SensorClass.DOOR
        for side in topomap.exits(name):
            side_class[ni, side] = SensorClass.CORRIDOR
    for ci, c in enumerate(topomap.corridors.values()):
        cells = loc_corridor == ci
        side_class[cells, c.heading] = SensorClass.CORRIDOR
        side_class[cells, c.heading.opposite] = SensorClass.CORRIDOR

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
        none = np.full(len(src), -1)
        turn_parts.append(
            (action, src, dst, act, none, np.ones(len(src)), none, np.zeros(len(src), dtype=bool))
        )

    m = np.concatenate(blocks) if blocks else np.empty((0, _MOVE_FIELDS))
    m_src, m_head, m_dst = m[:, 0].astype(np.int64), m[:, 1].astype(np.int64), m[:, 2].astype(np.int64)
    m_len, m_fixed = m[:, 3].astype(np.int64), m[:, 4]
    m_hazard, m_leave = m[:, 5].astype(np.int64), m[:, 6].astype(bool)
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
            np.repeat(m_hazard, N_OUTCOMES),
            np.repeat(m_leave, N_OUTCOMES),
        ),
        *turn_parts,
    ]

    n_states = 4 * n_loc
    rows = np.concatenate([p[0] * n_states + p[1] for p in parts])
    dst, act, lidx, fixed, hidx, leave = (
        np.concatenate([p[k] for p in parts]) for k in range(2, 8)
    )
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
        hazard_index=hidx[order].astype(np.int32),
        hazard_leave=leave[order].astype(bool),
    )

    locations = Locations(
        node=np.asarray(table.node, dtype=np.int32),
        corridor=loc_corridor.astype(np.int32),
        length_m=np.asarray(table.length_m, dtype=np.int32),
        position_m=np.asarray(table.position_m, dtype=np.int32),
        side_class=side_class,
    )
    heading = np.tile(np.arange(4, dtype=np.int8), n_loc)
    combo = state_combos(side_class)
    return Pomdp(
        topomap=topomap,
        bounds=dict(bounds),
        q=q,
        locations=locations,
        heading=heading,
        combo=combo,
        transitions=transitions,
        length_offset=length_offset,
        corridor_model=corridor_model,
    )
