"""Benchmarks that report ratios measured in one run (`make bench`, `stages.bench`).

Every benchmark times two things on the same machine in the same run and reports their
ratio against a target, so the figures mean the same on a slow laptop and a fast server:

| name          | what is compared                                                        |
|---------------|-------------------------------------------------------------------------|
| `estep-floor` | the real E-step against a bare compiled CSR matrix-vector pass          |
| `hmmlearn`    | one EM iteration against hmmlearn's dense `CategoricalHMM`              |
| `memory`      | peak RSS of learning in fresh processes as the log grows, under a budget |
| `grow-vs-bw`  | GROW-BW against extended Baum-Welch [2, 14] (the paper's Table 1)        |
| `ingest`      | `ingest_log` against merely deserialising the log with rosbags           |
| `linear`      | E-step time per step as the log grows 100-fold                           |
| `fleet`       | `growbw nightly` on 1 and 2 Dask workers; night 5's learning vs night 1's |

A benchmark returns a `Measurement`: its `Check`s (a measured value, the target and whether
it is met, or None where a figure only informs) and the figures behind them. Times are
`time.perf_counter` seconds, the best of a few runs where a run is short. Nothing here
tunes itself to pass: a target that is missed is reported with the measured number.
"""

from __future__ import annotations

import importlib.metadata
import json
import logging
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pyarrow.parquet as pq
from numba import njit

from pipeline.learn.estep import EStepPlan, e_step
from stages.experiments import paper_experiment
from pipeline.learn.grow_bw import LearnSettings, initial_params, learn
from pipeline.learn.inference import ModelArrays, combo_classes, model_arrays, observation_table
from pipeline.learn.kernels import backward_pass, forward_pass
from pipeline.model.params import N_CLASSES, N_REPORTS, N_SENSORS, LengthBounds
from pipeline.model.pomdp import compile_pomdp
from pipeline.results.learned import most_probable_length, peak_rss_mb
from pipeline.sim.sampling import sample_traces
from pipeline.tables import write_table
from pipeline.model.topomap import TopoMap, load_map
from pipeline.model.traces import NO_READING, Trace, read_reports, traces_to_table
from pipeline.model.truth import load_truth

__all__ = [
    "BENCHMARKS",
    "BenchSizes",
    "Check",
    "FULL",
    "HmmCase",
    "Measurement",
    "QUICK",
    "bare_pass",
    "best_time",
    "estep_floor",
    "format_table",
    "grow_vs_bw",
    "hmmlearn_iteration",
    "ingest_vs_anyreader",
    "learn_child",
    "linear_cost",
    "machine_info",
    "memory_peak",
    "package_versions",
    "random_sparse_hmm",
    "run_benchmarks",
    "tiled_trace",
]

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
MIB = 2**20

R = TypeVar("R")
Progress = Callable[[str], None]


# --- results -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Check:
    """One measured figure against its target; `passed` is None for a figure that informs."""

    label: str
    value: float
    unit: str
    target: str
    passed: bool | None

    @property
    def verdict(self) -> str:
        return {True: "PASS", False: "FALL SHORT", None: "info"}[self.passed]

    def shown(self) -> str:
        if not math.isfinite(self.value):
            return str(self.value)
        if self.unit == "x":
            return f"{self.value:.3g}x" if self.value < 100 else f"{self.value:.0f}x"
        if self.unit == "%":
            return f"{self.value:.3g} %"
        if abs(self.value) < 1e4:
            text = f"{self.value:.4g}"
        else:
            text = f"{self.value:.0f}" if abs(self.value) < 1e7 else f"{self.value:.3e}"
        return f"{text} {self.unit}".rstrip()


@dataclass
class Measurement:
    """What one benchmark measured: its checks, the figures behind them, notes, its time."""

    name: str
    title: str
    checks: list[Check] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for check, row in zip(self.checks, out["checks"], strict=True):
            row["verdict"] = check.verdict
        return out


@dataclass(frozen=True)
class HmmCase:
    """One plain-HMM comparison: states, steps, and the speed-up over hmmlearn to reach."""

    states: int
    steps: int
    min_speedup: float


@dataclass(frozen=True)
class BenchSizes:
    """Problem sizes of one bench run (`FULL` for `make bench`, `QUICK` for `--quick`)."""

    repeats: int = 3
    """Runs of a short measurement; the best is kept."""
    estep_steps: int = 20_000
    estep_lmax: int = 14
    hmm_cases: tuple[HmmCase, ...] = (HmmCase(64, 20_000, 1.5), HmmCase(1200, 20_000, 100.0))
    hmm_transitions_per_state: int = 12
    memory_steps: tuple[int, ...] = (10**4, 10**5, 10**6)
    memory_mb: int = 300
    memory_iterations: int = 1
    memory_longest_iterations: int = 0
    """EM iterations of the longest run: 0 is one E-step, which holds the run's peak memory
    (an iteration adds a second E-step and a small M-step), at half the time."""
    paper_seeds: int = 8
    ingest_coverage: int = 3
    linear_steps: tuple[int, ...] = (10**4, 10**5, 10**6)
    linear_lmax: int = 6
    linear_window: int = 5_000
    base_coverage: int = 20
    """Corridor traversals of the sampled trace that longer traces tile."""
    fleet_robots: int = 4
    fleet_nights: int = 5


