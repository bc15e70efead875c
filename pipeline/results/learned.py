"""The learned results as the tables of CONTRACT section 5."""

from __future__ import annotations

import resource
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.learn.grow_bw import LearnResult, LearnSettings
from pipeline.learn.ranges import length_guess
from pipeline.model.params import Action, LengthBounds, ModelParams, Outcome, Report, Sensor, SensorClass
from pipeline.model.pomdp import Pomdp
from pipeline.model.symmetry import group_symmetries
from pipeline.model.topomap import TopoMap
from pipeline.results.fine_lengths import FineLength, fine_lengths
from pipeline.tables import make_table

__all__ = [
    "most_probable_length",
    "exact_length_probabilities",
    "exact_length_probability",
    "symmetric_probabilities",
    "prior_symmetries",
    "corridors_table",
    "corridor_lengths_table",
    "sensor_model_table",
    "actuator_model_table",
    "runs_table",
    "peak_rss_mb",
    "RunInfo",
    "rounds_table",
]


def exact_length_probabilities(pmf: np.ndarray, bounds: LengthBounds, q: float) -> np.ndarray:
    """p(length = l) for l in lmin..lmax: the open-ended chain's mass times (1 - Q) at lmax."""
    exact = np.asarray(pmf, dtype=float).copy()
    if bounds.open_ended:
        exact[-1] *= 1.0 - q
    return exact


def most_probable_length(pmf: np.ndarray, bounds: LengthBounds, q: float) -> tuple[int, float]:
    """The most probable exact length and its probability (ties: the shorter length)."""
    exact = exact_length_probabilities(pmf, bounds, q)
    k = int(np.argmax(exact))
    return bounds.lmin + k, float(exact[k])


def exact_length_probability(pmf: np.ndarray, bounds: LengthBounds, q: float, length: int) -> float:
    """p(length = `length`) under a group's distribution, beyond its longest chain too
    (an open-ended chain stays each metre with Q)."""
    if length < bounds.lmin or (length > bounds.lmax and not bounds.open_ended):
        return 0.0
    if length < bounds.lmax:
        return float(pmf[length - bounds.lmin])
    last = float(pmf[-1])
    return last * q ** (length - bounds.lmax) * (1.0 - q) if bounds.open_ended else last


def prior_symmetries(topomap: TopoMap, settings: LearnSettings) -> list[dict[str, str]]:
    """The map's symmetries that keep what the prior says of each group (its bounds, and
    its sketch or coordinates as `settings` use them), as permutations of the groups."""
    return group_symmetries(topomap, lambda g: (g.min_m, g.max_m, length_guess(g, settings)))


def symmetric_probabilities(
    pomdp: Pomdp, params: ModelParams, symmetries: Sequence[Mapping[str, str]], lengths: Mapping[str, int],
) -> dict[str, float]:
    """Each group's probability of its learned length (`lengths`), averaged over the
    map's `symmetries` (`prior_symmetries`): on a symmetric map, with priors alike, the
    twin readings of the logs explain them exactly as well, and in a twin reading the
    group has the length its image learned. Without symmetries: the probability."""

    def p(group: str, length: int) -> float:
        return exact_length_probability(params.lengths[group], pomdp.bounds[group], pomdp.q, length)

    return {
        g: (p(g, length) + sum(p(perm[g], length) for perm in symmetries)) / (1 + len(symmetries))
        for g, length in lengths.items()
    }


def corridors_table(
    pomdp: Pomdp, params: ModelParams, settings: LearnSettings, run_id: str = "",
    fine: Mapping[str, FineLength] | None = None,
) -> pa.Table:
    """One row per corridor; `sketch_m` is the map's guess that informed the prior; the
    lengths finer than a metre from `fine` (group -> `FineLength`), else from the learned
    distributions alone. On a symmetric map (`prior_symmetries`) `probability` is the
    learned length's averaged over the twin readings of the logs
    (`symmetric_probabilities`), and the 90 % interval spans the group's and its images'
    (in a twin reading the group has its image's length)."""
    topomap = pomdp.topomap
    fine = fine or fine_lengths(pomdp, params.lengths, [])
    learned = {g.name: most_probable_length(params.lengths[g.name], pomdp.bounds[g.name], pomdp.q) for g in topomap.groups}
    symmetries = prior_symmetries(topomap, settings)
    honest = symmetric_probabilities(pomdp, params, symmetries, {g: length for g, (length, _) in learned.items()})
    rows: dict[str, list] = {k: [] for k in (
        "corridor", "grp", "learned_length_m", "probability", "min_m", "max_m", "open_ended",
        "sketch_m", "length_m", "length_lo_m", "length_hi_m", "traversals",
    )}
    rows["run_id"] = [run_id] * len(topomap.corridors)
    for name in topomap.corridors:
        group = topomap.group_of(name)
        bounds = pomdp.bounds[group.name]
        rows["corridor"].append(name)
        rows["grp"].append(group.name)
        rows["learned_length_m"].append(learned[group.name][0])
        rows["probability"].append(honest[group.name])
        rows["min_m"].append(bounds.lmin)
        rows["max_m"].append(bounds.lmax)
        rows["open_ended"].append(bounds.open_ended)
        guess = length_guess(group, settings)
        rows["sketch_m"].append(None if guess is None else guess[0])
        measured = fine[group.name]
        readings = [fine[group.name], *(fine[perm[group.name]] for perm in symmetries)]
        rows["length_m"].append(measured.length_m)
        rows["length_lo_m"].append(min(r.lo_m for r in readings))
        rows["length_hi_m"].append(max(r.hi_m for r in readings))
        rows["traversals"].append(measured.traversals)
    return make_table("corridors", rows)


