"""Learning a site from its whole fleet, night after night (issue: the nightly batch).

The building is the same for every robot, the robots are not: the distance model (one
length distribution per equality group) is the site's and shared by all of its robots,
while each robot has its own sensor and actuator models (their sonars differ). They are
learned jointly: the E-step runs on every robot's traces with that robot's models, the
length counts of all robots are pooled, each robot's sensor and actuator counts stay its
own.

Continual learning (the robot "never stops learning", paper section 1): each night starts
from the last night's model, whose posterior (prior pseudo-counts plus the last night's
expected counts) is tonight's Dirichlet prior, so a night costs its new data, not the
whole history. Robot models forget a little every night (`robot_decay`), so that a robot
whose sonar fails is not held to its past by months of evidence; the building does not
change, its counts are kept whole.

The E-step's tasks (one per trace) go to a `Runner`: in this process, or a Dask cluster.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from pipeline.learn.baum_welch import ConvergenceMonitor, SufficientStats, log_prior, m_step, pool_counts
from pipeline.learn.estep import EStepPlan, e_step, plan_e_step
from pipeline.learn.grow_bw import (
    LearnSettings,
    RoundRecord,
    grow_bounds,
    initial_bounds,
    initial_params,
    make_priors,
    out_of_rounds,
    regrid_counts,
    regrid_lengths,
)
from pipeline.learn.inference import model_arrays
from pipeline.model.params import LengthBounds, ModelParams, Priors, factory_actuator_model, factory_sensor_model
from pipeline.model.pomdp import Pomdp, compile_pomdp
from pipeline.tables import atomic_write_text
from pipeline.model.topomap import TopoMap
from pipeline.model.traces import Trace

__all__ = [
    "FleetParams",
    "FleetPriors",
    "FleetState",
    "Work",
    "Runner",
    "trace_stats",
    "TASK_STEPS",
    "bundles",
    "summed_by_robot",
    "LocalRunner",
    "NightResult",
    "learn_night",
    "night_estimates",
    "write_state",
    "read_state",
]


@dataclass(frozen=True)
class FleetParams:
    """The site's length distributions, and every robot's sensor and actuator models."""

    lengths: Mapping[str, np.ndarray]
    sensor: Mapping[str, np.ndarray]
    actuator: Mapping[str, np.ndarray]

    def for_robot(self, robot: str) -> ModelParams:
        return ModelParams(self.lengths, self.sensor[robot], self.actuator[robot])

    def site_model(self, robots: Sequence[str]) -> ModelParams:
        """The model for navigation code that knows no robot: the shared lengths, and the
        robots' sensor and actuator models averaged (each row still sums to one)."""
        return ModelParams(
            self.lengths,
            np.mean([self.sensor[r] for r in robots], axis=0),
            np.mean([self.actuator[r] for r in robots], axis=0),
        )


@dataclass(frozen=True)
class FleetPriors:
    """Dirichlet pseudo-counts: the site's per length group, each robot's per model row."""

    lengths: Mapping[str, np.ndarray]
    sensor: Mapping[str, np.ndarray]
    actuator: Mapping[str, np.ndarray]

    def for_robot(self, robot: str) -> Priors:
        return Priors(self.lengths, self.sensor[robot], self.actuator[robot])


@dataclass(frozen=True)
class FleetState:
    """What a night leaves for the next: bounds, the model, and its posterior counts."""

    bounds: Mapping[str, LengthBounds]
    params: FleetParams
    posterior: FleetPriors
    q: float


Work = Mapping[str, tuple[ModelParams, Sequence[Trace]]]
"""The E-step's work: per robot, its models and its traces."""


class Runner(Protocol):
    """Runs the E-step somewhere: `counts(pomdp, work, plan)` returns, per robot, the
    pooled expected counts of its traces under its models."""

    def counts(self, pomdp: Pomdp, work: Work, plan: EStepPlan) -> dict[str, SufficientStats]: ...


def trace_stats(pomdp: Pomdp, params: ModelParams, traces: Sequence[Trace], plan: EStepPlan) -> SufficientStats:
    """The expected counts of traces under one robot's models, pooled."""
    return pool_counts(pomdp, e_step(model_arrays(pomdp, params), traces, plan))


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