FULL = BenchSizes()
QUICK = BenchSizes(
    repeats=2,
    estep_steps=5_000,
    hmm_cases=(HmmCase(64, 5_000, 1.5), HmmCase(1200, 1_000, 100.0)),
    memory_steps=(2_000, 5_000, 20_000),
    memory_longest_iterations=1,
    paper_seeds=2,
    ingest_coverage=1,
    linear_steps=(10**3, 10**4, 10**5),
    fleet_robots=2,
    fleet_nights=2,
    base_coverage=10,
)


# --- timing and problems -------------------------------------------------------------------


def best_time(fn: Callable[[], R], repeats: int, max_total_s: float = 30.0) -> tuple[float, R]:
    """The shortest of up to `repeats` runs of `fn` (fewer once `max_total_s` is spent),
    in seconds, and the last run's result."""
    best, spent, result = math.inf, 0.0, None
    for _ in range(max(1, repeats)):
        started = time.perf_counter()
        result = fn()
        took = time.perf_counter() - started
        best, spent = min(best, took), spent + took
        if spent >= max_total_s:
            break
    return best, result  # type: ignore[return-value]


def koenig96() -> tuple[TopoMap, dict[str, int], Path]:
    """The paper's example building: its map, true lengths and map file."""
    path = EXAMPLES / "koenig96" / "map.yaml"
    topomap = load_map(path)
    return topomap, load_truth(EXAMPLES / "koenig96" / "truth.csv", topomap), path


def koenig96_arrays(topomap: TopoMap, lmax: int) -> ModelArrays:
    """Kernel arrays of koenig96 compiled with lengths [2, lmax] in every group, under the
    learner's starting parameters."""
    settings = LearnSettings()
    bounds = {g.name: LengthBounds(2, lmax) for g in topomap.groups}
    pomdp = compile_pomdp(topomap, bounds, q=settings.grow.q)
    return model_arrays(pomdp, initial_params(topomap, bounds, settings))


