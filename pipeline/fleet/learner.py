"""Learning a site from its whole fleet, night after night (issue: the nightly batch).

The building is the same for every robot, the robots are not: the distance model (one
length distribution per equality group) is the site's and shared by all of its robots,
while each robot has its own sensor and actuator models (their sonars differ). They are
learned jointly by GROW-BW's own rounds and EM loop (`pipeline.learn.grow_bw.grow_rounds`,
`pipeline.learn.em.run_em`), with the fleet's model plugged in as `FleetProblem`: the
E-step runs on every robot's traces with that robot's models, the length counts of all
robots are pooled, each robot's sensor and actuator counts stay its own. So a night
learns by the rules `learn` follows: early growth, floors raised, unexplained steps left
out and counted.

Continual learning (the robot "never stops learning", paper section 1): each night starts
from the last night's model and bounds, whose posterior (prior pseudo-counts plus the last
night's expected counts) is tonight's Dirichlet prior, so a night costs its new data, not
the whole history. Robot models forget a little every night (`robot_decay`), so that a
robot whose sonar fails is not held to its past by months of evidence; the building does
not change, its counts are kept whole.

The E-step's tasks (bundles of a robot's traces) go to a `Runner`: in this process, or a
Dask cluster (`pipeline.fleet.tasks`, `pipeline.fleet.cluster`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.fleet.state import FleetParams, FleetPriors, FleetState
from pipeline.fleet.tasks import LocalRunner, Runner
from pipeline.learn.baum_welch import (
    SufficientStats,
    length_m_step,
    log_prior,
    model_m_step,
)
from pipeline.learn.estep import EStepPlan
from pipeline.learn.grow_bw import Grown, LearnSettings, RoundRecord, grow_rounds
from pipeline.learn.ranges import (
    initial_bounds,
    initial_params,
    make_priors,
    regrid_counts,
)
from pipeline.model.params import (
    N_ACTIONS,
    N_CLASSES,
    N_OUTCOMES,
    N_REPORTS,
    N_SENSORS,
    LengthBounds,
    ModelParams,
    Priors,
    factory_actuator_model,
    factory_sensor_model,
)
from pipeline.model.pomdp import Pomdp
from pipeline.model.topomap import TopoMap
from pipeline.model.traces import Trace

__all__ = ["FleetProblem", "FleetStats", "NightResult", "learn_night", "priors_on"]


@dataclass(frozen=True)
class FleetStats:
    """An E-step's counts per robot, and all robots' pooled (for the shared lengths and the
    rounds, which read `lengths`, `log_likelihood`, `steps` and `dropped`)."""

    by_robot: Mapping[str, SufficientStats]
    pooled: SufficientStats

    @classmethod
    def of(cls, pomdp: Pomdp, by_robot: Mapping[str, SufficientStats]) -> FleetStats:
        pooled = None
        for stats in by_robot.values():
            pooled = stats if pooled is None else pooled + stats
        if pooled is None:  # no robot had a step tonight
            n = pomdp.n_length_params
            pooled = SufficientStats(
                np.zeros(n), np.zeros((N_SENSORS, N_CLASSES, N_REPORTS)), np.zeros((N_ACTIONS, N_OUTCOMES)),
                onward=np.zeros(n) if pomdp.corridor_model == "linear" else None,
            )
        return cls(dict(by_robot), pooled)

    @property
    def lengths(self) -> np.ndarray:
        return self.pooled.lengths

    @property
    def log_likelihood(self) -> float:
        return self.pooled.log_likelihood

    @property
    def steps(self) -> int:
        return self.pooled.steps

    @property
    def dropped(self) -> int:
        return self.pooled.dropped


@dataclass(frozen=True)
class FleetProblem:
    """The fleet's joint model as hooks of the EM loop: tonight's traces per robot, the
    priors on this round's bounds, the runner that does the E-step."""

    pomdp: Pomdp
    traces: Mapping[str, Sequence[Trace]]
    priors: FleetPriors
    runner: Runner
    plan: EStepPlan

    def e_step(self, params: FleetParams) -> FleetStats:
        work = {robot: (params.for_robot(robot), [t for t in ts if len(t)]) for robot, ts in self.traces.items()}
        counts = self.runner.counts(self.pomdp, {robot: w for robot, w in work.items() if w[1]}, self.plan)
        return FleetStats.of(self.pomdp, counts)

    def m_step(self, stats: FleetStats, params: FleetParams) -> FleetParams:
        """Lengths from every robot's counts pooled (the extended Baum-Welch's M-step of
        lengths); each robot's models from its own counts (its M-step of models)."""
        if not stats.by_robot:
            return params
        lengths = length_m_step(self.pomdp, stats.pooled, Priors(self.priors.lengths), params.lengths)
        sensor, actuator = dict(params.sensor), dict(params.actuator)
        for robot, own in stats.by_robot.items():
            sensor[robot], actuator[robot] = model_m_step(own, self.priors.for_robot(robot), params.for_robot(robot))
        return FleetParams(lengths, sensor, actuator)

    def objective(self, stats: FleetStats, params: FleetParams) -> float:
        """The log-likelihood of every robot's traces, the log-prior of the shared lengths
        once and of each robot's models."""
        total = stats.log_likelihood
        robots = list(stats.by_robot)
        if robots:
            total += log_prior(params.for_robot(robots[0]), Priors(self.priors.lengths))
        for robot in robots:
            total += log_prior(
                ModelParams({}, params.sensor[robot], params.actuator[robot]),
                Priors({}, self.priors.sensor[robot], self.priors.actuator[robot]),
            )
        return total


def priors_on(
    priors: FleetPriors, old: Mapping[str, LengthBounds], new: Mapping[str, LengthBounds]
) -> FleetPriors:
    """The priors carried from the night's starting bounds onto a round's: each group's
    pseudo-counts regridded (their total kept), the robots' models as they are."""
    lengths = {g: regrid_counts(p, old[g], new[g]) if new[g] != old[g] else p for g, p in priors.lengths.items()}
    return FleetPriors(lengths, priors.sensor, priors.actuator)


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
    """Steps counted under the final model (every robot's)."""
    dropped: int = 0
    """Steps no state could explain under the final model, left out."""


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

    def problem_for(pomdp: Pomdp, plan: EStepPlan) -> FleetProblem:
        return FleetProblem(pomdp, traces, priors_on(priors, state.bounds, pomdp.bounds), runner, plan)

    grown: Grown[FleetParams, FleetStats] = grow_rounds(
        topomap,
        state.bounds,
        params,
        problem_for,
        settings,
        longest=max((len(t) for ts in traces.values() for t in ts), default=0),
        q=state.q,
        progress=progress,
    )
    stats = grown.fit.stats
    posterior = _posterior(grown.pomdp, priors_on(priors, state.bounds, grown.bounds), stats.by_robot, robot_decay)
    result_state = FleetState(dict(grown.bounds), grown.params, posterior, state.q)
    return NightResult(
        result_state, stats.by_robot, grown.rounds, grown.pomdp, time.perf_counter() - started,
        stats.steps, stats.dropped,
    )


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
