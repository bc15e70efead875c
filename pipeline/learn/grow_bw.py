"""GROW-BW (paper section 5): Baum-Welch inside a loop that grows the length bounds.

Baum-Welch fits probabilities but never the structure, and the possible lengths of a
corridor are structure. GROW-BW starts every group with a short range and grows it where
the learned distribution says the true length may lie beyond:

1. lmax(g) := lmin(g) + X + 1, and p_g uniform over [lmin, lmax] (the longest chain
   open-ended, so every length >= lmin stays possible: its self-transition has
   probability Q).
2. Compile the POMDP; run the extended Baum-Welch on all traces.
3. For each group g, if Pr(l >= lmax(g) - Y) > P (the mass at the top of the range, the
   open-ended chain included), grow lmax(g) by Z + 1, up to the cap.
4. Repeat from 2 until no group grows.

With X = 0, Y = 0, Z = 1, P = Q = 0.05 and lmin = 2 it starts at lmax = 3 and grows by
2 m, as in the paper's experiment; our default Q is 0.5 (`GrowSettings`), which made
fewer mistakes over 16 seeds of koenig96 (see the README). Each Baum-Welch call starts
warm from the last one: sensor and actuator models as learned, and the length
probabilities mapped onto the grown range (`regrid_lengths`). Small P and larger X, Y
and Z make it less myopic (section 5).

`grow_rounds` is these rounds for any learning problem whose EM is given as hooks
(`pipeline.learn.em`): `learn` runs it on one set of traces (GROW-BW, or with `growing`
off the extended Baum-Welch alone on fixed bounds [2, 14]); the fleet runs it on every
robot's traces with the site's lengths shared (`pipeline.fleet.learner`). The ranges
themselves (start, growth, floors, regridding) are in `pipeline.learn.ranges`.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Generic, Protocol, TypeVar

import numpy as np

from pipeline.learn.baum_welch import BaumWelchProblem, SufficientStats
from pipeline.learn.em import EMFit, EMProblem, run_em
from pipeline.learn.estep import DEFAULT_MEMORY_MB, EStepPlan, default_workers, plan_e_step
from pipeline.learn.ranges import (
    fixed_bounds,
    grow_bounds,
    initial_bounds,
    initial_params,
    make_priors,
    raise_floors,
    regrid_counts,
    regrid_lengths,
)
from pipeline.model.params import LengthBounds, ModelParams
from pipeline.model.pomdp import Pomdp, compile_pomdp, estimate_pomdp_size, require_fits
from pipeline.model.topomap import TopoMap
from pipeline.model.traces import Trace
from pipeline.settings import GrowSettings, LearnSettings

__all__ = [
    "GrowSettings",
    "LearnSettings",
    "RoundRecord",
    "LearnResult",
    "Grown",
    "grow_rounds",
    "out_of_rounds",
    "learn",
    "transition_iterations",
]


@dataclass(frozen=True)
class RoundRecord:
    """One Baum-Welch call of a run: its model's size and how the fit went."""

    round: int
    bounds: Mapping[str, LengthBounds]
    states: int
    transitions: int
    iterations: int
    log_likelihood: float
    seconds: float
    grown: tuple[str, ...]
    plan: EStepPlan = EStepPlan()
    dropped: int = 0
    """Steps no state could explain under the round's final parameters, left out."""
    raised: tuple[str, ...] = ()
    """Groups whose floor rose after the round."""


def transition_iterations(rounds: Iterable[RoundRecord]) -> int:
    """The E-step work of Baum-Welch rounds a step: each one's transitions times its EM
    iterations, summed (times the steps, the transition-steps they took)."""
    return sum(r.transitions * r.iterations for r in rounds)


@dataclass(frozen=True)
class LearnResult:
    """A learned model and the record of how it was learned."""

    pomdp: Pomdp
    params: ModelParams
    rounds: tuple[RoundRecord, ...]
    settings: LearnSettings
    seconds: float
    steps: int
    traces: int
    first_t_ns: int = 0
    last_t_ns: int = 0

    @property
    def iterations(self) -> int:
        return sum(r.iterations for r in self.rounds)

    @property
    def transition_iterations(self) -> int:
        """Its E-step work a step: each round's transitions times its EM iterations, summed."""
        return transition_iterations(self.rounds)

    @property
    def log_likelihood(self) -> float:
        return self.rounds[-1].log_likelihood


