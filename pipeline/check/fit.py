"""Goodness of fit: does the learned model explain its logs as well as its own samples?

A model learned against another building's map still explains its logs somehow: EM makes
the sensors noisier, spreads the corridor lengths and makes the actions unreliable until
it does, and its own samples, drawn from that noisier model, are then no better explained
than the logs (measured: the log-likelihood per step separates nothing). What its samples
do not share is the need for the spread: on a map that fits, every pass of a corridor
takes one length and the robot does what it reports; on another building's map the logs'
passes fit its corridors only at lengths that change from pass to pass, and with phantom
turns and stalls. So the test compares the learned model with its definite building (each
length group at its most likely length, the actions as reliable as the factory's,
`definite_model`): the logs' log-likelihood gain from the learned model over the definite
one, against the same gain on the definite building's own samples of the logs' actions
(same steps, the sensors silent where the logs' were), in bits.

Samples: a state path from the model given the actions alone (forward filtering on the
actions, then sampling backwards, so that every path can do what the robot did), reports
from the sensor model on that path.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from pipeline.check.evidence import BITS, forward_scores
from pipeline.learn.inference import ModelArrays, model_arrays, resume_after, uniform_belief
from pipeline.learn.kernels import forward_pass
from pipeline.model.params import N_SENSORS, ModelParams, factory_actuator_model
from pipeline.model.pomdp import N_COMBOS, Pomdp
from pipeline.model.traces import NO_READING, Trace

__all__ = ["DEFINITE_SPREAD_M", "DefiniteTest", "definite_model", "definite_test", "sample_like"]

DEFINITE_SPREAD_M = 2
"""How far a definite building's corridor may be from its most likely length, metres:
enough for a length learned between two (half-metre corridors, a group of few passes)."""

_BLOCK_BYTES = 64 * 2**20
"""Memory for the actions-only beliefs of one block (recomputed when sampling backwards)."""


@dataclass(frozen=True)
class DefiniteTest:
    """Do the logs need corridors that change length between passes, or unreliable actions?

    data_bits: the log-likelihood of the logs under the learned model against under its
    definite building (`definite_model`), bits; sample_bits: the same for each of the
    definite building's own samples of the logs' actions. one_group: the length group
    whose learned spread accounts for most of data_bits, and one_group_data_bits,
    one_group_sample_bits the same two gains against the definite building that keeps
    that group's learned lengths.
    """

    data_bits: float
    sample_bits: tuple[float, ...]
    one_group: str = ""
    one_group_data_bits: float = 0.0
    one_group_sample_bits: tuple[float, ...] = ()

    @property
    def excess_bits(self) -> float:
        """What the logs gain from the learned model over the definite one beyond what the
        model's samples gain (the median sample), even with any one corridor's learned
        lengths kept, bits: about zero, or below, when the map fits.

        One corridor is let be because a corridor that some passes really do take at
        another length (a door the sketch joins into it, a robot turning back short of a
        dead end) needs its spread on the right building too, and on a long log that need
        alone passes any fixed threshold; another building's map needs spread at many
        corridors and unreliable actions, and keeping one corridor's leaves most of it."""
        if not self.sample_bits:
            return 0.0
        excess = self.data_bits - float(np.median(self.sample_bits))
        if self.one_group and self.one_group_sample_bits:
            excess = min(excess, self.one_group_data_bits - float(np.median(self.one_group_sample_bits)))
        return excess


def _silent(actions: np.ndarray) -> np.ndarray:
    return np.ones((len(actions), N_COMBOS))


def _segments(arrays: ModelArrays, actions: np.ndarray) -> Iterator[tuple[int, int]]:
    """The stretches [a, b) of an action sequence some state path can do; a step no state
    can do is left out and the next starts from an unknown pose (`resume_after`)."""
    n = arrays.n_states
    block = max(1, min(len(actions), 1024))
    alpha, scale = np.empty((block, n)), np.empty(block)
    belief, t, start = uniform_belief(n), 0, 0
    while t < len(actions):
        b = min(block, len(actions) - t)
        part = actions[t : t + b]
        failed = forward_pass(arrays.row_ptr, arrays.dst, arrays.values, n, part, _silent(part),
                              arrays.combo, belief, alpha[:b], scale[:b])
        if failed < 0:
            belief, t = alpha[b - 1].copy(), t + b
            continue
        if t + failed > start:
            yield start, t + failed
        t, belief = resume_after(t + failed, n)
        start = t
    if len(actions) > start:
        yield start, len(actions)


