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

`learn` runs either GROW-BW or the extended Baum-Welch alone on fixed bounds [2, 14].
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.learn.baum_welch import BaumWelchResult, baum_welch
from pipeline.learn.estep import EStepPlan, plan_e_step
from pipeline.model.params import (
    LengthBounds,
    ModelParams,
    Priors,
    factory_actuator_model,
    factory_sensor_model,
    sketch_lengths,
    uniform_lengths,
)
from pipeline.model.pomdp import Pomdp, compile_pomdp
from pipeline.settings import GrowSettings, LearnSettings
from pipeline.model.topomap import LengthGroup, TopoMap
from pipeline.model.traces import Trace

__all__ = [
    "GrowSettings",
    "LearnSettings",
    "RoundRecord",
    "LearnResult",
    "initial_bounds",
    "fixed_bounds",
    "grow_bounds",
    "top_mass",
    "raise_floors",
    "length_guess",
    "regrid_lengths",
    "regrid_counts",
    "out_of_rounds",
    "initial_params",
    "make_priors",
    "learn",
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
    def log_likelihood(self) -> float:
        return self.rounds[-1].log_likelihood


def _lmin(group: LengthGroup, settings: LearnSettings) -> int:
    return group.min_m if group.min_m is not None else min(settings.min_m, _cap(group, settings))


def _cap(group: LengthGroup, settings: LearnSettings) -> int:
    return group.max_m if group.max_m is not None else max(settings.cap_m, 2)


def _bounds(lmin: int, lmax: int, group: LengthGroup) -> LengthBounds:
    """Bounds [lmin, lmax]; open-ended unless lmax is the map's hard bound."""
    hard = group.max_m is not None and lmax >= group.max_m
    lmax = max(lmax, lmin + 1) if not hard else lmax
    return LengthBounds(lmin, lmax, open_ended=not hard)


def fixed_bounds(topomap: TopoMap, settings: LearnSettings) -> dict[str, LengthBounds]:
    """Plain Baum-Welch's bounds: [min_m, max_m] for every group the map leaves open."""
    return {g.name: _bounds(_lmin(g, settings), _cap(g, settings), g) for g in topomap.groups}


def length_guess(group: LengthGroup, settings: LearnSettings) -> tuple[float, float] | None:
    """The map's guess of a group's length and its relative spread: a person's sketch_m
    (spread 20 %), else the length the sketch coordinates draw (25 %: they are rough)."""
    if group.sketch_m is not None:
        return group.sketch_m, 0.2
    if settings.use_xy and group.xy_m is not None:
        return group.xy_m, 0.25
    return None


def initial_bounds(
    topomap: TopoMap, settings: LearnSettings, start: Mapping[str, float] | None = None
) -> dict[str, LengthBounds]:
    """GROW-BW's start: lmax = lmin + X + 1, stretched to cover a guessed length (a
    starting hypothesis in `start`, group -> metres, else the map's)."""
    out = {}
    for g in topomap.groups:
        lmin, cap = _lmin(g, settings), _cap(g, settings)
        lmax = lmin + settings.grow.x + 1
        guess = _start_guess(g, settings, start)
        if guess is not None:
            lmax = max(lmax, int(math.ceil(guess[0])) + 2)
        out[g.name] = _bounds(lmin, min(lmax, cap), g)
    return out


def top_mass(pmf: np.ndarray, bounds: LengthBounds, y: int) -> float:
    """Pr(l >= lmax - Y): the mass at the top of the range, the open-ended chain included."""
    return float(np.asarray(pmf)[bounds.lengths >= bounds.lmax - y].sum())


def grow_bounds(
    topomap: TopoMap,
    bounds: Mapping[str, LengthBounds],
    lengths: Mapping[str, np.ndarray],
    settings: LearnSettings,
    rising_from: Mapping[str, np.ndarray] | None = None,
) -> tuple[dict[str, LengthBounds], tuple[str, ...]]:
    """Step 3: grow every group whose top mass Pr(l >= lmax - Y) exceeds P.

    With `rising_from` (the lengths one EM iteration earlier), a group grows only if its
    top mass is also not falling: the test that lets a Baum-Welch call stop early.
    """
    grow = settings.grow
    out, grown = dict(bounds), []
    for g in topomap.groups:
        b = bounds[g.name]
        cap = _cap(g, settings)
        if not b.open_ended or b.lmax >= cap:
            continue
        top = top_mass(lengths[g.name], b, grow.y)
        if top <= grow.p:
            continue
        if rising_from is not None and top < top_mass(rising_from[g.name], b, grow.y):
            continue
        out[g.name] = _bounds(b.lmin, min(b.lmax + grow.z + 1, cap), g)
        grown.append(g.name)
    return out, tuple(grown)


def raise_floors(
    topomap: TopoMap,
    bounds: Mapping[str, LengthBounds],
    counts: Mapping[str, np.ndarray],
    settings: LearnSettings,
) -> tuple[dict[str, LengthBounds], tuple[str, ...]]:
    """The other side of growing: raise lmin(g) above the lowest lengths when the traces
    (the expected counts of the last E-step, not the prior's pseudo-counts) give all of
    them together less than `prune_mass` of the group's traversals, so the model's size
    follows the remaining uncertainty, not the length. A floor stays below the most
    counted length."""
    out, raised = dict(bounds), []
    if settings.prune_mass <= 0:
        return out, ()
    for g in topomap.groups:
        b = bounds[g.name]
        n = np.asarray(counts[g.name], dtype=float)
        if n.sum() <= 0:
            continue
        below = (np.cumsum(n) - n) / n.sum()  # share of the lengths below each length
        k = int(np.flatnonzero(below <= settings.prune_mass)[-1])
        k = min(k, int(np.argmax(n)) - 1, b.n_chains - 2)
        if k > 0:
            out[g.name] = LengthBounds(b.lmin + k, b.lmax, b.open_ended)
            raised.append(g.name)
    return out, tuple(raised)


def regrid_lengths(
    pmf: np.ndarray, old: LengthBounds, new: LengthBounds, smooth: float = 0.01
) -> np.ndarray:
    """Map a length distribution onto new bounds, for a warm start.

    Lengths in both ranges keep their probability. The mass of an open-ended chain that now
    stands below lmax is spread evenly over the lengths it grew into: the old geometric
    tail was a device of Q, not a belief, and Baum-Welch cannot revive a probability that
    is (nearly) zero. A little uniform mass keeps every new length reachable.
    """
    pmf = np.asarray(pmf, dtype=float)
    out = np.zeros(new.n_chains)
    for k, length in enumerate(old.lengths):
        if old.open_ended and length == old.lmax and new.lmax > old.lmax:
            span = (new.lengths >= length)
            out[span] += pmf[k] / span.sum()
        elif new.lmin <= length <= new.lmax:
            out[length - new.lmin] += pmf[k]
        elif length > new.lmax:
            out[-1] += pmf[k]
        else:
            out[0] += pmf[k]
    out = out / out.sum() if out.sum() > 0 else uniform_lengths(new)
    return (1.0 - smooth) * out + smooth * uniform_lengths(new)


def regrid_counts(counts: np.ndarray, old: LengthBounds, new: LengthBounds) -> np.ndarray:
    """Counts of lengths carried onto new bounds, their total kept (the open chain's
    spread over its growth)."""
    total = float(np.sum(counts))
    if total <= 0:
        return np.zeros(new.n_chains)
    return total * regrid_lengths(np.asarray(counts) / total, old, new, smooth=0.0)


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


def _start_guess(
    group: LengthGroup, settings: LearnSettings, start: Mapping[str, float] | None
) -> tuple[float, float] | None:
    """Where a run starts a group: its starting hypothesis (spread 10 %), else the map's guess."""
    if start is not None and group.name in start:
        return float(start[group.name]), 0.1
    return length_guess(group, settings)


def _base_lengths(
    group: LengthGroup,
    bounds: LengthBounds,
    settings: LearnSettings,
    start: Mapping[str, float] | None = None,
) -> np.ndarray:
    guess = _start_guess(group, settings, start)
    if guess is not None:
        return sketch_lengths(bounds, *guess)
    return uniform_lengths(bounds)


def initial_params(
    topomap: TopoMap,
    bounds: Mapping[str, LengthBounds],
    settings: LearnSettings | None = None,
    start: Mapping[str, float] | None = None,
) -> ModelParams:
    """Factory sensor and actuator models; uniform (or guessed, or hypothesised) lengths."""
    settings = settings or LearnSettings()
    return ModelParams(
        lengths={g.name: _base_lengths(g, bounds[g.name], settings, start) for g in topomap.groups},
        sensor=factory_sensor_model(),
        actuator=factory_actuator_model(),
    )


def make_priors(
    topomap: TopoMap, bounds: Mapping[str, LengthBounds], settings: LearnSettings
) -> Priors:
    """Dirichlet pseudo-counts centred on the factory models and the map's sketches."""
    return Priors(
        lengths={
            g.name: settings.length_prior * _base_lengths(g, bounds[g.name], settings)
            for g in topomap.groups
        },
        sensor=settings.sensor_prior * factory_sensor_model(),
        actuator=settings.actuator_prior * factory_actuator_model(),
    )


ProgressFn = Callable[[str], None]


def _growth_is_due(
    topomap: TopoMap, bounds: Mapping[str, LengthBounds], settings: LearnSettings
) -> Callable[[ModelParams, ModelParams], bool]:
    """Stop a Baum-Welch call once some group's top mass exceeds P and is still rising:
    the call would end in growth, and EM in a model known to be too small is wasted."""

    def due(previous: ModelParams, current: ModelParams) -> bool:
        return bool(grow_bounds(topomap, bounds, current.lengths, settings, previous.lengths)[1])

    return due


def learn(
    topomap: TopoMap,
    traces: Sequence[Trace],
    settings: LearnSettings | None = None,
    progress: ProgressFn | None = None,
    start: Mapping[str, float] | None = None,
) -> LearnResult:
    """Learn distance, sensor and actuator models from traces, by GROW-BW or plain BW.

    `start` (group -> metres) starts the search from a hypothesis instead of the map's
    guesses; it shapes the first bounds and lengths only, never the priors."""
    settings = settings or LearnSettings()
    if settings.algorithm not in ("grow-bw", "bw"):
        msg = f"unknown algorithm {settings.algorithm!r} (use grow-bw or bw)"
        raise ValueError(msg)
    started = time.perf_counter()
    growing = settings.algorithm == "grow-bw"
    bounds = initial_bounds(topomap, settings, start) if growing else fixed_bounds(topomap, settings)
    params = initial_params(topomap, bounds, settings, start)
    rounds: list[RoundRecord] = []
    for round_no in range(1, settings.grow.max_rounds + 1):
        pomdp = compile_pomdp(topomap, bounds, q=settings.grow.q, corridor_model=settings.corridor_model)
        plan = plan_e_step(
            pomdp.n_states,
            pomdp.n_transitions,
            max((len(t) for t in traces), default=0),
            settings.memory_mb,
            settings.workers,
            settings.e_step,
        )
        fit: BaumWelchResult = baum_welch(
            pomdp,
            params,
            traces,
            priors=make_priors(topomap, bounds, settings),
            max_iter=settings.iterations,
            tol=settings.tol,
            stop=_growth_is_due(topomap, bounds, settings) if growing and settings.early_growth else None,
            plan=plan,
        )
        params = fit.params
        new_bounds, grown = (
            grow_bounds(
                topomap,
                bounds,
                params.lengths,
                settings,
                rising_from=fit.previous.lengths if fit.stopped else None,
            )
            if growing
            else (bounds, ())
        )
        rounds.append(
            RoundRecord(
                round=round_no,
                bounds=dict(bounds),
                states=pomdp.n_states,
                transitions=pomdp.n_transitions,
                iterations=fit.iterations,
                log_likelihood=fit.log_likelihood,
                seconds=fit.seconds,
                grown=grown,
                plan=plan,
            )
        )
        if progress is not None:
            progress(
                f"round {round_no}: {pomdp.n_states} states, {fit.iterations} EM iterations, "
                f"log-likelihood {fit.log_likelihood:.2f}"
                + (f", growing {len(grown)} group(s)" if grown else "")
            )
        if not grown or out_of_rounds(round_no, grown, settings):
            break
        counted = pomdp.unflatten_lengths(fit.counts.lengths)
        floors, raised = raise_floors(
            topomap, new_bounds, {g: regrid_counts(n, bounds[g], new_bounds[g]) for g, n in counted.items()}, settings
        )
        params = params.with_lengths(
            {
                g: regrid_lengths(pmf, bounds[g], floors[g]) if g in grown or g in raised else pmf
                for g, pmf in params.lengths.items()
            }
        )
        bounds = floors
    return LearnResult(
        pomdp=pomdp,
        params=params,
        rounds=tuple(rounds),
        settings=settings,
        seconds=time.perf_counter() - started,
        steps=sum(len(t) for t in traces),
        traces=len(traces),
        first_t_ns=min((int(t.t_ns[0]) for t in traces if len(t)), default=0),
        last_t_ns=max((int(t.t_ns[-1]) for t in traces if len(t)), default=0),
    )