def tiled_trace(
    topomap: TopoMap, truth: Mapping[str, int], steps: int, seed: int, coverage: int, name: str
) -> Trace:
    """A trace of exactly `steps` steps: one trace sampled from the true model (every
    corridor `coverage` times), repeated. At each seam the robot jumps, as if carried; the
    noisy sensor model explains that, and the belief relocalises a few steps later."""
    base = sample_traces(topomap, truth, np.random.default_rng(seed), n_traces=1, coverage=coverage)[0].trace
    reps = -(-steps // len(base))
    return Trace(name, np.tile(base.actions, reps)[:steps], np.tile(base.reports, (reps, 1))[:steps])


@njit(cache=True, nogil=True)
def bare_pass(
    row_ptr: np.ndarray, dst: np.ndarray, val: np.ndarray, n_states: int, actions: np.ndarray,
    belief: np.ndarray,
) -> np.ndarray:
    """The floor of a forward pass: y = x @ T[action_t] step by step over the same CSR as
    the kernels (rows `action * S + state`), renormalised so nothing under- or overflows.

    actions: shape (T,); belief: shape (S,). Returns the belief after the last step.
    """
    cur = belief.copy()
    nxt = np.empty(n_states)
    for t in range(actions.shape[0]):
        base = np.int64(actions[t]) * n_states
        nxt[:] = 0.0
        for s in range(n_states):
            p = cur[s]
            for j in range(row_ptr[base + s], row_ptr[base + s + 1]):
                nxt[dst[j]] += p * val[j]
        total = 0.0
        for s in range(n_states):
            total += nxt[s]
        inv = 1.0 / total
        for s in range(n_states):
            nxt[s] *= inv
        cur, nxt = nxt, cur
    return cur


def _uniform(n: int) -> np.ndarray:
    return np.full(n, 1.0 / n)


# --- 1. E-step against the floor -----------------------------------------------------------


def estep_floor(sizes: BenchSizes, progress: Progress) -> Measurement:
    """The real E-step (memory mode, one worker) against one bare CSR pass, koenig96 [2, lmax]."""
    out = Measurement("estep-floor", "E-step against a bare CSR pass")
    topomap, truth, _ = koenig96()
    arrays = koenig96_arrays(topomap, sizes.estep_lmax)
    trace = tiled_trace(topomap, truth, sizes.estep_steps, 1, sizes.base_coverage, "estep")
    n, nnz = arrays.n_states, len(arrays.dst)
    plan = EStepPlan("memory", workers=1)
    start = _uniform(n)
    bare_pass(arrays.row_ptr, arrays.dst, arrays.values, n, trace.actions[:10], start)  # compile
    e_step(arrays, [trace.window(0, 10)], plan)
    progress(f"estep-floor: {n} states, {nnz} transitions, {len(trace)} steps")
    floor_s, _ = best_time(
        lambda: bare_pass(arrays.row_ptr, arrays.dst, arrays.values, n, trace.actions, start), sizes.repeats
    )
    estep_s, counts = best_time(lambda: e_step(arrays, [trace], plan), sizes.repeats)
    parts = _estep_parts(arrays, trace, sizes.repeats, estep_s)
    steps = len(trace)
    ratio = estep_s / floor_s
    out.checks.append(Check(
        f"E-step / bare pass ({n} states, {nnz} transitions, {steps} steps)", ratio, "x", "<= 4x", ratio <= 4.0
    ))
    out.checks.append(Check(f"E-step throughput ({nnz} transitions x steps / s)", nnz * steps / estep_s, "/s", "", None))
    out.checks.append(Check(f"bare-pass throughput ({nnz} transitions x steps / s)", nnz * steps / floor_s, "/s", "", None))
    per_action = np.diff(arrays.row_ptr[:: n])  # transitions of each action's matrix
    touched = float(per_action[trace.actions.astype(np.int64)].mean())
    out.checks.append(Check("  transitions touched a step (the step's action)", touched, "", "", None))
    for name in ("forward", "backward", "observation", "other"):
        out.checks.append(Check(f"  of which {name} / bare pass", parts[name] / floor_s, "x", "", None))
    out.figures.update(
        states=n, transitions=nnz, steps=steps, lmax=sizes.estep_lmax, estep_s=estep_s, bare_pass_s=floor_s,
        parts_s=parts, transitions_touched_per_step=touched, dropped_steps=counts.dropped,
    )
    out.notes.append(
        "forward / backward: the kernels alone on arrays allocated and touched beforehand; "
        "observation: building the per-step likelihood table; other: the rest of e_step "
        "(allocating and first touching the (T, S) forward messages, Python)"
    )
    return out


def _estep_parts(arrays: ModelArrays, trace: Trace, repeats: int, total_s: float) -> dict[str, float]:
    """Time the pieces of an in-memory E-step that took `total_s` separately (best of
    `repeats`); "other" is what is left of `total_s`."""
    n = arrays.n_states
    start = _uniform(n)
    alpha = np.ones((len(trace), n))
    scale = np.empty(len(trace))
    obs_s, lik = best_time(lambda: observation_table(arrays.sensor, arrays.combo_classes, trace.reports), repeats)

    def forward() -> None:
        forward_pass(arrays.row_ptr, arrays.dst, arrays.values, n, trace.actions, lik, arrays.combo, start, alpha, scale)

    def backward() -> None:
        backward_pass(
            arrays.row_ptr, arrays.dst, arrays.values, n, trace.actions, lik, arrays.combo, arrays.combo_classes,
            trace.reports, start, alpha, scale, np.ones(n), 0, len(trace), np.zeros(len(arrays.dst)),
            np.zeros((N_SENSORS, N_CLASSES, N_REPORTS)), np.empty((0, 0)),
        )

    fwd_s, _ = best_time(forward, repeats)
    bwd_s, _ = best_time(backward, repeats)
    return {
        "forward": fwd_s, "backward": bwd_s, "observation": obs_s,
        "other": max(0.0, total_s - fwd_s - bwd_s - obs_s),
    }


# --- 2. against hmmlearn --------------------------------------------------------------------


@dataclass(frozen=True)
class SparseHmm:
    """A plain HMM with sparse transitions and a categorical emission tied by state class.

    row_ptr: shape (S + 1,); dst: shape (nnz,), uint32; values: shape (nnz,);
    state_class: shape (S,); emission: p(symbol | class), shape (N_CLASSES, N_REPORTS).
    """

    row_ptr: np.ndarray
    dst: np.ndarray
    values: np.ndarray
    state_class: np.ndarray
    emission: np.ndarray

    @property
    def n_states(self) -> int:
        return len(self.state_class)

    def dense(self) -> np.ndarray:
        """The transition matrix, shape (S, S)."""
        out = np.zeros((self.n_states, self.n_states))
        rows = np.repeat(np.arange(self.n_states), np.diff(self.row_ptr))
        out[rows, self.dst] = self.values
        return out

    def arrays(self) -> ModelArrays:
        """As the kernels see it: one action, the front sensor reporting the symbol."""
        sensor = np.full((N_SENSORS, N_CLASSES, N_REPORTS), 1.0 / N_REPORTS)
        sensor[0] = self.emission
        return ModelArrays(
            self.row_ptr, self.dst, self.values, self.n_states,
            (self.state_class * 9).astype(np.uint8), combo_classes().astype(np.int64), sensor,
        )

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Symbols of `steps` steps from a uniformly drawn state before the first, shape (T,)."""
        state = int(rng.integers(self.n_states))
        cum = np.cumsum(self.emission, axis=1)
        out = np.empty(steps, dtype=np.int64)
        for t in range(steps):
            lo, hi = self.row_ptr[state], self.row_ptr[state + 1]
            k = min(int(np.searchsorted(np.cumsum(self.values[lo:hi]), rng.random())), hi - lo - 1)
            state = int(self.dst[lo + k])
            out[t] = min(int(np.searchsorted(cum[self.state_class[state]], rng.random())), N_REPORTS - 1)
        return out


def random_sparse_hmm(n_states: int, per_state: int, rng: np.random.Generator) -> SparseHmm:
    """`per_state` distinct random successors per state with Dirichlet(1) weights; each
    state one of N_CLASSES classes, each class a Dirichlet(1) emission over N_REPORTS symbols."""
    per_state = min(per_state, n_states)
    dst = np.concatenate([np.sort(rng.choice(n_states, per_state, replace=False)) for _ in range(n_states)])
    values = rng.dirichlet(np.ones(per_state), size=n_states).reshape(-1)
    return SparseHmm(
        np.arange(0, n_states * per_state + 1, per_state, dtype=np.int64),
        dst.astype(np.uint32),
        values,
        rng.integers(N_CLASSES, size=n_states),
        rng.dirichlet(np.ones(N_REPORTS), size=N_CLASSES),
    )


def _hmm_iteration(hmm: SparseHmm, trace: Trace) -> tuple[SparseHmm, float]:
    """One EM iteration the growbw way: the real E-step, then the untied M-step (each
    transition row and each class's emission normalised; `pipeline.learn.baum_welch.m_step`
    pools by the POMDP's tied parameters, which a random HMM does not have)."""
    counts = e_step(hmm.arrays(), [trace], EStepPlan("memory", workers=1))
    rows = np.add.reduceat(counts.xi, hmm.row_ptr[:-1])
    values = counts.xi / np.repeat(np.where(rows > 0, rows, 1.0), np.diff(hmm.row_ptr))
    emit = counts.sensor[0]
    emission = emit / np.where(emit.sum(axis=1, keepdims=True) > 0, emit.sum(axis=1, keepdims=True), 1.0)
    return SparseHmm(hmm.row_ptr, hmm.dst, values, hmm.state_class, emission), counts.log_likelihood


def hmmlearn_iteration(sizes: BenchSizes, progress: Progress) -> Measurement:
    """One EM iteration of ours against hmmlearn's CategoricalHMM (dense, scaling)."""
    out = Measurement("hmmlearn", "one EM iteration against hmmlearn (plain HMM)")
    try:
        from hmmlearn.hmm import CategoricalHMM  # noqa: PLC0415 (an optional extra)
    except ImportError:
        out.error = "hmmlearn is not installed (pip install -e '.[bench]', as make bench does)"
        return out
    for case in sizes.hmm_cases:
        rng = np.random.default_rng(case.states)
        hmm = random_sparse_hmm(case.states, sizes.hmm_transitions_per_state, rng)
        symbols = hmm.sample(case.steps, rng)
        reports = np.full((case.steps, N_SENSORS), NO_READING, dtype=np.int8)
        reports[:, 0] = symbols
        trace = Trace(f"hmm-{case.states}", np.zeros(case.steps, dtype=np.int8), reports)
        _hmm_iteration(hmm, trace.window(0, 10))  # compile before timing
        ours_s, (_, ours_ll) = best_time(lambda: _hmm_iteration(hmm, trace), sizes.repeats)

        def theirs() -> Any:
            model = CategoricalHMM(
                n_components=hmm.n_states, n_features=N_REPORTS, n_iter=1, tol=0.0,
                init_params="", params="ste", implementation="scaling",
            )
            model.startprob_ = _uniform(hmm.n_states) @ hmm.dense()  # our belief after one step
            model.transmat_ = hmm.dense()
            model.emissionprob_ = hmm.emission[hmm.state_class]
            return model.fit(symbols[:, None])

        hmm_log = logging.getLogger("hmmlearn")
        level = hmm_log.level
        hmm_log.setLevel(logging.ERROR)  # "degenerate solution": true, and beside the point
        try:
            theirs_s, model = best_time(theirs, sizes.repeats, max_total_s=5.0)
        finally:
            hmm_log.setLevel(level)
        theirs_ll = float(model.monitor_.history[0])
        speedup = theirs_s / ours_s
        progress(f"hmmlearn: S={hmm.n_states}: ours {ours_s:.3f} s, hmmlearn {theirs_s:.3f} s")
        out.checks.append(Check(
            f"hmmlearn / ours, S={hmm.n_states}, {len(hmm.dst)} transitions, T={case.steps}",
            speedup, "x", f">= {case.min_speedup:g}x", speedup >= case.min_speedup,
        ))
        out.checks.append(Check(
            f"  log-likelihood, ours vs hmmlearn (S={hmm.n_states})",
            100 * abs(ours_ll - theirs_ll) / abs(theirs_ll), "%", "same problem", None,
        ))
        out.figures[f"S={hmm.n_states}"] = {
            "states": hmm.n_states, "transitions": len(hmm.dst), "steps": case.steps,
            "ours_s": ours_s, "hmmlearn_s": theirs_s, "ours_log_likelihood": ours_ll,
            "hmmlearn_log_likelihood": theirs_ll,
        }
    out.notes.append(
        "ours: pipeline.learn.estep.e_step (memory mode, 1 worker) + an untied M-step over a random "
        "sparse CSR; hmmlearn: the same HMM as dense arrays, n_iter=1, params='ste'"
    )
    return out


# --- 3. peak memory -------------------------------------------------------------------------


@dataclass(frozen=True)
class ChildRun:
    """A finished child process: exit code, output, and its peak resident memory (MiB)."""

    returncode: int
    stdout: str
    stderr: str
    peak_rss_mb: float
    seconds: float


_LAUNCHER = """
import os, sys
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[2], sys.argv[2:])
_, status, usage = os.wait4(pid, 0)
with open(sys.argv[1], "w") as out:
    out.write(str(usage.ru_maxrss))
sys.exit(os.waitstatus_to_exitcode(status))
"""


def run_child(cmd: Sequence[str], cwd: Path) -> ChildRun:
    """Run a command (`cmd[0]` a path) to its end and take its peak RSS from the kernel.

    Linux starts a process's peak RSS at the size of the process that forked it, so the
    command is forked by a small launcher, not by this (large) process; the launcher
    reports the command's peak as wait4 gives it.
    """
    with tempfile.TemporaryDirectory() as tmp:
        rss = Path(tmp) / "maxrss"
        started = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _LAUNCHER, str(rss), *cmd], cwd=cwd, capture_output=True, text=True, check=False
        )
        seconds = time.perf_counter() - started
        peak = int(rss.read_text()) / 1024.0 if rss.exists() else math.nan
    return ChildRun(proc.returncode, proc.stdout, proc.stderr, peak, seconds)


