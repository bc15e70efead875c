"""`linear`: E-step time per step as the log grows 100-fold."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from pipeline.learn.estep import EStepPlan, e_step
from stages.bench.harness import BenchSizes, Check, Measurement, Progress, best_time
from stages.bench.problems import koenig96, koenig96_arrays, tiled_trace

__all__ = ["linear_cost"]


def linear_cost(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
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
        took, _ = best_time(lambda: e_step(arrays, [trace], plan), repeats)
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