def out_of_rounds(round_no: int, grown: Sequence[str], settings: LearnSettings) -> bool:
    """True, with a warning, when the last allowed round still wants to grow: the model
    then stays as fitted, on the bounds it was fitted on."""
    if round_no < settings.grow.max_rounds:
        return False
    warnings.warn(
        f"GROW-BW stopped after {round_no} rounds with {len(grown)} group(s) still growing "
        f"({', '.join(grown)}): their lengths may lie beyond their bounds",
        stacklevel=3,
    )
    return True


ProgressFn = Callable[[str], None]


class LengthParams(Protocol):
    """Parameters with a length distribution per group (a dataclass: the rounds replace
    `lengths` when the ranges change)."""

    __dataclass_fields__: ClassVar[dict[str, Any]]

    @property
    def lengths(self) -> Mapping[str, np.ndarray]: ...


class LengthStats(Protocol):
    """E-step counts with the length counts pooled, flat in `Pomdp.length_offset` order."""

    @property
    def lengths(self) -> np.ndarray: ...

    @property
    def log_likelihood(self) -> float: ...

    @property
    def steps(self) -> int: ...

    @property
    def dropped(self) -> int: ...


P = TypeVar("P", bound=LengthParams)
S = TypeVar("S", bound=LengthStats)

ProblemFor = Callable[[Pomdp, EStepPlan], EMProblem[P, S]]
"""The EM problem of one round: its model compiled on the round's bounds (`pomdp.bounds`),
its priors on those bounds, its E-step on the plan."""


@dataclass(frozen=True)
class Grown(Generic[P, S]):
    """Where GROW-BW's rounds ended: the last round's model and fit, and every round's record."""

    pomdp: Pomdp
    fit: EMFit[P, S]
    rounds: tuple[RoundRecord, ...]

    @property
    def params(self) -> P:
        return self.fit.params

    @property
    def bounds(self) -> Mapping[str, LengthBounds]:
        return self.pomdp.bounds


def _growth_is_due(
    topomap: TopoMap, bounds: Mapping[str, LengthBounds], settings: LearnSettings
) -> Callable[[LengthParams, LengthParams], bool]:
    """Stop a Baum-Welch call once some group's top mass exceeds P and is still rising:
    the call would end in growth, and EM in a model known to be too small is wasted."""

    def due(previous: LengthParams, current: LengthParams) -> bool:
        return bool(grow_bounds(topomap, bounds, current.lengths, settings, previous.lengths)[1])

    return due


