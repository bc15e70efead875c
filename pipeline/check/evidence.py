"""How well a map explains a run's traces: a few EM iterations warm-started from the run's
learned model, and the log-likelihood they reach.

Comparing two maps by their log-likelihood needs both fitted alike: the map as it is and
the map with an edit are each given the same few Baum-Welch iterations from the run's
learned parameters (carried over group by group), so the difference measures the edit,
not extra EM. A step no state can explain is left out of the log-likelihood by the
E-step; it is charged `DROP_NATS` here, so that a map cannot win by explaining less.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from pipeline.learn.baum_welch import baum_welch
from pipeline.learn.estep import EStepPlan, plan_e_step
from pipeline.learn.ranges import make_priors, regrid_lengths
from pipeline.learn.inference import ModelArrays, forward_blocks, observation_table
from pipeline.learn.kernels import forward_log_likelihoods
from pipeline.model.params import LengthBounds, ModelParams, uniform_lengths
from pipeline.model.pomdp import Pomdp, compile_pomdp, state_combos
from pipeline.model.topomap import TopoMap
from pipeline.model.traces import Trace
from pipeline.settings import LearnSettings

__all__ = [
    "BITS",
    "DROP_NATS",
    "Fit",
    "carry_over",
    "fit_map",
    "forward_score",
    "forward_scores",
    "map_threads",
    "side_class_combo",
    "side_class_scores",
    "with_side_classes",
]

_In = TypeVar("_In")
_Out = TypeVar("_Out")

DROP_NATS = 12.0
"""What a step that no state explains costs: about a 1-in-160,000 surprise."""

BITS = 1.0 / math.log(2.0)
"""Nats to bits."""


@dataclass(frozen=True)
class Fit:
    """A map fitted to the traces: its model and how well it explains them."""

    pomdp: Pomdp
    params: ModelParams
    log_likelihood: float
    """Of the explained steps, nats."""
    steps: int
    dropped: int
    length_counts: Mapping[str, float]
    """Per length group, the expected traversals (branches into its chains)."""
    sensor_counts: np.ndarray
    """Expected reports per (sensor, true class, report), shape (3, N_CLASSES, N_REPORTS)."""

    @property
    def score(self) -> float:
        """The log-likelihood, each unexplained step charged DROP_NATS, nats."""
        return self.log_likelihood - DROP_NATS * self.dropped

    @property
    def nats_per_step(self) -> float:
        return self.score / max(1, self.steps + self.dropped)


def _plan(pomdp: Pomdp, traces: Sequence[Trace], settings: LearnSettings) -> EStepPlan:
    return plan_e_step(
        pomdp.n_states, pomdp.n_transitions, max((len(t) for t in traces), default=0),
        settings.memory_mb, settings.workers, settings.e_step,
    )


def carry_over(
    old: Pomdp,
    old_params: ModelParams,
    new_map: TopoMap,
    settings: LearnSettings,
    relaxed: Mapping[str, LengthBounds] | None = None,
) -> tuple[dict[str, LengthBounds], ModelParams]:
    """Bounds and warm-start parameters for an edited map: each group keeps the learned
    bounds and lengths of the old group its first corridor was in; a new corridor gets a
    short open-ended range, uniform; `relaxed` gives new bounds for named corridors' groups
    (the learned lengths regridded onto them)."""
    relaxed = relaxed or {}
    bounds: dict[str, LengthBounds] = {}
    lengths: dict[str, np.ndarray] = {}
    for group in new_map.groups:
        first = group.corridors[0]
        if first in old.topomap.corridors:
            old_group = old.topomap.group_of(first).name
            b, pmf = old.bounds[old_group], np.asarray(old_params.lengths[old_group], dtype=float)
            new_b = next((relaxed[c] for c in group.corridors if c in relaxed), None)
            if new_b is not None:
                pmf, b = regrid_lengths(pmf, b, new_b, smooth=0.5), new_b
            bounds[group.name], lengths[group.name] = b, pmf
        else:
            b = LengthBounds(settings.min_m, settings.min_m + 6, open_ended=True)
            bounds[group.name], lengths[group.name] = b, uniform_lengths(b)
    return bounds, ModelParams(lengths=lengths, sensor=old_params.sensor, actuator=old_params.actuator)


def fit_map(
    topomap: TopoMap,
    bounds: Mapping[str, LengthBounds],
    params: ModelParams,
    traces: Sequence[Trace],
    settings: LearnSettings,
    iterations: int,
) -> Fit:
    """`iterations` Baum-Welch iterations of the map from `params`; the fit they reach."""
    pomdp = compile_pomdp(topomap, bounds, q=settings.grow.q, corridor_model=settings.corridor_model)
    result = baum_welch(
        pomdp, params, traces, priors=make_priors(topomap, bounds, settings),
        max_iter=iterations, tol=settings.tol, plan=_plan(pomdp, traces, settings),
    )
    counts = result.counts
    per_group = (
        {g: float(n.sum()) for g, n in pomdp.unflatten_lengths(counts.lengths).items()}
        if counts is not None else {}
    )
    sensor = counts.sensor if counts is not None else np.zeros_like(params.sensor)
    return Fit(pomdp, result.params, result.log_likelihood, result.steps, result.dropped, per_group, sensor)


def forward_score(arrays: ModelArrays, traces: Sequence[Trace]) -> float:
    """The log-likelihood of the traces by forward filtering alone, each unexplained step
    charged DROP_NATS, nats: the cheap score of the shortlist."""
    total = 0.0
    for trace in traces:
        for _, _, scale, broken in forward_blocks(arrays, trace):
            total += float(np.log(scale).sum()) - (DROP_NATS if broken else 0.0)
    return total


def map_threads(fn: Callable[[_In], _Out], items: Iterable[_In], workers: int) -> list[_Out]:
    """`[fn(x) for x in items]` on `workers` threads: the check's fits and scores are numba
    kernels that free the GIL, independent of each other."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(min(workers, len(items))) as pool:
        return list(pool.map(fn, items))


