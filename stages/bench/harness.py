"""The bench harness: what a benchmark returns (`Measurement`, its `Check`s), the problem
sizes of a run (`BenchSizes`), timing (`best_time`), running a set of benchmarks and their
table. A benchmark is a function `(sizes, workdir, progress) -> Measurement`, registered
by name in `stages.bench.BENCHMARKS`.

Every benchmark times two things on the same machine in the same run and reports their
ratio against a target, so the figures mean the same on a slow laptop and a fast server.
Times are `time.perf_counter` seconds, the best of a few runs where a run is short.
Nothing here tunes itself to pass: a target that is missed is reported with the measured
number.
"""

from __future__ import annotations

import importlib.metadata
import math
import os
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeVar

__all__ = [
    "Benchmark",
    "Progress",
    "Check",
    "Measurement",
    "HmmCase",
    "BenchSizes",
    "FULL",
    "QUICK",
    "best_time",
    "run_benchmarks",
    "format_table",
    "machine_info",
    "package_versions",
    "ROOT",
    "EXAMPLES",
    "MIB",
]

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
MIB = 2**20

R = TypeVar("R")
Progress = Callable[[str], None]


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


Benchmark = Callable[[BenchSizes, Path, Progress], Measurement]
"""A benchmark: problem sizes, a scratch directory and a progress callback in, a
`Measurement` out."""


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
    benchmarks: Mapping[str, Benchmark], sizes: BenchSizes, workdir: Path, progress: Progress
) -> list[Measurement]:
    """Run the benchmarks in order; one that fails is reported with its error, the others go on."""
    results = []
    for name, benchmark in benchmarks.items():
        started = time.perf_counter()
        try:
            result = benchmark(sizes, workdir, progress)
        except Exception as err:  # noqa: BLE001 - a failed benchmark is a result too
            result = Measurement(name, name, error=f"{type(err).__name__}: {err}")
        result.seconds = time.perf_counter() - started
        progress(format_table([result]))
        results.append(result)
    return results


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
