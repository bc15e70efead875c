"""The extended Baum-Welch algorithm (paper section 4).

EM in named steps, after hmmlearn: `expected_counts` (the E-step over all traces, in
`pipeline.learn.estep`, pooled by tied parameter with `pool_counts`), `m_step` (new parameters
from the counts). Extended as the paper describes:

- tied parameters: the counts of every transition are pooled by the parameter it uses, so
  the length distribution of a group gathers the branches out of both ends of every member
  corridor, the sensor model gathers every state of a (sensor, class), and the actuator
  model every state;
- Dirichlet priors: the M-step adds pseudo-counts to the expected counts, so that short
  traces give posterior estimates, not raw frequencies (the paper's coin example);
- a `ConvergenceMonitor` that stops at a tolerance or an iteration cap and warns if the
  objective (log-likelihood plus log-prior) drops, which EM never does.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from pipeline.learn.estep import Counts, EStepPlan, e_step
from pipeline.learn.inference import model_arrays
from pipeline.model.params import (
    N_ACTIONS,
    N_OUTCOMES,
    ModelParams,
    Priors,
)
from pipeline.model.pomdp import Pomdp, lengths_from_hazards
from pipeline.model.traces import Trace

__all__ = [
    "SufficientStats",
    "ConvergenceMonitor",
    "BaumWelchResult",
    "pool_counts",
    "expected_counts",
    "m_step",
    "log_prior",
    "baum_welch",
]

log = logging.getLogger(__name__)


@dataclass
class SufficientStats:
    """Expected counts of one E-step, pooled by tied parameter.

    lengths: flat, in `Pomdp.length_offset` order, shape (n_length_params,).
    sensor: shape (N_SENSORS, N_CLASSES, N_REPORTS). actuator: shape (N_ACTIONS, N_OUTCOMES).
    """

    lengths: np.ndarray
    sensor: np.ndarray
    actuator: np.ndarray
    log_likelihood: float = 0.0
    steps: int = 0
    dropped: int = 0
    """Steps left out because no state could explain them (see `expected_counts`)."""
    onward: np.ndarray | None = None
    """Linear corridors only: per length, the expected traversals that went on past it
    (the at-risk count of its hazard less the lengths observed); see `_hazard_counts`."""

    def __add__(self, other: SufficientStats) -> SufficientStats:
        onward = None if self.onward is None or other.onward is None else self.onward + other.onward
        return SufficientStats(
            self.lengths + other.lengths,
            self.sensor + other.sensor,
            self.actuator + other.actuator,
            self.log_likelihood + other.log_likelihood,
            self.steps + other.steps,
            self.dropped + other.dropped,
            onward,
        )


def pool_counts(pomdp: Pomdp, counts: Counts) -> SufficientStats:
    """Pool per-transition expected counts by the tied parameter each transition uses.

    Parallel corridors: a group's count of length l is the expected number of branches into
    chain l. Linear corridors: see `_hazard_counts`.
    """
    t = pomdp.transitions
    has_length = t.length_index >= 0
    lengths = np.bincount(
        t.length_index[has_length], weights=counts.xi[has_length], minlength=pomdp.n_length_params
    )
    onward = None
    if pomdp.corridor_model == "linear":
        lengths, onward = _hazard_counts(pomdp, counts.xi, lengths)
    actuator = np.bincount(
        t.actuator_index, weights=counts.xi, minlength=N_ACTIONS * N_OUTCOMES
    ).reshape(N_ACTIONS, N_OUTCOMES)
    return SufficientStats(
        lengths, counts.sensor.copy(), actuator, counts.log_likelihood, counts.steps,
        counts.dropped, onward,
    )


def _hazard_counts(
    pomdp: Pomdp, xi: np.ndarray, entered: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Counts of lengths observed in the linear corridor model, A(l), and of traversals
    going on past them, both shape (n_length_params,); both add up over traces.

    A traversal towards `from` enters the chain at position l - 1 with p(l) (`entered`, the
    branch counts); one towards `to` leaves it at position l - 1 with the hazard h(l) or
    goes on with 1 - h(l). With the hazards as parameters (p(l) = h(l) prod_{k<l} (1 - h(k)))
    the expected complete-data log-likelihood separates, and its maximum is
        h(l) = A(l) / (A(l) + G(l) + sum_{m > l} entered(m)),  A(l) = leave(l) + entered(l),
    G(l) the count of going on at position l - 1. When every traversal towards `to` starts
    at the `from` node, G(l) is the sum of the longer lengths' counts and the hazards are
    those of A(l) alone; robots that turn around inside a chain (or start there) make the
    difference, and a pooling of A(l) alone could lower the likelihood. The onward counts
    G(l) + sum_{m > l} entered(m) let the M-step find the hazards exactly, a Dirichlet
    prior included (see `_linear_lengths`).
    """
    t = pomdp.transitions
    n = pomdp.n_length_params
    has = t.hazard_index >= 0
    leaving, going = has & t.hazard_leave, has & ~t.hazard_leave
    leave = np.bincount(t.hazard_index[leaving], weights=xi[leaving], minlength=n)
    go_on = np.bincount(t.hazard_index[going], weights=xi[going], minlength=n)
    out, onward = np.zeros(n), np.zeros(n)
    for group, offset in pomdp.length_offset.items():
        part = slice(offset, offset + pomdp.bounds[group].n_chains)
        observed = leave[part] + entered[part]
        longer = np.append(np.cumsum(entered[part][::-1])[::-1][1:], 0.0)
        onward[part] = go_on[part] + longer
        out[part] = observed
    return out, onward