def corridor_lengths_table(pomdp: Pomdp, params: ModelParams, run_id: str = "") -> pa.Table:
    """One row per corridor and possible length: the length distribution of its group."""
    topomap = pomdp.topomap
    rows: dict[str, list] = {k: [] for k in ("run_id", "corridor", "length_m", "probability", "open_ended")}
    for name in topomap.corridors:
        group = topomap.group_of(name).name
        bounds = pomdp.bounds[group]
        for k, length in enumerate(bounds.lengths):
            rows["run_id"].append(run_id)
            rows["corridor"].append(name)
            rows["length_m"].append(int(length))
            rows["probability"].append(float(params.lengths[group][k]))
            rows["open_ended"].append(bool(bounds.open_ended and length == bounds.lmax))
    return make_table("corridor_lengths", rows)


def sensor_model_table(params: ModelParams, run_id: str = "") -> pa.Table:
    """p(report | sensor, true class), a row each."""
    rows: dict[str, list] = {k: [] for k in ("run_id", "sensor", "truth", "report", "probability")}
    for sensor in Sensor:
        for cls in SensorClass:
            for report in Report:
                rows["run_id"].append(run_id)
                rows["sensor"].append(sensor.label)
                rows["truth"].append(cls.label)
                rows["report"].append(report.label)
                rows["probability"].append(float(params.sensor[sensor, cls, report]))
    return make_table("sensor_model", rows)


def actuator_model_table(params: ModelParams, run_id: str = "") -> pa.Table:
    """p(outcome | action), a row each."""
    rows: dict[str, list] = {k: [] for k in ("run_id", "action", "outcome", "probability")}
    for action in Action:
        for outcome in Outcome:
            rows["run_id"].append(run_id)
            rows["action"].append(action.label)
            rows["outcome"].append(outcome.label)
            rows["probability"].append(float(params.actuator[action, outcome]))
    return make_table("actuator_model", rows)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MiB: VmHWM where Linux has it (a
    forked child's getrusage would count its parent's size), else getrusage (KiB)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@dataclass(frozen=True)
class RunInfo:
    """What identifies a run besides its result."""

    run_id: str
    seed: int
    peak_rss_mb: float
    e_step_work: float | None = None
    """The learning's E-step work, every start's, forward transition-steps (the map check's budget)."""


def runs_table(result: LearnResult, info: RunInfo) -> pa.Table:
    return make_table(
        "runs",
        {
            "run_id": [info.run_id],
            "algorithm": [result.settings.algorithm],
            "map": [result.pomdp.topomap.name],
            "states": [result.pomdp.n_states],
            "transitions": [result.pomdp.n_transitions],
            "iterations": [result.iterations],
            "bw_calls": [len(result.rounds)],
            "log_likelihood": [result.log_likelihood],
            "seconds": [result.seconds],
            "steps": [result.steps],
            "traces": [result.traces],
            "first_t_ns": [result.first_t_ns],
            "last_t_ns": [result.last_t_ns],
            "peak_rss_mb": [info.peak_rss_mb],
            "e_step": [result.rounds[-1].plan.mode],
            "seed": [info.seed],
            "e_step_work": [info.e_step_work],
            "min_m": [result.settings.min_m],
            "max_m": [result.settings.max_m],
        },
    )


def rounds_table(result: LearnResult, run_id: str) -> pa.Table:
    """GROW-BW's bounds and model size per Baum-Welch call."""
    rows: dict[str, list] = {k: [] for k in (
        "run_id", "round", "grp", "min_m", "max_m", "grown", "states", "transitions",
        "iterations", "log_likelihood", "seconds",
    )}
    for r in result.rounds:
        for group, bounds in r.bounds.items():
            rows["run_id"].append(run_id)
            rows["round"].append(r.round)
            rows["grp"].append(group)
            rows["min_m"].append(bounds.lmin)
            rows["max_m"].append(bounds.lmax)
            rows["grown"].append(group in r.grown)
            rows["states"].append(r.states)
            rows["transitions"].append(r.transitions)
            rows["iterations"].append(r.iterations)
            rows["log_likelihood"].append(r.log_likelihood)
            rows["seconds"].append(r.seconds)
    return make_table("rounds", rows)