def _reverse(arrays: ModelArrays) -> list[sp.csr_matrix]:
    """Per action, the transposed transition matrix: row s' holds the states that reach s'."""
    n = arrays.n_states
    n_actions = (len(arrays.row_ptr) - 1) // n
    full = sp.csr_matrix((arrays.values, arrays.dst, arrays.row_ptr), shape=(n_actions * n, n))
    return [full[a * n : (a + 1) * n].T.tocsr() for a in range(n_actions)]


def _sample_paths(
    arrays: ModelArrays, reverse: list[sp.csr_matrix], actions: np.ndarray, k: int, rng: np.random.Generator
) -> np.ndarray:
    """k state paths the model can take under `actions` (all doable), shape (k, T): the
    actions-only beliefs filtered forwards, kept at block ends, the path drawn backwards
    block by block (each block's beliefs recomputed)."""
    n, steps = arrays.n_states, len(actions)
    block = max(1, min(steps, _BLOCK_BYTES // (8 * n)))
    starts = list(range(0, steps, block))
    entry = [uniform_belief(n)]
    alpha, scale = np.empty((block, n)), np.empty(block)
    for a in starts[:-1]:
        part = actions[a : a + block]
        forward_pass(arrays.row_ptr, arrays.dst, arrays.values, n, part, _silent(part),
                     arrays.combo, entry[-1], alpha, scale)
        entry.append(alpha[-1].copy())
    paths = np.empty((k, steps), dtype=np.int64)
    nxt: np.ndarray | None = None
    for a, belief in zip(reversed(starts), reversed(entry)):
        b = min(block, steps - a)
        part = actions[a : a + b]
        forward_pass(arrays.row_ptr, arrays.dst, arrays.values, n, part, _silent(part),
                     arrays.combo, belief, alpha[:b], scale[:b])
        for t in range(b - 1, -1, -1):
            if nxt is None:
                p = alpha[t] / alpha[t].sum()
                paths[:, a + t] = rng.choice(n, size=k, p=p)
            else:
                back = reverse[int(actions[a + t + 1])]
                for j in range(k):
                    lo, hi = back.indptr[nxt[j]], back.indptr[nxt[j] + 1]
                    w = back.data[lo:hi] * alpha[t, back.indices[lo:hi]]
                    paths[j, a + t] = back.indices[lo + _draw(w, rng)]
            nxt = paths[:, a + t]
    return paths


def _draw(weights: np.ndarray, rng: np.random.Generator) -> int:
    c = np.cumsum(weights)
    return int(np.searchsorted(c, rng.random() * c[-1], side="right").clip(0, len(c) - 1))


def _reports(arrays: ModelArrays, path: np.ndarray, silent: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Reports drawn from the sensor model on a state path; NO_READING where `silent`."""
    classes = arrays.combo_classes[arrays.combo[path]]
    out = np.empty((len(path), N_SENSORS), dtype=np.int8)
    for s in range(N_SENSORS):
        cum = np.cumsum(arrays.sensor[s][classes[:, s]], axis=1)
        u = rng.random(len(path))[:, None] * cum[:, -1:]
        out[:, s] = (u > cum).sum(axis=1).clip(0, cum.shape[1] - 1)
    out[silent] = NO_READING
    return out


def sample_like(
    arrays: ModelArrays, traces: Sequence[Trace], k: int, rng: np.random.Generator,
    reverse: list[sp.csr_matrix] | None = None,
) -> list[list[Trace]]:
    """k sets of traces the model would produce doing what the robot did in `traces`: per
    trace, its doable stretches, each with a sampled path and reports."""
    reverse = reverse if reverse is not None else _reverse(arrays)
    out: list[list[Trace]] = [[] for _ in range(k)]
    for trace in traces:
        for a, b in _segments(arrays, trace.actions):
            actions = trace.actions[a:b]
            paths = _sample_paths(arrays, reverse, actions, k, rng)
            silent = trace.reports[a:b] == NO_READING
            for j in range(k):
                out[j].append(Trace(f"{trace.name}~{j}", actions, _reports(arrays, paths[j], silent, rng)))
    return out


def _near(pmf: np.ndarray, spread_m: int = DEFINITE_SPREAD_M) -> np.ndarray:
    """The probabilities within `spread_m` of the most likely length, zero elsewhere."""
    k = int(np.argmax(pmf))
    near = np.zeros_like(pmf)
    near[max(0, k - spread_m) : k + spread_m + 1] = pmf[max(0, k - spread_m) : k + spread_m + 1]
    return near


def definite_model(params: ModelParams, spread_m: int = DEFINITE_SPREAD_M) -> ModelParams:
    """The building the learned model believes in, driven as the factory drives: each length
    group at its most likely length, give or take `spread_m` (the learned probabilities
    within it, renormalised), and each action that the learner made less reliable than the
    factory's actuator model as reliable as that (a map of another building needs phantom
    turns and stalls to fit the logs' moves)."""
    lengths = {}
    for group, pmf in params.lengths.items():
        near = _near(np.asarray(pmf, dtype=float), spread_m)
        lengths[group] = near / near.sum()
    actuator = np.array(params.actuator, dtype=float)
    factory = factory_actuator_model()
    for action in range(len(actuator)):
        intended = int(np.argmax(factory[action]))
        if actuator[action, intended] < factory[action, intended]:
            actuator[action] = factory[action]
    return ModelParams(lengths=lengths, sensor=params.sensor, actuator=actuator)


def definite_test(
    pomdp: Pomdp, params: ModelParams, traces: Sequence[Trace], k: int = 6, seed: int = 0, workers: int = 1,
    keep_one_group: bool = True,
) -> DefiniteTest:
    """How much more the logs gain from the learned lengths' spread over the definite
    building than the definite building's own samples (of the logs' actions) do, also
    with the one group's learned lengths kept that explains most (unless not
    `keep_one_group`); the forward passes run on `workers` threads."""
    learned = model_arrays(pomdp, params)
    building = definite_model(params)
    definite = model_arrays(pomdp, building)
    spread = _spread_groups(params, building) if keep_one_group else {}
    kept = [
        model_arrays(pomdp, ModelParams({**building.lengths, g: pmf}, building.sensor, building.actuator))
        for g, pmf in spread.items()
    ]
    samples = sample_like(definite, traces, k, np.random.default_rng(seed))
    jobs = [(m, traces) for m in (learned, definite, *kept)] + [(m, s) for s in samples for m in (learned, definite)]
    scores = forward_scores(jobs, workers)
    on_samples = np.reshape(scores[2 + len(kept) :], (len(samples), 2))
    data_bits = (scores[0] - scores[1]) * BITS
    sample_bits = tuple(float(b) for b in (on_samples[:, 0] - on_samples[:, 1]) * BITS)
    if not kept:
        return DefiniteTest(data_bits, sample_bits)
    # the group whose kept lengths leave the least of the logs' gain
    j = int(np.argmax(scores[2 : 2 + len(kept)]))
    group = list(spread)[j]
    kept_on_samples = forward_scores([(kept[j], s) for s in samples], workers)
    return DefiniteTest(
        data_bits, sample_bits, group, (scores[0] - scores[2 + j]) * BITS,
        tuple(float(b) for b in (on_samples[:, 0] - np.asarray(kept_on_samples)) * BITS),
    )


def _spread_groups(params: ModelParams, building: ModelParams, least_mass: float = 0.01) -> dict[str, np.ndarray]:
    """The length groups with at least `least_mass` of their learned probability beyond
    the definite building's window (keeping the others' learned lengths changes nothing)."""
    out = {}
    for group, pmf in params.lengths.items():
        pmf = np.asarray(pmf, dtype=float)
        if pmf.sum() - float(np.sum(pmf * (building.lengths[group] > 0))) >= least_mass:
            out[group] = pmf
    return out
