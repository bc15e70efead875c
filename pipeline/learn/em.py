"""The one EM loop, after hmmlearn's `fit`: the E-step and the M-step are hooks of a model
object, one `ConvergenceMonitor` decides when to stop.

A learning problem is anything with three methods (`EMProblem`):

- `e_step(params)`: expected counts of the data under `params` (the sufficient statistics,
  with their log-likelihood and how many steps were counted or left out);
- `m_step(stats, params)`: new parameters from those counts (and the problem's priors);
- `objective(stats, params)`: what EM climbs, the log-likelihood plus the log-prior.

Plain Baum-Welch on one robot's traces (`pipeline.learn.baum_welch.BaumWelchProblem`) and
the fleet's joint model (the site's lengths shared, each robot's sensor and actuator models
its own: `pipeline.fleet.learner.FleetProblem`) are two such problems; `run_em` is the loop
they both run, and GROW-BW's rounds (`pipeline.learn.grow_bw.grow_rounds`) call it once per
length range.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, Protocol, TypeVar

__all__ = ["Stats", "EMProblem", "ConvergenceMonitor", "EMFit", "run_em"]

log = logging.getLogger(__name__)


class Stats(Protocol):
    """What the loop reads of an E-step's counts."""

    @property
    def log_likelihood(self) -> float: ...

    @property
    def steps(self) -> int: ...

    @property
    def dropped(self) -> int: ...


P = TypeVar("P")
S = TypeVar("S", bound=Stats)


class EMProblem(Protocol[P, S]):
    """A model EM can fit: its E-step, its M-step and the objective they climb."""

    def e_step(self, params: P) -> S: ...

    def m_step(self, stats: S, params: P) -> P: ...

    def objective(self, stats: S, params: P) -> float: ...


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
class EMFit(Generic[P, S]):
    """Where EM ended: the parameters, the counts of the last E-step (under `params`) and
    the parameters one iteration before (the same when none was run)."""

    params: P
    stats: S
    previous: P
    objective: float
    monitor: ConvergenceMonitor
    stopped: bool
    """Whether `stop` ended the fit before convergence."""
    seconds: float

    @property
    def iterations(self) -> int:
        return self.monitor.iterations

    @property
    def converged(self) -> bool:
        return self.monitor.converged


def run_em(
    problem: EMProblem[P, S],
    params: P,
    max_iter: int = 100,
    tol: float = 1e-2,
    stop: Callable[[P, P], bool] | None = None,
    progress: Callable[[int, S], None] | None = None,
) -> EMFit[P, S]:
    """Fit `params` by EM, starting from them.

    Each iteration is an M-step followed by the E-step of its result, which gives the new
    parameters' objective; so the returned counts and objective always belong to the
    returned parameters, at the cost of one E-step more than M-steps. `max_iter` caps the
    M-steps; `stop(previous, current)`, asked after every iteration, may end the fit early
    (GROW-BW's range known to be too small); `progress(iterations, stats)` hears of every
    E-step.
    """
    monitor = ConvergenceMonitor(tol=tol, max_iter=max_iter)
    started = time.perf_counter()
    previous, stopped = params, False
    while True:
        stats = problem.e_step(params)
        objective = problem.objective(stats, params)
        monitor.report(objective)
        if progress is not None:
            progress(monitor.iterations, stats)
        if monitor.done:
            break
        if stop is not None and monitor.iterations and stop(previous, params):
            stopped = True
            break
        previous, params = params, problem.m_step(stats, params)
    if not math.isfinite(objective):
        log.warning("EM objective is not finite: %s", objective)
    return EMFit(params, stats, previous, objective, monitor, stopped, time.perf_counter() - started)
