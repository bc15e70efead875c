"""The E-step over long traces in bounded memory, on every core (paper section 4).

Forward-backward needs the forward messages of every step, T x S numbers: for a robot's
shift (T ~ 30,000 steps) and a building's POMDP (S ~ 10,000 states) that is gigabytes.
Three ways to run it (`plan_e_step` chooses from a memory budget, see there why):

- `memory`: all forward messages of a trace in memory. Fastest: one pass each way.
- `checkpoint`: exact in O(sqrt(T) S) memory. A first forward pass keeps the message at
  the start of every block of ~sqrt(T) steps; the backward pass then goes block by block
  from the end, recomputing each block's messages from its checkpoint. The cost is one
  more forward pass; the posteriors are the same as in memory.
- `window`: the paper's sliding time windows. Each window of W steps is processed with
  `overlap` steps of context on both sides, starting from an unknown pose: memory is set
  by the window, not the trace, and windows run in parallel. The price is a small loss of
  precision: posteriors near a window's edge see only `overlap` steps beyond it, and the
  log-likelihood is summed from windows that each start unsure where the robot is.

A step that no state can explain is left out: the trace is learned from up to it and,
with the pose unknown again, after it (the one rule, `pipeline.learn.inference.resume_after`). Traces (and windows) are independent tasks; the
compiled kernels release the GIL, so a thread pool keeps every core busy.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from pipeline.errors import ModelError
from pipeline.learn.inference import ModelArrays, observation_table, resume_after, start_belief
from pipeline.learn.kernels import backward_pass, forward_pass
from pipeline.model.params import N_CLASSES, N_REPORTS, N_SENSORS
from pipeline.model.traces import Trace

__all__ = [
    "EStepPlan",
    "Counts",
    "plan_e_step",
    "trace_counts",
    "e_step",
    "smooth_blocks",
    "default_workers",
]

MODES = ("memory", "checkpoint", "window")
DEFAULT_MEMORY_MB = 2048
"""The E-step's budget when none is given: robots share their computer (paper section 4)."""


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class EStepPlan:
    """How to run the E-step: mode, block (checkpoint spacing or window length, in steps),
    overlap (window context on each side, in steps), and worker threads."""

    mode: str = "memory"
    block: int = 0
    overlap: int = 200
    workers: int = 1

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            msg = f"E-step mode {self.mode!r} is not one of {', '.join(MODES)}"
            raise ValueError(msg)


def plan_e_step(
    n_states: int,
    n_transitions: int,
    longest: int,
    memory_mb: float | None,
    workers: int | None = None,
    mode: str | None = None,
    overlap: int = 200,
    max_window: int = 10_000,
) -> EStepPlan:
    """The plan for a budget (DEFAULT_MEMORY_MB if None); `mode` forces one, an error if
    it cannot fit.

    Chosen by measurement (koenig96 at lmax 14, 7,712 states, on 2 cores): in memory when
    every worker can hold its trace's messages (exact; traces run in parallel); else
    windows, which are exact to a relative 1e-6 in log-likelihood there, keep the memory
    flat in the trace's length and run a long trace on every core: 1.9 s for a 30,000-step
    E-step against 3.3 s with checkpoints. Checkpoints, exact, only when asked for.
    Per worker the E-step holds forward messages (8 S bytes a step) and one count per
    transition (8 bytes each); the model itself is shared. A model too big for every
    worker to hold its part runs on fewer workers.
    """
    workers = workers or default_workers()
    memory_mb = DEFAULT_MEMORY_MB if memory_mb is None else memory_mb
    for w in range(workers, 1, -1):  # the budget binds, the cores do not: fewer before none
        with contextlib.suppress(ModelError):
            return _plan_within(n_states, n_transitions, longest, memory_mb, w, mode, overlap, max_window)
    return _plan_within(n_states, n_transitions, longest, memory_mb, 1, mode, overlap, max_window)


def _plan_within(
    n_states: int, n_transitions: int, longest: int, memory_mb: float, workers: int,
    mode: str | None, overlap: int, max_window: int,
) -> EStepPlan:
    """The plan on `workers` workers within the budget; ModelError if it does not fit."""
    row = 8.0 * n_states
    fixed = 8.0 * n_transitions * (workers + 3)
    budget = memory_mb * 2**20 - fixed
    per_worker = budget / workers
    if mode in (None, "memory") and longest * row <= per_worker:
        return EStepPlan("memory", 0, overlap, workers)
    if mode == "memory":
        msg = (
            f"the in-memory E-step needs {(longest * row * workers + fixed) / 2**20:.0f} MiB, "
            f"more than --memory-mb {memory_mb:g}"
        )
        raise ModelError(msg)
    if mode == "checkpoint":
        block = max(1, int(math.ceil(math.sqrt(max(longest, 1)))))
        need = (block + longest / block + 1) * row * workers + fixed
        if need > memory_mb * 2**20:
            raise ModelError(f"checkpoints need {need / 2**20:.0f} MiB, more than --memory-mb {memory_mb:g}")
        return EStepPlan("checkpoint", block, overlap, workers)
    window = min(int(per_worker / row) - 2 * overlap, max_window)
    if window < max(overlap, 50):
        need = (2 * overlap + max(overlap, 50)) * row * workers + fixed
        msg = (
            f"learning needs at least {need / 2**20:.0f} MiB ({n_states} states, windows of "
            f"{max(overlap, 50)} steps with {overlap} of overlap on {workers} core(s)), "
            f"more than --memory-mb {memory_mb:g}"
        )
        raise ModelError(msg)
    return EStepPlan("window", window, overlap, workers)