def _linear_lengths(
    observed: np.ndarray, onward: np.ndarray, alpha: np.ndarray, fallback: np.ndarray
) -> np.ndarray:
    """The MAP length distribution of a linear corridor group under Dirichlet(alpha + 1).

    With p(l) = h(l) prod_{k<l} (1 - h(k)), the prior's alpha(l) log p(l) adds alpha(l) to
    the lengths observed at l and the pseudo-counts of every longer length to the
    traversals that went on past l, so h(l) = (A(l) + alpha(l)) / (A(l) + alpha(l) +
    onward(l) + sum_{m > l} alpha(m)) maximises the objective exactly."""
    longer_alpha = np.append(np.cumsum(alpha[::-1])[::-1][1:], 0.0)
    hit = observed + alpha
    at_risk = hit + onward + longer_alpha
    if at_risk.sum() <= 0:
        return fallback
    hazard = np.divide(hit, at_risk, out=np.ones_like(hit), where=at_risk > 0)
    return lengths_from_hazards(hazard)


def _normalise(counts: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Normalise along the last axis; rows without any count keep `fallback`'s values."""
    total = counts.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = counts / total
    empty = np.broadcast_to(total <= 0, out.shape)
    return np.where(empty, fallback, out)


def m_step(
    pomdp: Pomdp, stats: SufficientStats, priors: Priors, previous: ModelParams
) -> ModelParams:
    """New parameters: expected counts plus prior pseudo-counts, normalised per tie."""
    lengths = {}
    for group, offset in pomdp.length_offset.items():
        n = pomdp.bounds[group].n_chains
        alpha = priors.length_prior(group, n)
        before = np.asarray(previous.lengths[group], dtype=float)
        if stats.onward is not None:  # linear corridors: the hazards' exact MAP
            part = slice(offset, offset + n)
            lengths[group] = _linear_lengths(stats.lengths[part], stats.onward[part], alpha, before)
        else:
            lengths[group] = _normalise(stats.lengths[offset : offset + n] + alpha, before)
    return ModelParams(
        lengths=lengths,
        sensor=_normalise(stats.sensor + priors.sensor, previous.sensor),
        actuator=_normalise(stats.actuator + priors.actuator, previous.actuator),
    )


def log_prior(params: ModelParams, priors: Priors) -> float:
    """log of the (unnormalised) Dirichlet prior density: sum of pseudo-count x log p."""

    def term(alpha: np.ndarray, p: np.ndarray) -> float:
        alpha = np.asarray(alpha, dtype=float)
        used = alpha > 0
        if not used.any():
            return 0.0
        with np.errstate(divide="ignore"):
            return float((alpha[used] * np.log(np.asarray(p, dtype=float)[used])).sum())

    total = term(priors.sensor, params.sensor) + term(priors.actuator, params.actuator)
    for group, pmf in params.lengths.items():
        total += term(priors.length_prior(group, len(pmf)), pmf)
    return total


@dataclass
class ConvergenceMonitor:
    """Decides when EM stops; warns when the objective drops (EM never lowers it).

    tol: converged once an iteration changes the objective by less than this.
    max_iter: the most EM iterations (M-steps) to run.
    history: the objective after each E-step, the first under the starting parameters.
    """

    tol: float = 1e-2
    max_iter: int = 100
    history: list[float] = field(default_factory=list)

    def report(self, objective: float) -> None:
        if self.history and objective < self.history[-1] - max(1e-8, 1e-10 * abs(objective)):
            drop = self.history[-1] - objective
            warnings.warn(
                f"EM objective dropped by {drop:.3g} at iteration {self.iterations} "
                f"({self.history[-1]:.6g} -> {objective:.6g})",
                RuntimeWarning,
                stacklevel=2,
            )
        self.history.append(objective)

    @property
    def iterations(self) -> int:
        """EM iterations done: M-steps whose result has been evaluated."""
        return max(0, len(self.history) - 1)

    @property
    def converged(self) -> bool:
        return len(self.history) >= 2 and abs(self.history[-1] - self.history[-2]) < self.tol

    @property
    def done(self) -> bool:
        return self.converged or self.iterations >= self.max_iter


@dataclass(frozen=True)
class BaumWelchResult:
    """The fitted parameters and how the fit went.

    log_likelihood is of the traces under `params`; objective adds the log-prior.
    """

    params: ModelParams
    log_likelihood: float
    objective: float
    iterations: int
    converged: bool
    history: tuple[float, ...]
    seconds: float
    steps: int
    dropped: int
    """Steps no state could explain under `params`, left out of learning."""
    previous: ModelParams
    """The parameters one EM iteration before `params` (the same when none was run)."""
    stopped: bool = False
    """Whether `stop` ended the fit before convergence."""
    counts: SufficientStats | None = None
    """The expected counts of the last E-step (under `params`)."""


ProgressFn = Callable[[int, float], None]


def expected_counts(
    pomdp: Pomdp,
    params: ModelParams,
    traces: Sequence[Trace],
    initial: np.ndarray | None = None,
    plan: EStepPlan | None = None,
) -> SufficientStats:
    """The E-step over several traces, each starting from belief `initial` (uniform).

    A step that no state can explain (the robot did what the map does not allow, e.g.
    drove into a room) is left out: the trace is learned from up to it and, with the
    start pose unknown again, after it (`SufficientStats.dropped` counts them).
    """
    counts = e_step(model_arrays(pomdp, params), traces, plan or EStepPlan(), initial)
    return pool_counts(pomdp, counts)


def baum_welch(
    pomdp: Pomdp,
    params: ModelParams,
    traces: Sequence[Trace],
    priors: Priors | None = None,
    max_iter: int = 100,
    tol: float = 1e-2,
    progress: ProgressFn | None = None,
    initial: np.ndarray | None = None,
    stop: Callable[[ModelParams, ModelParams], bool] | None = None,
    plan: EStepPlan | None = None,
) -> BaumWelchResult:
    """Fit `params` to `traces` by extended Baum-Welch, starting from `params`.

    Each iteration is an M-step followed by the E-step of its result, which gives the new
    parameters' log-likelihood; so `log_likelihood` always belongs to the returned `params`,
    at the cost of one E-step more than M-steps. `max_iter` caps the M-steps.
    """
    priors = priors or Priors()
    monitor = ConvergenceMonitor(tol=tol, max_iter=max_iter)
    started = time.perf_counter()
    previous, stopped = params, False
    while True:
        stats = expected_counts(pomdp, params, traces, initial, plan)
        objective = stats.log_likelihood + log_prior(params, priors)
        monitor.report(objective)
        if progress is not None:
            progress(monitor.iterations, stats.log_likelihood)
        if monitor.done:
            break
        if stop is not None and monitor.iterations and stop(previous, params):
            stopped = True
            break
        previous, params = params, m_step(pomdp, stats, priors, params)
    if not math.isfinite(objective):
        log.warning("Baum-Welch objective is not finite: %s", objective)
    return BaumWelchResult(
        params=params,
        log_likelihood=stats.log_likelihood,
        objective=objective,
        iterations=monitor.iterations,
        converged=monitor.converged,
        history=tuple(monitor.history),
        seconds=time.perf_counter() - started,
        steps=stats.steps,
        dropped=stats.dropped,
        previous=previous,
        stopped=stopped,
        counts=stats,
    )
