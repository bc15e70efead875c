"""Where the robot was, step by step, under a learned model: the smoothed posteriors of a
log, summarised per step (most probable place, position and heading, how sure, entropy).

The posteriors come from `pipeline.learn.estep.smooth_blocks`, so a long log needs O(sqrt(T) S)
memory. Steps the map cannot explain (stretches flagged unusable, or steps no state
explains) have no place.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
from scipy import sparse

from pipeline.learn.estep import smooth_blocks
from pipeline.learn.inference import model_arrays
from pipeline.model.params import ModelParams
from pipeline.model.pomdp import Pomdp
from pipeline.tables import make_table, table_schema
from pipeline.model.topomap import Heading
from pipeline.model.traces import Trace

__all__ = ["PlaceIndex", "summarise", "posteriors_table"]


class PlaceIndex:
    """Which place (a node, or a corridor) each state is in, as a sparse one-hot matrix."""

    def __init__(self, pomdp: Pomdp) -> None:
        loc = pomdp.location
        node = pomdp.locations.node[loc]
        corridor = pomdp.locations.corridor[loc]
        n_nodes = len(pomdp.topomap.nodes)
        self.place = np.where(node >= 0, node, n_nodes + corridor).astype(np.int64)
        self.names = [*pomdp.topomap.nodes, *pomdp.topomap.corridors]
        self.kinds = ["node"] * n_nodes + ["corridor"] * len(pomdp.topomap.corridors)
        self.position_m = np.where(node >= 0, np.nan, pomdp.locations.position_m[loc]).astype(float)
        self.heading = pomdp.heading.astype(np.int64)
        n = pomdp.n_states
        self.onehot = sparse.csr_matrix(
            (np.ones(n), (np.arange(n), self.place)), shape=(n, len(self.names))
        )


def summarise(gamma: np.ndarray, index: PlaceIndex) -> dict[str, np.ndarray]:
    """Per step of gamma (shape (b, S)): place, its probability, the most probable state in
    it, that state's probability, and the entropy of the state distribution in bits."""
    mass = np.asarray(gamma @ index.onehot)
    place = np.argmax(mass, axis=1)
    in_place = np.where(index.place[None, :] == place[:, None], gamma, -1.0)
    state = np.argmax(in_place, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(gamma > 0, gamma * np.log2(gamma), 0.0)
    return {
        "place": place,
        "probability": mass[np.arange(len(place)), place],
        "state": state,
        "state_probability": gamma[np.arange(len(state)), state],
        "entropy_bits": -terms.sum(axis=1),
    }


def posteriors_table(
    pomdp: Pomdp, params: ModelParams, traces: list[Trace], run_id: str
) -> pa.Table:
    """The `posteriors` table of some logs (one trace per log) under a learned model."""
    index = PlaceIndex(pomdp)
    arrays = model_arrays(pomdp, params)
    cols: dict[str, list] = {n: [] for n in table_schema("posteriors").names}
    headings = np.array([h.name for h in Heading], dtype=object)
    for trace in traces:
        n = len(trace)
        place = np.full(n, -1)
        probability = np.full(n, np.nan)
        state_probability = np.full(n, np.nan)
        entropy = np.full(n, np.nan)
        state = np.zeros(n, dtype=np.int64)
        for a, b in trace.usable_spans(min_steps=1):

            def keep(first: int, gamma: np.ndarray, offset: int = a) -> None:
                s = summarise(gamma, index)
                rows = slice(offset + first, offset + first + len(gamma))
                place[rows] = s["place"]
                probability[rows] = s["probability"]
                state[rows] = s["state"]
                state_probability[rows] = s["state_probability"]
                entropy[rows] = s["entropy_bits"]

            smooth_blocks(arrays, trace.window(a, b), keep)
        known = place >= 0
        names = np.array([*index.names, None], dtype=object)
        kinds = np.array([*index.kinds, None], dtype=object)
        cols["run_id"] += [run_id] * n
        cols["log_id"] += [trace.name] * n
        cols["step"] += list(range(n))
        cols["t_ns"] += trace.t_ns.tolist()
        cols["kind"] += kinds[np.where(known, place, -1)].tolist()
        cols["place"] += names[np.where(known, place, -1)].tolist()
        pos = index.position_m[state]
        cols["position_m"] += [float(p) if k and np.isfinite(p) else None for k, p in zip(known, pos)]
        cols["heading"] += [h if k else None for k, h in zip(known, headings[index.heading[state]])]
        cols["probability"] += [float(p) if k else None for k, p in zip(known, probability)]
        cols["state_probability"] += [float(p) if k else None for k, p in zip(known, state_probability)]
        cols["entropy_bits"] += [float(e) if k else None for k, e in zip(known, entropy)]
        cols["usable"] += trace.usable.tolist()
    return make_table("posteriors", cols)