@dataclass
class Counts:
    """Expected counts of some steps: per transition, per (sensor, class, report); the
    log-likelihood of those steps, how many, and how many were left out."""

    xi: np.ndarray
    sensor: np.ndarray
    log_likelihood: float = 0.0
    steps: int = 0
    dropped: int = 0

    @classmethod
    def zeros(cls, n_transitions: int) -> Counts:
        return cls(np.zeros(n_transitions), np.zeros((N_SENSORS, N_CLASSES, N_REPORTS)))

    def add(self, other: Counts) -> None:
        self.xi += other.xi
        self.sensor += other.sensor
        self.log_likelihood += other.log_likelihood
        self.steps += other.steps
        self.dropped += other.dropped


def _span(
    arrays: ModelArrays,
    trace: Trace,
    start: int,
    stop: int,
    before: np.ndarray,
    count_from: int,
    count_to: int,
    out: Counts,
) -> int:
    """Forward-backward over steps [start, stop) in memory, counting [count_from, count_to).

    Returns -1, or the step (absolute) no state could explain; then nothing was counted.
    """
    actions = trace.actions[start:stop]
    reports = trace.reports[start:stop]
    combo_lik = observation_table(arrays.sensor, arrays.combo_classes, reports)
    alpha = np.empty((stop - start, arrays.n_states))
    scale = np.empty(stop - start)
    failed = forward_pass(
        arrays.row_ptr, arrays.dst, arrays.values, arrays.n_states,
        actions, combo_lik, arrays.combo, before, alpha, scale,
    )
    if failed >= 0:
        return start + failed
    beta = np.ones(arrays.n_states)
    backward_pass(
        arrays.row_ptr, arrays.dst, arrays.values, arrays.n_states,
        actions, combo_lik, arrays.combo, arrays.combo_classes, reports, before,
        alpha, scale, beta, count_from - start, count_to - start,
        out.xi, out.sensor, np.empty((0, 0)),
    )
    out.log_likelihood += float(np.log(scale[count_from - start : count_to - start]).sum())
    out.steps += count_to - count_from
    return -1


def _memory(arrays: ModelArrays, trace: Trace, initial: np.ndarray | None, out: Counts) -> None:
    start, before = 0, start_belief(initial, arrays.n_states)
    while start < len(trace):
        failed = _span(arrays, trace, start, len(trace), before, start, len(trace), out)
        if failed < 0:
            return
        if failed > start:
            _span(arrays, trace, start, failed, before, start, failed, out)
        out.dropped += 1
        start, before = resume_after(failed, arrays.n_states)


OnBlock = Callable[[int, np.ndarray], None]


def _checkpoint(
    arrays: ModelArrays,
    trace: Trace,
    initial: np.ndarray | None,
    block: int,
    out: Counts,
    on_block: OnBlock | None = None,
) -> None:
    start, before = 0, start_belief(initial, arrays.n_states)
    while start < len(trace):
        stop = _checkpointed(arrays, trace, start, before, block, out, on_block)
        if stop >= len(trace):
            return
        out.dropped += 1
        start, before = resume_after(stop, arrays.n_states)


def smooth_blocks(
    arrays: ModelArrays,
    trace: Trace,
    on_block: OnBlock,
    initial: np.ndarray | None = None,
    block: int | None = None,
) -> Counts:
    """Smoothed posteriors p(state_t | trace) in O(sqrt(T) S) memory: `on_block(first,
    gamma)` receives each block's posteriors, shape (b, S), last block first. Steps no
    state explains get none (the trace goes on after them with the pose unknown)."""
    out = Counts.zeros(len(arrays.dst))
    size = block or max(1, int(math.ceil(math.sqrt(max(len(trace), 1)))))
    _checkpoint(arrays, trace, initial, size, out, on_block)
    return out


