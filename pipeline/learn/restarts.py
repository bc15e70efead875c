"""Out of local optima: GROW-BW from several starts, the best kept by the likelihood.

One EM run keeps whatever basin it falls into; on a building whose corridors look alike
(ACES: a square with a cross, every corridor 18-24 m) the basin of the default start can be
a reading of the log rotated or shifted by a corridor. So the learner also starts from
hypotheses proposed by the data itself, and keeps the run whose answer explains all
traces best: the log-likelihood of its most probable lengths, fixed, with the sensor and
actuator models fitted to them (`fixed_lengths.score_lengths`, a small model: cheap). Not
the runs' own likelihoods: a run that spreads a group over a long open-ended range can
explain a log better than the true lengths without saying any length (on ACES one random
start ends at -866.7 with lengths 16/20/21/38 m against -867.6 for 20/23/17/21 m; fixed,
they score -900.7 and -881.2, the truth -882.6). The choice adds two priors on the
answer, each at its stated spread, so that neither overrides what the data pins down: a
sketched length is a normal guess (20 % of it for `sketch_m`, 25 % for `xy`, at least
1 m), and every loop of the map closes to within `LOOP_SIGMA_M` (whole-metre lengths
cannot close a loop of half-metre corridors exactly).

Hypotheses: a corridor is driven in one straight run between turns, so the runs of
forward actions (metres by the calibrated odometry) are candidate lengths. Each start
draws one candidate per length group (seeded: `LearnSettings.seed` makes it reproducible)
and moves the draw to the nearest whole-metre lengths that close every loop of the map
(`pipeline.model.geometry`): a hypothesis the map's geometry rules out is not worth a run.
When the default run's lengths leave a loop open, the nearest closed lengths are the
first hypothesis. A start shapes only where EM begins (`grow_bw.learn`'s `start`), never
the priors, so the runs are compared on equal terms.

The search stops once a hypothesis's run ends at the best answer so far: a second start
from elsewhere in the same basin (`_confirmed`), which on most logs is the first hypothesis.

Measured on ACES (topology only, short off-map stretches bridged): the default start ends
9 of 12 corridors wrong at log-likelihood -879.3; 5 of 7 run-length hypotheses end within
1 m of the truth at -867.6 to -869.4, the others wrong at -872.2 or worse.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from pipeline.learn.estep import default_workers
from pipeline.learn.fixed_lengths import score_lengths
from pipeline.learn.grow_bw import LearnResult, learn
from pipeline.learn.ranges import length_guess
from pipeline.model.geometry import LoopConstraints, loop_constraints
from pipeline.model.params import Action
from pipeline.model.topomap import TopoMap
from pipeline.model.traces import Trace
from pipeline.settings import LearnSettings

__all__ = [
    "RobustResult",
    "StartRecord",
    "answer_log_prior",
    "learn_robust",
    "mode_lengths",
    "propose_start",
    "straight_runs_m",
]

MIN_RUN_M = 3
"""Runs shorter than this are shuffles at a junction, not corridors."""

LOOP_SIGMA_M = 1.0
"""Spread of a loop's closure error (metres) in the prior that the choice of start adds."""


@dataclass(frozen=True)
class StartRecord:
    """One start of a robust run: where it began, where it ended, how well it explains."""

    start: Mapping[str, float] | None
    """Group -> metres it started from; None for the default start."""
    lengths: Mapping[str, int]
    """Group -> the most probable length it learned."""
    log_likelihood: float
    """Of all traces under the run's learned model."""
    fixed_log_likelihood: float
    """Of all traces with the lengths fixed at `lengths`."""
    log_prior: float
    """Of `lengths` under the sketch and the loops; the choice compares the sum."""
    seconds: float
    transition_iterations: int = 0
    """Its E-step work a step: each Baum-Welch round's transitions times its iterations, summed."""

    @property
    def score(self) -> float:
        return self.fixed_log_likelihood + self.log_prior


@dataclass(frozen=True)
class RobustResult:
    """The best run and the record of every start (in the order they ran)."""

    result: LearnResult
    starts: tuple[StartRecord, ...]
    chosen: int


def straight_runs_m(traces: Sequence[Trace], min_m: int = MIN_RUN_M) -> np.ndarray:
    """Lengths (metres, one forward action each) of the runs of forward actions between
    turns, at least `min_m` long, shape (n,)."""
    runs: list[int] = []
    for trace in traces:
        forward = np.concatenate([[0], (trace.actions == Action.FORWARD).astype(np.int8), [0]])
        edges = np.flatnonzero(np.diff(forward))
        runs += [int(b - a) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_m]
    return np.asarray(runs, dtype=np.int64)


def mode_lengths(result: LearnResult) -> dict[str, int]:
    """Group -> its most probable length in a learned model."""
    out = {}
    for group, pmf in result.params.lengths.items():
        lengths = result.pomdp.bounds[group].lengths
        out[group] = int(lengths[int(np.argmax(pmf))])
    return out


