"""Length ranges: where GROW-BW starts each group's range, when it grows or its floor rises,
how a length distribution (or its counts) is carried onto a new range, and the starting
model and priors on a range.

A group's range is `LengthBounds(lmin, lmax, open_ended)`: chains of lmin..lmax, the
longest open-ended (every length >= lmax possible) unless lmax is the map's hard bound.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from pipeline.model.params import (
    LengthBounds,
    ModelParams,
    Priors,
    factory_actuator_model,
    factory_sensor_model,
    sketch_lengths,
    uniform_lengths,
)
from pipeline.model.topomap import LengthGroup, TopoMap
from pipeline.settings import LearnSettings

__all__ = [
    "initial_bounds",
    "fixed_bounds",
    "grow_bounds",
    "top_mass",
    "raise_floors",
    "length_guess",
    "regrid_lengths",
    "regrid_counts",
    "initial_params",
    "make_priors",
]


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