@dataclass(frozen=True)
class NightResult:
    """A night's learning: the new state, the counts of the night's data under it, the
    record of its Baum-Welch calls and the final model."""

    state: FleetState
    counts: Mapping[str, SufficientStats]
    rounds: tuple[RoundRecord, ...]
    pomdp: Pomdp
    seconds: float
    steps: int


def _e_step(
    pomdp: Pomdp, params: FleetParams, traces: Mapping[str, Sequence[Trace]], runner: Runner, plan: EStepPlan
) -> dict[str, SufficientStats]:
    work = {robot: (params.for_robot(robot), [t for t in ts if len(t)]) for robot, ts in traces.items()}
    return runner.counts(pomdp, {robot: w for robot, w in work.items() if w[1]}, plan)


def _m_step(
    pomdp: Pomdp, by_robot: Mapping[str, SufficientStats], priors: FleetPriors, previous: FleetParams
) -> FleetParams:
    """Lengths from every robot's counts pooled; each robot's models from its own."""
    pooled = None
    for stats in by_robot.values():
        pooled = stats if pooled is None else pooled + stats
    sensor, actuator, lengths = dict(previous.sensor), dict(previous.actuator), previous.lengths
    for robot, stats in by_robot.items():
        own = replace(stats, lengths=pooled.lengths, onward=pooled.onward)
        new = m_step(pomdp, own, priors.for_robot(robot), previous.for_robot(robot))
        sensor[robot], actuator[robot], lengths = new.sensor, new.actuator, new.lengths
    return FleetParams(lengths, sensor, actuator)


def _objective(by_robot: Mapping[str, SufficientStats], params: FleetParams, priors: FleetPriors) -> float:
    total = sum(s.log_likelihood for s in by_robot.values())
    robots = list(by_robot)
    if robots:
        total += log_prior(params.for_robot(robots[0]), Priors(priors.lengths))
        for robot in robots:
            total += log_prior(
                ModelParams({}, params.sensor[robot], params.actuator[robot]),
                Priors({}, priors.sensor[robot], priors.actuator[robot]),
            )
    return total


def _with_robots(
    params: FleetParams, priors: FleetPriors, robots: Sequence[str], settings: LearnSettings
) -> tuple[FleetParams, FleetPriors]:
    """Robots seen for the first time start from the factory models and priors."""
    sensor, actuator = dict(params.sensor), dict(params.actuator)
    p_sensor, p_actuator = dict(priors.sensor), dict(priors.actuator)
    for robot in robots:
        sensor.setdefault(robot, factory_sensor_model())
        actuator.setdefault(robot, factory_actuator_model())
        p_sensor.setdefault(robot, settings.sensor_prior * factory_sensor_model())
        p_actuator.setdefault(robot, settings.actuator_prior * factory_actuator_model())
    return FleetParams(params.lengths, sensor, actuator), FleetPriors(priors.lengths, p_sensor, p_actuator)


def _first_state(topomap: TopoMap, settings: LearnSettings) -> FleetState:
    bounds = initial_bounds(topomap, settings)
    start = initial_params(topomap, bounds, settings)
    base = make_priors(topomap, bounds, settings)
    return FleetState(bounds, FleetParams(start.lengths, {}, {}), FleetPriors(base.lengths, {}, {}), settings.grow.q)