_CHILD = "import sys; from stages.benchmarks import learn_child; learn_child(sys.argv[1])"


def learn_child(spec_json: str) -> None:
    """In a fresh process: read a reports table and learn it as `growbw learn` does (no
    result tables written); print one JSON line: the peak RSS, plan, lengths and likelihood.

    spec: {"reports", "map", "iterations", "memory_mb", "e_step", "workers", "learn"}; with
    "learn": false it only reads the traces (the process's baseline).
    """
    spec = json.loads(spec_json)
    topomap = load_map(spec["map"])
    traces = [piece for log in read_reports(Path(spec["reports"])) for piece in log.usable_pieces()]
    row: dict[str, Any] = {"steps": sum(len(t) for t in traces)}
    if spec.get("learn", True):
        settings = LearnSettings(
            algorithm="bw", max_m=14, iterations=spec["iterations"], memory_mb=spec["memory_mb"],
            e_step=spec["e_step"], workers=spec.get("workers"),
        )
        result = learn(topomap, traces, settings)
        pomdp, plan = result.pomdp, result.rounds[-1].plan
        row.update(
            states=pomdp.n_states, mode=plan.mode, block=plan.block, workers=plan.workers,
            log_likelihood=result.log_likelihood, seconds=result.seconds, iterations=result.iterations,
            lengths={g: most_probable_length(p, pomdp.bounds[g], pomdp.q)[0] for g, p in result.params.lengths.items()},
        )
    row["vm_hwm_mb"] = peak_rss_mb()
    print(json.dumps(row))