def answer_log_prior(
    topomap: TopoMap, lengths: Mapping[str, int], settings: LearnSettings, constraints: LoopConstraints
) -> float:
    """log prior of an answer (group -> metres), constants dropped: the map's sketched
    lengths as normal guesses at their spread, and every loop closed within LOOP_SIGMA_M."""
    total = 0.0
    for g in topomap.groups:
        guess = length_guess(g, settings)
        if guess is not None:
            sigma = max(1.0, guess[1] * guess[0])
            total -= 0.5 * ((lengths[g.name] - guess[0]) / sigma) ** 2
    if constraints.n_constraints:
        residual = constraints.residuals(lengths)
        total -= 0.5 * float(np.sum((residual / LOOP_SIGMA_M) ** 2))
    return total


def _per_corridor(topomap: TopoMap, lengths: Mapping[str, int]) -> dict[str, int]:
    return {c: lengths[g.name] for g in topomap.groups for c in g.corridors}


def _group_range(topomap: TopoMap, settings: LearnSettings) -> dict[str, tuple[int, int]]:
    out = {}
    for g in topomap.groups:
        lo = g.min_m if g.min_m is not None else settings.min_m
        hi = g.max_m if g.max_m is not None else max(settings.cap_m, lo)
        out[g.name] = (lo, max(lo, hi))
    return out


def _closed(
    lengths: Mapping[str, float], constraints: LoopConstraints, ranges: Mapping[str, tuple[int, int]]
) -> dict[str, float]:
    """The nearest whole-metre lengths that close every loop (the lengths themselves when
    the map has no loop or none closes within the ranges)."""
    if not constraints.n_constraints:
        return dict(lengths)
    nearest = constraints.nearest(lengths, bounds=ranges)
    return dict(lengths) if nearest is None else {g: float(v) for g, v in nearest.items()}


def _confirmed(records: Sequence[StartRecord]) -> bool:
    """Whether a hypothesis's run has ended where the best run so far did: a second start
    from elsewhere in the same basin, so further starts are not worth their time."""
    if len(records) < 2:
        return False
    best = max(range(len(records)), key=lambda k: records[k].score)
    return any(k != best and dict(r.lengths) == dict(records[best].lengths) for k, r in enumerate(records))


def propose_start(
    topomap: TopoMap,
    runs_m: np.ndarray,
    rng: np.random.Generator,
    settings: LearnSettings,
    constraints: LoopConstraints | None = None,
) -> dict[str, float]:
    """One hypothesis: per group a straight run's length within its range (uniform in the
    range when no run fits), moved to the nearest lengths that close the map's loops."""
    ranges = _group_range(topomap, settings)
    start = {}
    for g in topomap.groups:
        lo, hi = ranges[g.name]
        fits = runs_m[(runs_m >= lo) & (runs_m <= hi)]
        start[g.name] = float(rng.choice(fits) if fits.size else rng.integers(lo, hi + 1))
    constraints = constraints if constraints is not None else loop_constraints(topomap)
    return _closed(start, constraints, ranges)


ProgressFn = Callable[[str], None]


class _Abandoned(Exception):
    """A run started ahead of the search that the search ended without."""


@dataclass(frozen=True)
class _Run:
    """A finished GROW-BW run of one start, with the progress it said, held back until
    the search takes it."""

    result: LearnResult
    said: tuple[str, ...]


class _AheadRuns:
    """GROW-BW runs of starts, `side` at a time: the search asks for a start's run
    (`take`) and may say which start it will want next (`ahead`), which then runs beside
    it, each on its share of the cores and of the E-step's memory (`grow_bw.learn`'s
    `share`). A run is the same whether it ran alone or beside another; what a run says
    is held back until it is taken, so the progress reads as if the runs were one after
    the other. Runs not taken when the search ends are stopped at their next round."""

    def __init__(self, topomap: TopoMap, traces: Sequence[Trace], settings: LearnSettings, side: int) -> None:
        self._learn = (topomap, traces, settings)
        self._side = side
        self._pool = ThreadPoolExecutor(side) if side > 1 else None
        self._runs: dict[tuple[tuple[str, float], ...] | None, Future[_Run]] = {}
        self._dropped: set[tuple[tuple[str, float], ...] | None] = set()
        self._ended = threading.Event()

    def _run(self, start: Mapping[str, float] | None) -> _Run:
        said: list[str] = []
        key = _key(start)

        def hear(line: str) -> None:
            if self._ended.is_set() or key in self._dropped:
                raise _Abandoned
            said.append(line)

        topomap, traces, settings = self._learn
        result = learn(topomap, traces, settings, progress=hear, start=start, share=self._side)
        return _Run(result, tuple(said))

    def ahead(self, start: Mapping[str, float] | None) -> None:
        """Start `start`'s run now, beside the others, if there is room."""
        key = _key(start)
        if self._pool is not None and key not in self._runs:
            self._runs[key] = self._pool.submit(self._run, start)

    def drop(self, start: Mapping[str, float] | None) -> None:
        """The search will not take `start` after all: stop its run if one went ahead."""
        future = self._runs.pop(_key(start), None)
        if future is not None and not future.cancel():
            self._dropped.add(_key(start))

    def take(self, start: Mapping[str, float] | None) -> _Run:
        """`start`'s run: the one started ahead, or one run now (on every core when no
        other runs beside it)."""
        future = self._runs.pop(_key(start), None)
        if future is not None:
            return future.result()
        if self._pool is None:
            return self._run(start)
        return self._pool.submit(self._run, start).result()

    def close(self) -> None:
        """Stop the runs nobody took (at their next round) and wait for them."""
        self._ended.set()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _key(start: Mapping[str, float] | None) -> tuple[tuple[str, float], ...] | None:
    return None if start is None else tuple(sorted(start.items()))