def grow_rounds(
    topomap: TopoMap,
    bounds: Mapping[str, LengthBounds],
    params: P,
    problem_for: ProblemFor[P, S],
    settings: LearnSettings,
    longest: int,
    q: float | None = None,
    growing: bool = True,
    progress: ProgressFn | None = None,
    share: int = 1,
) -> Grown[P, S]:
    """GROW-BW's rounds from `bounds` and `params`: compile, fit by EM (`run_em` on the
    round's problem), grow the ranges whose top mass exceeds P and raise the floors below
    what the counts leave, carry the lengths onto the new ranges, until no group grows.

    `longest` (steps of the longest trace) and the settings' budget plan the E-step; `q`
    (default `settings.grow.q`) is the open-ended chain's self-transition. With `growing`
    off it is one Baum-Welch call on `bounds`. Early growth (`settings.early_growth`)
    ends a call as soon as its growth is certain. `share`: learners running side by side,
    among which the cores and the E-step's memory are divided (the model-size check
    still takes the whole budget, so the models are those of a learner alone).
    """
    q = settings.grow.q if q is None else q
    rounds: list[RoundRecord] = []
    for round_no in range(1, settings.grow.max_rounds + 1):
        size = estimate_pomdp_size(topomap, bounds, settings.corridor_model)
        require_fits(size, settings.memory_mb or DEFAULT_MEMORY_MB, topomap.source)
        pomdp = compile_pomdp(topomap, bounds, q=q, corridor_model=settings.corridor_model)
        plan = plan_e_step(
            pomdp.n_states, pomdp.n_transitions, longest, (settings.memory_mb or DEFAULT_MEMORY_MB) / share,
            max(1, (settings.workers or default_workers()) // share), settings.e_step,
        )
        fit = run_em(
            problem_for(pomdp, plan),
            params,
            max_iter=settings.iterations,
            tol=settings.tol,
            stop=_growth_is_due(topomap, bounds, settings) if growing and settings.early_growth else None,
        )
        params = fit.params
        new_bounds, grown = (
            grow_bounds(
                topomap, bounds, params.lengths, settings,
                rising_from=fit.previous.lengths if fit.stopped else None,
            )
            if growing
            else (dict(bounds), ())
        )
        last = not grown or out_of_rounds(round_no, grown, settings)
        raised: tuple[str, ...] = ()
        floors = new_bounds
        if not last:
            counted = pomdp.unflatten_lengths(fit.stats.lengths)
            floors, raised = raise_floors(
                topomap, new_bounds,
                {g: regrid_counts(n, bounds[g], new_bounds[g]) for g, n in counted.items()}, settings,
            )
        rounds.append(
            RoundRecord(
                round=round_no,
                bounds=dict(bounds),
                states=pomdp.n_states,
                transitions=pomdp.n_transitions,
                iterations=fit.iterations,
                log_likelihood=fit.stats.log_likelihood,
                seconds=fit.seconds,
                grown=grown,
                plan=plan,
                dropped=fit.stats.dropped,
                raised=raised,
            )
        )
        if progress is not None:
            progress(
                f"round {round_no}: {pomdp.n_states} states, {fit.iterations} EM iterations, "
                f"log-likelihood {fit.stats.log_likelihood:.2f}"
                + (f", {fit.stats.dropped} unexplained step(s) left out" if fit.stats.dropped else "")
                + (f", growing {len(grown)} group(s)" if grown else "")
            )
        if last:
            break
        params = replace(
            params,
            lengths={
                g: regrid_lengths(pmf, bounds[g], floors[g]) if g in grown or g in raised else pmf
                for g, pmf in params.lengths.items()
            },
        )
        bounds = floors
    return Grown(pomdp, fit, tuple(rounds))


def learn(
    topomap: TopoMap,
    traces: Sequence[Trace],
    settings: LearnSettings | None = None,
    progress: ProgressFn | None = None,
    start: Mapping[str, float] | None = None,
    share: int = 1,
) -> LearnResult:
    """Learn distance, sensor and actuator models from traces, by GROW-BW or plain BW.

    `start` (group -> metres) starts the search from a hypothesis instead of the map's
    guesses; it shapes the first bounds and lengths only, never the priors. `share`: how
    many learners run side by side with this one (`grow_rounds`)."""
    settings = settings or LearnSettings()
    if settings.algorithm not in ("grow-bw", "bw"):
        msg = f"unknown algorithm {settings.algorithm!r} (use grow-bw or bw)"
        raise ValueError(msg)
    started = time.perf_counter()
    growing = settings.algorithm == "grow-bw"
    bounds = initial_bounds(topomap, settings, start) if growing else fixed_bounds(topomap, settings)

    def problem_for(pomdp: Pomdp, plan: EStepPlan) -> BaumWelchProblem:
        return BaumWelchProblem(pomdp, traces, make_priors(topomap, pomdp.bounds, settings), plan=plan)

    grown: Grown[ModelParams, SufficientStats] = grow_rounds(
        topomap,
        bounds,
        initial_params(topomap, bounds, settings, start),
        problem_for,
        settings,
        longest=max((len(t) for t in traces), default=0),
        growing=growing,
        progress=progress,
        share=share,
    )
    return LearnResult(
        pomdp=grown.pomdp,
        params=grown.params,
        rounds=grown.rounds,
        settings=settings,
        seconds=time.perf_counter() - started,
        steps=sum(len(t) for t in traces),
        traces=len(traces),
        first_t_ns=min((int(t.t_ns[0]) for t in traces if len(t)), default=0),
        last_t_ns=max((int(t.t_ns[-1]) for t in traces if len(t)), default=0),
    )