def _checkpointed(
    arrays: ModelArrays,
    trace: Trace,
    start: int,
    before: np.ndarray,
    block: int,
    out: Counts,
    on_block: OnBlock | None = None,
) -> int:
    """Exact forward-backward from `start` with checkpoints every `block` steps, up to the
    trace's end or to the first unexplained step, which it returns; `on_block` receives
    each block's smoothed posteriors."""
    n = arrays.n_states
    checkpoints = [before.copy()]
    buffer = np.empty((block, n))
    scale = np.empty(block)
    edges = [start]
    stop = len(trace)
    t = start
    while t < len(trace):  # forward: keep the belief at every block's start
        b = min(block, len(trace) - t)
        reports = trace.reports[t : t + b]
        lik = observation_table(arrays.sensor, arrays.combo_classes, reports)
        failed = forward_pass(
            arrays.row_ptr, arrays.dst, arrays.values, n,
            trace.actions[t : t + b], lik, arrays.combo, checkpoints[-1], buffer[:b], scale[:b],
        )
        if failed >= 0:
            stop = t + failed
            break
        t += b
        edges.append(t)
        checkpoints.append(buffer[b - 1].copy())
    if stop < len(trace) and edges[-1] < stop:
        edges.append(stop)
    beta = np.ones(n)
    gamma = np.empty((block, n)) if on_block is not None else np.empty((0, 0))
    for k in range(len(edges) - 2, -1, -1):  # backward: recompute each block from its start
        a, z = edges[k], edges[k + 1]
        reports = trace.reports[a:z]
        lik = observation_table(arrays.sensor, arrays.combo_classes, reports)
        forward_pass(
            arrays.row_ptr, arrays.dst, arrays.values, n,
            trace.actions[a:z], lik, arrays.combo, checkpoints[k], buffer[: z - a], scale[: z - a],
        )
        backward_pass(
            arrays.row_ptr, arrays.dst, arrays.values, n,
            trace.actions[a:z], lik, arrays.combo, arrays.combo_classes, reports, checkpoints[k],
            buffer[: z - a], scale[: z - a], beta, 0, z - a, out.xi, out.sensor,
            gamma[: z - a] if on_block is not None else gamma,
        )
        out.log_likelihood += float(np.log(scale[: z - a]).sum())
        out.steps += z - a
        if on_block is not None:
            on_block(a, gamma[: z - a])
    return stop


def _windows(trace: Trace, window: int) -> Iterator[tuple[int, int]]:
    for a in range(0, len(trace), window):
        yield a, min(a + window, len(trace))


def _window(
    arrays: ModelArrays,
    trace: Trace,
    core: tuple[int, int],
    overlap: int,
    initial: np.ndarray | None,
    out: Counts,
) -> None:
    """Count the core steps [a, z) of one window, with up to `overlap` steps of context
    on each side; the context begins unsure of the pose (unless it is the trace's start)."""
    a, z = core
    start = max(0, a - overlap)
    before = start_belief(initial if start == 0 else None, arrays.n_states)
    while a < z:
        stop = min(len(trace), z + overlap)
        failed = _span(arrays, trace, start, stop, before, a, z, out)
        if failed < 0:
            return
        if failed < a:  # the context before the core is inconsistent: begin after it
            start, before = resume_after(failed, arrays.n_states)
        elif failed < z:  # inside the core: count up to it, go on after it
            if failed > a:
                _span(arrays, trace, start, failed, before, a, failed, out)
            out.dropped += 1
            start, before = resume_after(failed, arrays.n_states)
            a = start
        else:  # in the context after the core: count the core without it
            _span(arrays, trace, start, failed, before, a, z, out)
            return


def trace_counts(
    arrays: ModelArrays, trace: Trace, plan: EStepPlan, initial: np.ndarray | None = None
) -> Counts:
    """Expected counts of one whole trace under the plan's mode (windows in sequence)."""
    out = Counts.zeros(len(arrays.dst))
    if plan.mode == "memory" or len(trace) <= max(plan.block, 1):
        _memory(arrays, trace, initial, out)
    elif plan.mode == "checkpoint":
        _checkpoint(arrays, trace, initial, plan.block, out)
    else:
        for core in _windows(trace, plan.block):
            _window(arrays, trace, core, plan.overlap, initial, out)
    return out


def e_step(
    arrays: ModelArrays,
    traces: Sequence[Trace],
    plan: EStepPlan,
    initial: np.ndarray | None = None,
) -> Counts:
    """Expected counts of all traces, tasks spread over the plan's worker threads."""
    tasks: list[tuple[Trace, tuple[int, int] | None]] = []
    for trace in traces:
        if not len(trace):
            continue
        if plan.mode == "window" and len(trace) > plan.block:
            tasks += [(trace, core) for core in _windows(trace, plan.block)]
        else:
            tasks.append((trace, None))

    def run(task: tuple[Trace, tuple[int, int] | None]) -> Counts:
        trace, core = task
        if core is None:
            return trace_counts(arrays, trace, plan, initial)
        out = Counts.zeros(len(arrays.dst))
        _window(arrays, trace, core, plan.overlap, initial, out)
        return out

    total = Counts.zeros(len(arrays.dst))
    if plan.workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            total.add(run(task))
        return total
    with ThreadPoolExecutor(max_workers=plan.workers) as pool:
        for counts in pool.map(run, tasks):
            total.add(counts)
    return total