def learn_robust(
    topomap: TopoMap,
    traces: Sequence[Trace],
    settings: LearnSettings | None = None,
    progress: ProgressFn | None = None,
) -> RobustResult:
    """GROW-BW from the default start and up to `settings.starts - 1` hypotheses (fewer
    once one confirms the best answer); the run whose most probable lengths, fixed,
    explain all traces best, their prior added, wins (ties: the earlier). One start runs
    GROW-BW alone.

    On two cores or more the next start's run goes beside the current one (`_AheadRuns`):
    which starts the search takes, in which order, and so the answer, are those of one
    run after the other; only a run the search ends without is wasted."""
    settings = settings or LearnSettings()
    began = time.perf_counter()
    rng = np.random.default_rng(settings.seed)
    constraints = loop_constraints(topomap)
    ranges = _group_range(topomap, settings)
    runs_m = straight_runs_m(traces)
    side = 2 if settings.starts > 1 and (settings.workers or default_workers()) >= 2 else 1
    runs = _AheadRuns(topomap, traces, settings, side)
    results: list[LearnResult] = []
    records: list[StartRecord] = []
    tried: set[tuple[tuple[str, float], ...]] = set()
    drawn: list[dict[str, float]] = []  # hypotheses drawn ahead of their turn, in order
    pending: list[dict[str, float]] = []
    attempts = 0
    scored: dict[tuple[tuple[str, int], ...], float] = {}

    def take(start: Mapping[str, float] | None) -> None:
        run = runs.take(start)
        started = time.perf_counter()
        result = dataclasses.replace(run.result, settings=settings)
        if progress is not None:
            for line in run.said:
                progress(line)
        lengths = mode_lengths(result)
        answer = tuple(sorted(lengths.items()))
        if settings.starts <= 1:
            scored[answer] = result.log_likelihood
        elif answer not in scored:  # a start that ends where another did is scored once
            scored[answer] = score_lengths(topomap, traces, _per_corridor(topomap, lengths), settings).log_likelihood
        fixed = scored[answer]
        prior = answer_log_prior(topomap, lengths, settings, constraints)
        results.append(result)
        seconds = result.seconds + time.perf_counter() - started
        records.append(StartRecord(
            start, lengths, result.log_likelihood, fixed, prior, seconds, result.transition_iterations,
        ))
        if progress is not None and settings.starts > 1:
            where = "default start" if start is None else "start " + ", ".join(f"{g}={v:g}" for g, v in start.items())
            progress(f"{where}: log-likelihood {result.log_likelihood:.2f}, its lengths fixed {fixed:.2f}")

    def draw() -> dict[str, float]:
        return drawn.pop(0) if drawn else propose_start(topomap, runs_m, rng, settings, constraints)

    def next_start() -> dict[str, float] | None:
        """The start the search takes next (none within its attempts): the same whether
        or not a run is going ahead of it, since only which starts were tried decides it."""
        nonlocal attempts
        while attempts < 20 * settings.starts:
            attempts += 1
            start = pending.pop(0) if pending else draw()
            key = tuple(sorted(start.items()))
            if key in tried:
                continue
            tried.add(key)
            return start
        return None

    try:
        if side > 1:  # the first hypothesis beside the default start: drawn first either way
            drawn.append(propose_start(topomap, runs_m, rng, settings, constraints))
            runs.ahead(None)
            runs.ahead(drawn[0])
        take(None)
        tried.add(tuple(sorted((g, float(v)) for g, v in records[0].lengths.items())))
        first = records[0].lengths
        if constraints.n_constraints and not constraints.satisfied(first):
            pending.append(_closed({g: float(v) for g, v in first.items()}, constraints, ranges))
        if drawn and _key(drawn[0]) in tried:
            runs.drop(drawn[0])  # the default start's answer: the search passes over it
        following: list[dict[str, float]] = []
        while len(results) < settings.starts and not _confirmed(records):
            start = following.pop(0) if following else next_start()
            if start is None:
                break
            runs.ahead(start)
            if side > 1 and len(results) + 1 < settings.starts and not following:
                then = next_start()
                if then is not None:
                    following.append(then)
                    runs.ahead(then)
            take(start)
    finally:
        runs.close()
    chosen = int(np.argmax([r.score for r in records]))
    best = dataclasses.replace(results[chosen], seconds=time.perf_counter() - began)
    return RobustResult(best, tuple(records), chosen)
