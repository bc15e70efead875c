"""The fleet's E-step as tasks: a robot's traces bundled under its models, run by a
`Runner` (in this process, `LocalRunner`, or on Dask, `pipeline.fleet.cluster.DaskRunner`),
the counts summed per robot in task order so that every runner gives the same sums."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any, Protocol

from pipeline.learn.baum_welch import SufficientStats, expected_counts
from pipeline.learn.estep import EStepPlan
from pipeline.model.params import ModelParams
from pipeline.model.pomdp import Pomdp
from pipeline.model.traces import Trace

__all__ = ["TASK_STEPS", "LocalRunner", "Runner", "Work", "bundles", "summed_by_robot", "trace_stats"]

Work = Mapping[str, tuple[ModelParams, Sequence[Trace]]]
"""The E-step's work: per robot, its models and its traces."""


class Runner(Protocol):
    """Runs the E-step somewhere: `counts(pomdp, work, plan)` returns, per robot, the
    pooled expected counts of its traces under its models."""

    def counts(self, pomdp: Pomdp, work: Work, plan: EStepPlan) -> dict[str, SufficientStats]: ...


def trace_stats(pomdp: Pomdp, params: ModelParams, traces: Sequence[Trace], plan: EStepPlan) -> SufficientStats:
    """A task: the expected counts of traces under one robot's models, pooled (the
    extended Baum-Welch's own E-step, `expected_counts`)."""
    return expected_counts(pomdp, params, traces, plan=plan)


TASK_STEPS = 2000
"""A robot's traces are bundled into E-step tasks of at least this many steps: a task
costs a few milliseconds however small, and a night's logs may break into many short
pieces. The bundles do not depend on the number of workers, nor therefore the sums."""


def bundles(work: Work, min_steps: int = TASK_STEPS) -> list[tuple[str, ModelParams, list[Trace]]]:
    """The E-step's tasks: (robot, its models, consecutive traces of at least `min_steps`
    steps in all, or the rest of its traces)."""
    out = []
    for robot, (params, traces) in work.items():
        bundle: list[Trace] = []
        steps = 0
        for trace in traces:
            bundle.append(trace)
            steps += len(trace)
            if steps >= min_steps:
                out.append((robot, params, bundle))
                bundle, steps = [], 0
        if bundle:
            out.append((robot, params, bundle))
    return out


def summed_by_robot(tasks: Sequence[tuple[str, Any, Any]], stats: Sequence[SufficientStats]) -> dict[str, SufficientStats]:
    """Each robot's counts: its tasks' summed, in task order (so every runner agrees)."""
    by_robot: dict[str, SufficientStats] = {}
    for (robot, *_), s in zip(tasks, stats, strict=True):
        by_robot[robot] = s if robot not in by_robot else by_robot[robot] + s
    return by_robot


class LocalRunner:
    """In this process: the tasks over the plan's threads (the kernels release the GIL)."""

    def counts(self, pomdp: Pomdp, work: Work, plan: EStepPlan) -> dict[str, SufficientStats]:
        tasks = bundles(work)
        one_thread = replace(plan, workers=1)
        with ThreadPoolExecutor(max_workers=max(1, plan.workers)) as pool:
            stats = list(pool.map(lambda task: trace_stats(pomdp, task[1], task[2], one_thread), tasks))
        return summed_by_robot(tasks, stats)