def _learn_in_child(reports: Path, map_path: Path, **spec: Any) -> dict[str, Any]:
    run = run_child(
        [sys.executable, "-c", _CHILD, json.dumps({"reports": str(reports), "map": str(map_path), **spec})], ROOT
    )
    if run.returncode != 0:
        last = (run.stderr.strip().splitlines() or ["no output"])[-1]
        msg = f"learning {reports.name} ({spec}) failed with exit status {run.returncode}: {last}"
        raise RuntimeError(msg)
    row = json.loads(run.stdout.strip().splitlines()[-1])
    row["child_peak_rss_mb"] = run.peak_rss_mb
    row["wall_s"] = run.seconds
    return row


def _growbw() -> list[str]:
    script = Path(sys.executable).with_name("growbw")
    return [str(script)] if script.exists() else [sys.executable, "-c", "from stages.cli import main; main()"]


NO_BUDGET_MB = 10**6
"""A --memory-mb no run reaches: the exact in-memory run is not bounded."""


def memory_peak(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
    """Peak RSS of learning koenig96 [2, 14] from ever longer logs under a memory budget,
    each in a fresh process; exactness of the budgeted runs against the in-memory one.
    A run that fails is reported and the checks that need it are left out."""
    out = Measurement("memory", f"peak memory under --memory-mb {sizes.memory_mb}")
    topomap, truth, map_path = koenig96()
    budget, iterations = sizes.memory_mb, sizes.memory_iterations
    paths = {}
    for steps in sizes.memory_steps:
        trace = tiled_trace(topomap, truth, steps, 1, sizes.base_coverage, f"koenig96-{steps}")
        paths[steps] = write_table(traces_to_table([trace]), workdir / f"reports-{steps}.parquet")
    small, mid, longest = sizes.memory_steps[0], sizes.memory_steps[-2], sizes.memory_steps[-1]
    runs: dict[str, dict[str, Any]] = {}
    out.figures.update(runs=runs, budget_mb=budget)

    def child(key: str, steps: int, **spec: Any) -> dict[str, Any] | None:
        try:
            runs[key] = _learn_in_child(paths[steps], map_path, **spec)
        except RuntimeError as err:
            out.notes.append(str(err))
            out.error = "; ".join(filter(None, [out.error, f"run {key} failed"]))
        return runs.get(key)

    baseline = child("baseline", longest, learn=False)
    baseline_mid = child("baseline-mid", mid, learn=False)
    for steps in sizes.memory_steps:
        its = sizes.memory_longest_iterations if steps == longest else iterations
        progress(f"memory: T={steps}, --memory-mb {budget}, {its} EM iteration(s)")
        child(f"budget-{steps}", steps, iterations=its, memory_mb=budget, e_step=None)
    progress(f"memory: T={mid} exact in memory (no budget, 1 worker), and windows under {budget} MB")
    exact = child("exact", mid, iterations=iterations, memory_mb=NO_BUDGET_MB, e_step="memory", workers=1)
    window = child("window", mid, iterations=iterations, memory_mb=budget, e_step="window")
    budgeted = runs.get(f"budget-{mid}")
    checkpoint = budgeted
    if budgeted is not None and budgeted["mode"] != "checkpoint":
        checkpoint = child("checkpoint", mid, iterations=iterations, memory_mb=budget, e_step="checkpoint")

    for steps in sizes.memory_steps:
        if (r := runs.get(f"budget-{steps}")) is not None:
            out.checks.append(Check(
                f"peak RSS, T={steps} ({r['mode']}, {r['iterations']} EM it.)", r["child_peak_rss_mb"], "MiB", "", None
            ))
    for steps, r in ((mid, baseline_mid), (longest, baseline)):
        if r is not None:
            out.checks.append(Check(f"  baseline: reading T={steps}, no learning", r["child_peak_rss_mb"], "MiB", "", None))
    if budgeted is not None and (last := runs.get(f"budget-{longest}")) is not None:
        flat = last["child_peak_rss_mb"] / budgeted["child_peak_rss_mb"]
        out.checks.append(Check(f"peak RSS T={longest} / T={mid}", flat, "x", "<= 1.2x", flat <= 1.2))
    for label, r in ((f"window mode peak RSS, T={mid}", window), (f"exact in-memory peak RSS, T={mid}", exact)):
        if r is not None:
            out.checks.append(Check(f"  {label}", r["child_peak_rss_mb"], "MiB", "", None))
    if exact is not None:
        for label, other in ((f"budgeted ({budgeted and budgeted['mode']})", budgeted), ("window", window)):
            if other is not None:
                differ = sorted(g for g, n in exact["lengths"].items() if other["lengths"][g] != n)
                out.checks.append(Check(
                    f"length groups differing, {label} vs exact in memory, T={mid}", len(differ),
                    f"of {len(exact['lengths'])}", "0", not differ,
                ))
    if window is not None and checkpoint is not None:
        gap = 100 * abs(window["log_likelihood"] - checkpoint["log_likelihood"]) / abs(checkpoint["log_likelihood"])
        out.checks.append(Check(f"log-likelihood, window vs checkpoint, T={mid}", gap, "%", "<= 0.1 %", gap <= 0.1))
    out.checks.append(_end_to_end(paths[small], map_path, budget, workdir, out))
    if (last := runs.get(f"budget-{longest}")) is not None:
        out.notes.append(
            f"exact lengths compared at T={mid}: in memory, T={longest} would need "
            f"{longest * last['states'] * 8 / MIB:.0f} MiB of forward messages"
        )
    if sizes.memory_longest_iterations == 0:
        out.notes.append(f"T={longest}: one E-step (iterations=0); an EM iteration adds one more of the same size")
    for key, r in runs.items():
        if r.get("mode") == "checkpoint":
            rows = r["block"] + math.ceil(r["steps"] / r["block"]) + 1
            out.notes.append(f"{key}: checkpoints and block buffer hold {rows} beliefs, {rows * r['states'] * 8 / MIB:.0f} MiB")
    return out


def _end_to_end(reports: Path, map_path: Path, budget: int, workdir: Path, out: Measurement) -> Check:
    """`growbw learn` itself: the kernel's peak RSS of the whole command beside what its
    `runs` table says (measured right after learning, before the result tables)."""
    learned = workdir / "cli-run"
    cmd = [*_growbw(), "learn", str(reports), "--map", str(map_path), "--out", str(learned),
           "--algorithm", "bw", "--max-m", "14", "--iterations", "1", "--memory-mb", str(budget), "--force",
           "--catalog", str(workdir / "bench.duckdb")]  # not the user's catalog: the workdir goes
    run = run_child(cmd, ROOT)
    if run.returncode != 0:
        last = (run.stderr.strip().splitlines() or ["no output"])[-1]
        out.notes.append(f"growbw learn failed ({run.returncode}): {last}")
        return Check("growbw learn end to end", math.nan, "MiB", "", None)
    table = pq.read_table(learned / "runs.parquet", columns=["peak_rss_mb", "steps"]).to_pylist()[0]
    out.figures["cli"] = {"peak_rss_mb": run.peak_rss_mb, "runs_table_peak_rss_mb": table["peak_rss_mb"], "steps": table["steps"]}
    states = pq.read_table(learned / "runs.parquet", columns=["states"])["states"][0].as_py()
    out.notes.append(
        f"growbw learn, T={table['steps']}: the whole command peaks {run.peak_rss_mb - table['peak_rss_mb']:.0f} MiB "
        f"above the runs table's figure (taken right after learning); forward messages of the whole "
        f"trace, (T, S) = ({table['steps']}, {states}), are {table['steps'] * states * 8 / MIB:.0f} MiB"
    )
    return Check(
        f"growbw learn, whole command, T={table['steps']} (runs table: {table['peak_rss_mb']:.0f} MiB)",
        run.peak_rss_mb, "MiB", "", None,
    )


# --- 4. GROW-BW against Baum-Welch ----------------------------------------------------------


def grow_vs_bw(sizes: BenchSizes, progress: Progress) -> Measurement:
    """The paper's Table 1 on koenig96: per seed, states and run time of both learners."""
    out = Measurement("grow-vs-bw", "GROW-BW against extended Baum-Welch [2, 14]")
    topomap, truth, _ = koenig96()
    paper_experiment(topomap, truth, [0])  # compile before timing
    rows = []
    for seed in range(1, sizes.paper_seeds + 1):
        runs = [paper_experiment(topomap, truth, [seed])[0] for _ in range(max(1, sizes.repeats))]
        bw_s, grow_s = min(r.bw_seconds for r in runs), min(r.grow_seconds for r in runs)
        row = runs[-1]
        rows.append({
            "seed": seed, "steps": row.steps, "bw_states": row.bw_states, "grow_states": row.grow_states,
            "states_ratio": row.states_ratio, "bw_s": bw_s, "grow_s": grow_s, "speedup": bw_s / grow_s,
            "bw_corridor_mistakes": row.bw_corridor_mistakes, "grow_corridor_mistakes": row.grow_corridor_mistakes,
        })
        progress(f"grow-vs-bw: seed {seed}: {row.states_ratio:.2f}x fewer states, {bw_s / grow_s:.2f}x faster")
    for r in rows:
        out.checks.append(Check(
            f"seed {r['seed']}: BW {r['bw_s']:.3f} s / GROW-BW {r['grow_s']:.3f} s "
            f"({r['states_ratio']:.2f}x fewer states)", r["speedup"], "x", ">= 3x", r["speedup"] >= 3.0,
        ))
    ratios = [r["states_ratio"] for r in rows]
    speedups = [r["speedup"] for r in rows]
    out.checks.append(Check(
        f"fewer states {min(ratios):.2f}-{max(ratios):.2f}x (paper 3.66-5.67x); slowest seed",
        min(speedups), "x", ">= 3x every seed", min(speedups) >= 3.0,
    ))
    out.figures["seeds"] = rows
    out.notes.append("the paper: 3.66-5.67x fewer states, 0.53-2.08x faster")
    return out


# --- 5. ingest against AnyReader ------------------------------------------------------------


def _anyreader_loop(path: Path) -> int:
    from rosbags.highlevel import AnyReader  # noqa: PLC0415

    n = 0
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages(connections=reader.connections):
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return n


def _records_loop(path: Path) -> int:
    from pipeline.logs.reader import open_log  # noqa: PLC0415

    n = 0
    with open_log(path) as log:
        for _ in log.messages():
            n += 1
    return n


def ingest_vs_anyreader(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
    """`stages.ingest.ingest_log` of a simulated ROS 2 bag (MCAP storage) against a bare
    AnyReader loop deserialising every message of it."""
    from pipeline.hashing import tree_digest  # noqa: PLC0415
    from stages.ingest import ingest_log  # noqa: PLC0415
    from stages.simulate import simulate_log  # noqa: PLC0415

    out = Measurement("ingest", "ingest against a bare AnyReader loop")
    ex = EXAMPLES / "koenig96"
    log = workdir / "koenig96-ros2"
    summary = simulate_log(ex / "map.yaml", ex / "truth.csv", log, seed=1, coverage=sizes.ingest_coverage, fmt="ros2")
    messages = sum(summary.messages.values())
    progress(f"ingest: {messages} messages in {log.name} (ros2, mcap storage)")
    runs = iter(range(1_000_000))

    def ingest() -> Any:
        target = workdir / f"ingested-{next(runs)}"
        try:
            return ingest_log(log, target)
        finally:
            shutil.rmtree(target, ignore_errors=True)

    reader_s, n = best_time(lambda: _anyreader_loop(log), sizes.repeats)
    ingest_s, _ = best_time(ingest, sizes.repeats)
    records_s, _ = best_time(lambda: _records_loop(log), sizes.repeats)
    digest_s, _ = best_time(lambda: tree_digest(log), sizes.repeats)
    ratio = ingest_s / reader_s
    out.checks.append(Check(f"ingest_log / AnyReader loop ({n} messages)", ratio, "x", "<= 1.5x", ratio <= 1.5))
    out.checks.append(Check("  open_log records alone / AnyReader loop", records_s / reader_s, "x", "", None))
    out.checks.append(Check("  source digest alone / AnyReader loop", digest_s / reader_s, "x", "", None))
    out.figures.update(
        messages=n, coverage=sizes.ingest_coverage, log_bytes=sum(p.stat().st_size for p in log.rglob("*") if p.is_file()),
        anyreader_s=reader_s, ingest_s=ingest_s, records_s=records_s, digest_s=digest_s,
    )
    return out


# --- 6. cost against log length -------------------------------------------------------------


def linear_cost(sizes: BenchSizes, progress: Progress) -> Measurement:
    """E-step time per step at ever longer logs, koenig96 [2, lmax], fixed windows, 1 worker."""
    out = Measurement("linear", "E-step cost against log length")
    topomap, truth, _ = koenig96()
    arrays = koenig96_arrays(topomap, sizes.linear_lmax)
    plan = EStepPlan("window", block=sizes.linear_window, overlap=EStepPlan().overlap, workers=1)
    e_step(arrays, [tiled_trace(topomap, truth, 10, 1, 1, "warm")], plan)
    per_step = {}
    for steps in sizes.linear_steps:
        trace = tiled_trace(topomap, truth, steps, 1, sizes.base_coverage, f"linear-{steps}")
        repeats = sizes.repeats if steps < max(sizes.linear_steps) else 1
        took, counts = best_time(lambda: e_step(arrays, [trace], plan), repeats)
        per_step[steps] = took / steps
        progress(f"linear: T={steps}: {took:.2f} s, {1e6 * took / steps:.2f} us a step")
        out.checks.append(Check(f"E-step time per step, T={steps}", 1e6 * took / steps, "us", "", None))
    spread = max(per_step.values()) / min(per_step.values())
    out.checks.append(Check(
        f"largest / smallest time per step ({arrays.n_states} states, windows of {plan.block})",
        spread, "x", "<= 1.2x", spread <= 1.2,
    ))
    out.figures.update(
        states=arrays.n_states, transitions=len(arrays.dst), lmax=sizes.linear_lmax, plan=asdict(plan),
        seconds_per_step={str(k): v for k, v in per_step.items()},
    )
    return out


# --- the run --------------------------------------------------------------------------------

BENCHMARKS = ("estep-floor", "hmmlearn", "memory", "grow-vs-bw", "ingest", "linear", "fleet",
              "discretise", "learn-day", "nightly-spread")


# --- 7. the nightly fleet batch ---------------------------------------------------------------


def fleet_nights(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
    """`growbw nightly` over robots x nights of the hospital example, on a local Dask
    cluster of 1 and of 2 workers; and a night's learning cost as the history grows."""
    from stages.nightly import nightly  # noqa: PLC0415
    from stages.simulate import simulate_log  # noqa: PLC0415

    out = Measurement("fleet", f"nightly batch, {sizes.fleet_robots} robots x {sizes.fleet_nights} nights")
    ex = EXAMPLES / "hospital"
    fleet = workdir / "fleet"
    for r in range(sizes.fleet_robots):
        for n in range(sizes.fleet_nights):
            simulate_log(ex / "map.yaml", ex / "truth.csv", fleet / f"robot{r}" / f"2026-12-{n + 1:02d}" / "run.mcap",
                         seed=1000 * r + n, coverage=1, sensor="laser", robot_seed=r)
    shutil.copy(ex / "map.yaml", fleet / "map.yaml")
    progress(f"fleet: {sizes.fleet_robots * sizes.fleet_nights} robot-nights simulated")
    walls, learning = {}, {}
    for workers in (1, 2):
        catalog = workdir / f"fleet-{workers}" / "catalog.duckdb"
        started = time.perf_counter()
        nightly(fleet, "hospital", workspace=catalog.parent / "ws", catalog=catalog, workers=workers)
        walls[workers] = time.perf_counter() - started
        import duckdb  # noqa: PLC0415

        with duckdb.connect(str(catalog), read_only=True) as con:
            learning[workers] = [s for (s,) in con.execute("SELECT seconds FROM fleet_versions ORDER BY version").fetchall()]
        progress(f"fleet: {workers} worker(s): {walls[workers]:.1f} s")
    speedup = walls[1] / walls[2]
    out.checks.append(Check("wall time, 1 worker / 2 workers", speedup, "x", ">= 1.7x", speedup >= 1.7))
    out.checks.append(Check("  1 worker (s)", walls[1], "s", "", None))
    out.checks.append(Check("  2 workers (s)", walls[2], "s", "", None))
    nights = learning[2]
    ratio = nights[-1] / nights[0]
    out.checks.append(Check(f"learning night {len(nights)} / night 1 (2 workers)", ratio, "x", "about 1x (<= 1.5x)", ratio <= 1.5))
    if len(nights) > 2:  # night 1 grows the model from nothing; later nights warm-start
        out.checks.append(Check(f"  night {len(nights)} / night 2, both warm-started", nights[-1] / nights[1], "x", "", None))
        out.notes.append("learning per night, 2 workers: " + ", ".join(f"{s:.2f} s" for s in nights))
    out.figures.update(wall_s=walls, night_learning_s=learning)
    return out


def machine_info() -> dict[str, Any]:
    """CPU count and model, memory, OS and Python of this machine."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 1
    return {
        "cpu_count": os.cpu_count(), "usable_cpus": usable, "cpu_model": model or platform.processor(),
        "memory_mb": os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / MIB,
        "platform": platform.platform(), "python": platform.python_version(),
        "load_average": os.getloadavg(),
    }


def package_versions() -> dict[str, str | None]:
    """Versions of growbw and the packages the measured code runs on (None: not installed)."""
    out: dict[str, str | None] = {}
    for name in ("growbw", "numpy", "scipy", "numba", "llvmlite", "pyarrow", "rosbags", "mcap",
                 "mcap-ros2-support", "hmmlearn", "scikit-learn"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def run_benchmarks(
    names: Sequence[str], sizes: BenchSizes, workdir: Path, progress: Progress
) -> list[Measurement]:
    """Run the named benchmarks in order; one that fails is reported with its error."""
    runners: dict[str, Callable[[], Measurement]] = {
        "estep-floor": lambda: estep_floor(sizes, progress),
        "hmmlearn": lambda: hmmlearn_iteration(sizes, progress),
        "memory": lambda: memory_peak(sizes, workdir, progress),
        "grow-vs-bw": lambda: grow_vs_bw(sizes, progress),
        "ingest": lambda: ingest_vs_anyreader(sizes, workdir, progress),
        "linear": lambda: linear_cost(sizes, progress),
        "fleet": lambda: fleet_nights(sizes, workdir, progress),
        **_day_benchmarks(sizes, workdir, progress),
    }
    results = []
    for name in names:
        started = time.perf_counter()
        try:
            result = runners[name]()
        except Exception as err:  # a failed benchmark is a result too; the others go on
            result = Measurement(name, name, error=f"{type(err).__name__}: {err}")
        result.seconds = time.perf_counter() - started
        progress(format_table([result]))
        results.append(result)
    return results


def _day_benchmarks(sizes: BenchSizes, workdir: Path, progress: Progress) -> dict[str, Callable[[], Measurement]]:
    from stages import bench_discretise as day  # noqa: PLC0415 (it imports this module)

    return {
        "discretise": lambda: day.discretise_vs_reference(sizes, workdir, progress),
        "learn-day": lambda: day.learn_vs_anyreader(sizes, workdir, progress),
        "nightly-spread": lambda: day.nightly_spread(sizes, workdir, progress),
    }


def format_table(results: Sequence[Measurement]) -> str:
    """The measured figures as a text table: benchmark, figure, measured, target, result."""
    rows = [("benchmark", "figure", "measured", "target", "result")]
    for m in results:
        if m.error:
            rows.append((m.name, m.title, "-", "-", f"ERROR: {m.error}"))
        for k, c in enumerate(m.checks):
            rows.append((m.name if k == 0 else "", c.label, c.shown(), c.target, c.verdict))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r[:4], widths, strict=True)) + "  " + r[4] for r in rows]
    lines.insert(1, "-" * max(len(line) for line in lines))
    return "\n".join(line.rstrip() for line in lines)
