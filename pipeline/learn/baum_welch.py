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

`BaumWelchProblem` names those steps as the hooks of the one EM loop (`pipeline.learn.em`);
the fleet's joint model plugs the same pieces (`length_m_step`, `model_m_step`) into it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.learn.em import ConvergenceMonitor, EMFit, run_em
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
    "length_m_step",
    "model_m_step",
    "log_prior",
    "BaumWelchProblem",
    "baum_welch",
]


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


def length_m_step(
    pomdp: Pomdp, stats: SufficientStats, priors: Priors, previous: Mapping[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """New length distributions: expected counts plus prior pseudo-counts, per group."""
    lengths = {}
    for group, offset in pomdp.length_offset.items():
        n = pomdp.bounds[group].n_chains
        alpha = priors.length_prior(group, n)
        before = np.asarray(previous[group], dtype=float)
        if stats.onward is not None:  # linear corridors: the hazards' exact MAP
            part = slice(offset, offset + n)
            lengths[group] = _linear_lengths(stats.lengths[part], stats.onward[part], alpha, before)
        else:
            lengths[group] = _normalise(stats.lengths[offset : offset + n] + alpha, before)
    return lengths


def model_m_step(
    stats: SufficientStats, priors: Priors, previous: ModelParams
) -> tuple[np.ndarray, np.ndarray]:
    """New sensor and actuator models: expected counts plus pseudo-counts, per row."""
    return (
        _normalise(stats.sensor + priors.sensor, previous.sensor),
        _normalise(stats.actuator + priors.actuator, previous.actuator),
    )


def m_step(
    pomdp: Pomdp, stats: SufficientStats, priors: Priors, previous: ModelParams
) -> ModelParams:
    """New parameters: expected counts plus prior pseudo-counts, normalised per tie."""
    sensor, actuator = model_m_step(stats, priors, previous)
    return ModelParams(
        lengths=length_m_step(pomdp, stats, priors, previous.lengths), sensor=sensor, actuator=actuator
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


@dataclass(frozen=True)
class BaumWelchProblem:
    """The extended Baum-Welch as hooks of the EM loop: traces (each starting from belief
    `initial`, uniform if None) under one set of parameters, Dirichlet `priors`."""

    pomdp: Pomdp
    traces: Sequence[Trace]
    priors: Priors
    initial: np.ndarray | None = None
    plan: EStepPlan | None = None

    def e_step(self, params: ModelParams) -> SufficientStats:
        return expected_counts(self.pomdp, params, self.traces, self.initial, self.plan)

    def m_step(self, stats: SufficientStats, params: ModelParams) -> ModelParams:
        return m_step(self.pomdp, stats, self.priors, params)

    def objective(self, stats: SufficientStats, params: ModelParams) -> float:
        return stats.log_likelihood + log_prior(params, self.priors)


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
    """Fit `params` to `traces` by extended Baum-Welch, starting from `params` (`run_em`
    on a `BaumWelchProblem`): `log_likelihood` always belongs to the returned `params`;
    `max_iter` caps the M-steps."""
    problem = BaumWelchProblem(pomdp, traces, priors or Priors(), initial, plan)
    fit = run_em(
        problem, params, max_iter=max_iter, tol=tol, stop=stop,
        progress=None if progress is None else (lambda k, stats: progress(k, stats.log_likelihood)),
    )
    return _result(fit)


def _result(fit: EMFit[ModelParams, SufficientStats]) -> BaumWelchResult:
    """The record of a fit of the extended Baum-Welch."""
    return BaumWelchResult(
        params=fit.params,
        log_likelihood=fit.stats.log_likelihood,
        objective=fit.objective,
        iterations=fit.iterations,
        converged=fit.converged,
        history=tuple(fit.monitor.history),
        seconds=fit.seconds,
        steps=fit.stats.steps,
        dropped=fit.stats.dropped,
        previous=fit.previous,
        stopped=fit.stopped,
        counts=fit.stats,
    )