def forward_scores(jobs: Sequence[tuple[ModelArrays, Sequence[Trace]]], workers: int = 1) -> list[float]:
    """`forward_score` of each (model, traces), on `workers` threads."""
    return map_threads(lambda job: forward_score(*job), jobs, workers)


def side_class_scores(
    arrays: ModelArrays, combos: Sequence[np.ndarray], traces: Sequence[Trace], block: int = 1024,
) -> np.ndarray:
    """`forward_score` of the model with each of `combos` as its states' true-class
    triples (`with_side_classes(...).combo`), the K models filtered side by side in one
    sweep of the shared transitions per step: the shortlist's openings, K times fewer
    passes over the transitions (the same scores to rounding)."""
    table = np.ascontiguousarray(np.stack(combos, axis=1), dtype=np.uint8)  # (S, K)
    scores = np.zeros(table.shape[1])
    for trace in traces:
        belief = np.full(table.shape, 1.0 / arrays.n_states)
        for t in range(0, len(trace), block):
            lik = observation_table(arrays.sensor, arrays.combo_classes, trace.reports[t : t + block])
            forward_log_likelihoods(
                arrays.row_ptr, arrays.dst, arrays.values, arrays.n_states,
                trace.actions[t : t + block], lik, table, belief, DROP_NATS, scores,
            )
    return scores


def side_class_combo(pomdp: Pomdp, changes: Mapping[tuple[int, int], int]) -> np.ndarray:
    """The states' true-class triples with some nodes' sides of another class ((node
    index, side) -> SensorClass), shape (S,), uint8."""
    side_class = pomdp.locations.side_class.copy()
    for (node, side), cls in changes.items():
        side_class[node, side] = cls
    return state_combos(side_class)


def with_side_classes(pomdp: Pomdp, arrays: ModelArrays, changes: Mapping[tuple[int, int], int]) -> ModelArrays:
    """The model's arrays with some nodes' sides of another class (`side_class_combo`):
    what an opening added or removed changes, transitions kept."""
    return arrays._replace(combo=side_class_combo(pomdp, changes))