def learn_night(
    topomap: TopoMap,
    traces: Mapping[str, Sequence[Trace]],
    previous: FleetState | None,
    settings: LearnSettings,
    runner: Runner | None = None,
    robot_decay: float = 0.7,
    progress: Callable[[str], None] | None = None,
) -> NightResult:
    """Learn one night's traces (per robot) from the last night's state, by GROW-BW."""
    runner = runner or LocalRunner()
    started = time.perf_counter()
    state = previous or _first_state(topomap, settings)
    params, priors = _with_robots(state.params, state.posterior, list(traces), settings)
    bounds = dict(state.bounds)
    longest = max((len(t) for ts in traces.values() for t in ts), default=0)
    rounds: list[RoundRecord] = []
    for round_no in range(1, settings.grow.max_rounds + 1):
        pomdp = compile_pomdp(topomap, bounds, q=state.q, corridor_model=settings.corridor_model)
        plan = plan_e_step(
            pomdp.n_states, pomdp.n_transitions, longest, settings.memory_mb, settings.workers, settings.e_step
        )
        monitor = ConvergenceMonitor(settings.tol, settings.iterations)
        round_started = time.perf_counter()
        while True:
            by_robot = _e_step(pomdp, params, traces, runner, plan)
            monitor.report(_objective(by_robot, params, priors))
            if monitor.done:
                break
            params = _m_step(pomdp, by_robot, priors, params)
        new_bounds, grown = grow_bounds(topomap, bounds, params.lengths, settings)
        rounds.append(
            RoundRecord(
                round_no, dict(bounds), pomdp.n_states, pomdp.n_transitions, monitor.iterations,
                sum(s.log_likelihood for s in by_robot.values()), time.perf_counter() - round_started,
                grown, plan,
            )
        )
        if progress is not None:
            progress(f"round {round_no}: {pomdp.n_states} states, {monitor.iterations} EM iterations")
        if not grown or out_of_rounds(round_no, grown, settings):
            break
        params = replace(params, lengths={g: regrid_lengths(p, bounds[g], new_bounds[g]) if g in grown else p for g, p in params.lengths.items()})
        priors = replace(priors, lengths={g: regrid_counts(p, bounds[g], new_bounds[g]) if g in grown else p for g, p in priors.lengths.items()})
        bounds = new_bounds
    posterior = _posterior(pomdp, priors, by_robot, robot_decay)
    result_state = FleetState(bounds, params, posterior, state.q)
    steps = sum(s.steps for s in by_robot.values())
    return NightResult(result_state, by_robot, tuple(rounds), pomdp, time.perf_counter() - started, steps)


def _posterior(
    pomdp: Pomdp, priors: FleetPriors, by_robot: Mapping[str, SufficientStats], robot_decay: float
) -> FleetPriors:
    """Tonight's prior plus tonight's counts: tomorrow's prior (robot models decayed)."""
    lengths = {g: np.array(p, dtype=float) for g, p in priors.lengths.items()}
    for stats in by_robot.values():
        counted = pomdp.unflatten_lengths(stats.lengths)
        for g in lengths:
            lengths[g] = lengths[g] + counted[g]
    sensor, actuator = dict(priors.sensor), dict(priors.actuator)
    for robot, stats in by_robot.items():
        sensor[robot] = robot_decay * (priors.sensor[robot] + stats.sensor)
        actuator[robot] = robot_decay * (priors.actuator[robot] + stats.actuator)
    return FleetPriors(lengths, sensor, actuator)


def night_estimates(counts: Mapping[str, SufficientStats], strength: float = 2.0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each robot's sensor and actuator models from tonight's counts alone (a light
    factory prior): what its sensors did tonight, for health checks."""
    out = {}
    for robot, stats in counts.items():
        sensor = stats.sensor + strength * factory_sensor_model()
        actuator = stats.actuator + strength * factory_actuator_model()
        out[robot] = (sensor / sensor.sum(axis=-1, keepdims=True), actuator / actuator.sum(axis=-1, keepdims=True))
    return out


def _arrays(d: Mapping[str, np.ndarray]) -> dict[str, Any]:
    return {k: np.asarray(v, dtype=float).tolist() for k, v in d.items()}


def write_state(path: Path, state: FleetState) -> Path:
    """The state as JSON (small: a site's bounds, distributions and counts)."""
    doc = {
        "q": state.q,
        "bounds": {g: [b.lmin, b.lmax, b.open_ended] for g, b in state.bounds.items()},
        "params": {k: _arrays(getattr(state.params, k)) for k in ("lengths", "sensor", "actuator")},
        "posterior": {k: _arrays(getattr(state.posterior, k)) for k in ("lengths", "sensor", "actuator")},
    }
    atomic_write_text(path, json.dumps(doc) + "\n")
    return path


def read_state(path: Path) -> FleetState:
    doc = json.loads(Path(path).read_text())
    arrays = lambda d: {k: np.asarray(v, dtype=float) for k, v in d.items()}  # noqa: E731
    return FleetState(
        bounds={g: LengthBounds(int(a), int(b), bool(o)) for g, (a, b, o) in doc["bounds"].items()},
        params=FleetParams(**{k: arrays(doc["params"][k]) for k in ("lengths", "sensor", "actuator")}),
        posterior=FleetPriors(**{k: arrays(doc["posterior"][k]) for k in ("lengths", "sensor", "actuator")}),
        q=float(doc["q"]),
    )
