"""The paper's experiment (section 6, Table 1): extended Baum-Welch [2, 14] against GROW-BW.

Per seed: two traces sampled from the true-length POMDP that together traverse every
corridor once from random start poses; both learners fit them; mistakes are counted as in
Table 1 and the model sizes and run times compared.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from pipeline.results.evaluate import CorridorScore, Evaluation
from pipeline.learn.grow_bw import LearnResult, LearnSettings, learn
from pipeline.settings import Algorithm
from pipeline.results.learned import most_probable_length
from pipeline.sim.sampling import sample_traces
from pipeline.model.topomap import TopoMap

__all__ = ["ExperimentRow", "score_result", "paper_experiment", "format_table"]


@dataclass(frozen=True)
class ExperimentRow:
    seed: int
    steps: int
    bw_corridor_mistakes: int
    bw_group_mistakes: int
    grow_corridor_mistakes: int
    grow_group_mistakes: int
    bw_states: int
    bw_transitions: int
    grow_states: int
    grow_transitions: int
    grow_bw_calls: int
    bw_iterations: int
    grow_iterations: int
    bw_seconds: float
    grow_seconds: float
    max_error_m: int

    @property
    def states_ratio(self) -> float:
        return self.bw_states / self.grow_states

    @property
    def speedup(self) -> float:
        return self.bw_seconds / self.grow_seconds

    def as_dict(self) -> dict:
        return {**asdict(self), "states_ratio": self.states_ratio, "speedup": self.speedup}


def score_result(result: LearnResult, truth: Mapping[str, int], tolerance_m: int = 0) -> Evaluation:
    """Mistakes of a learned model against the truth, without writing any table."""
    pomdp = result.pomdp
    scores = []
    for name in pomdp.topomap.corridors:
        group = pomdp.topomap.group_of(name).name
        length, p = most_probable_length(result.params.lengths[group], pomdp.bounds[group], pomdp.q)
        scores.append(CorridorScore(name, group, length, truth[name], p))
    return Evaluation(tuple(scores), tolerance_m)


def _timed_learn(topomap: TopoMap, traces: Sequence, settings: LearnSettings) -> tuple[LearnResult, float]:
    started = time.perf_counter()
    result = learn(topomap, traces, settings)
    return result, time.perf_counter() - started


def paper_experiment(
    topomap: TopoMap,
    truth: Mapping[str, int],
    seeds: Sequence[int],
    settings: LearnSettings | None = None,
    coverage: int = 1,
) -> list[ExperimentRow]:
    """Run both learners on the same sampled traces for every seed."""
    grow_settings = replace(settings or LearnSettings(), algorithm=Algorithm.GROW_BW)
    bw_settings = replace(grow_settings, algorithm=Algorithm.BW, max_m=14, min_m=2)
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        traces = [s.trace for s in sample_traces(topomap, truth, rng, coverage=coverage, name=f"s{seed}")]
        bw, bw_s = _timed_learn(topomap, traces, bw_settings)
        grow, grow_s = _timed_learn(topomap, traces, grow_settings)
        bw_ev, grow_ev = score_result(bw, truth), score_result(grow, truth)
        rows.append(
            ExperimentRow(
                seed=seed,
                steps=sum(len(t) for t in traces),
                bw_corridor_mistakes=bw_ev.corridor_mistakes,
                bw_group_mistakes=bw_ev.group_mistakes,
                grow_corridor_mistakes=grow_ev.corridor_mistakes,
                grow_group_mistakes=grow_ev.group_mistakes,
                bw_states=bw.pomdp.n_states,
                bw_transitions=bw.pomdp.n_transitions,
                grow_states=grow.pomdp.n_states,
                grow_transitions=grow.pomdp.n_transitions,
                grow_bw_calls=len(grow.rounds),
                bw_iterations=bw.iterations,
                grow_iterations=grow.iterations,
                bw_seconds=bw_s,
                grow_seconds=grow_s,
                max_error_m=max(bw_ev.max_error_m, grow_ev.max_error_m),
            )
        )
    return rows


def format_table(rows: Sequence[ExperimentRow], corridors: int, groups: int) -> str:
    """Table 1 of the paper, with the model sizes and calls beside the ratios."""
    head = (
        f"{'':>4} | {'ext. Baum-Welch [2,14]':^22} | {'GROW-BW':^22} | {'states':^13} | "
        f"{'BW':>3} | {'run time (s)':^13} | {'fewer':>6} {'faster':>6}\n"
        f"{'seed':>4} | {'corridors':>10} {'groups':>11} | {'corridors':>10} {'groups':>11} | "
        f"{'BW':>6} {'GROW':>6} | {'calls':>3} | {'BW':>6} {'GROW':>6} | {'states':>6} {'':>6}"
    )
    lines = [head, "-" * len(head.splitlines()[1])]
    for r in rows:
        lines.append(
            f"{r.seed:>4} | {r.bw_corridor_mistakes:>5} of {corridors:<2} {r.bw_group_mistakes:>5} of {groups:<3}"
            f"| {r.grow_corridor_mistakes:>5} of {corridors:<2} {r.grow_group_mistakes:>5} of {groups:<3}"
            f"| {r.bw_states:>6} {r.grow_states:>6} | {r.grow_bw_calls:>5} | {r.bw_seconds:>6.2f} "
            f"{r.grow_seconds:>6.2f} | {r.states_ratio:>5.2f}x {r.speedup:>5.2f}x"
        )
    clean_bw = sum(r.bw_corridor_mistakes == 0 for r in rows)
    clean_grow = sum(r.grow_corridor_mistakes == 0 for r in rows)
    lines.append(
        f"seeds without a mistake: Baum-Welch {clean_bw} of {len(rows)}, GROW-BW {clean_grow} of {len(rows)}; "
        f"largest error {max((r.max_error_m for r in rows), default=0)} m"
    )
    return "\n".join(lines)
