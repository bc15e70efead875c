"""`estep-floor`: the real E-step against a bare compiled CSR matrix-vector pass."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.learn.estep import EStepPlan, e_step
from pipeline.learn.inference import ModelArrays, observation_table
from pipeline.learn.kernels import backward_pass, forward_pass
from pipeline.model.params import N_CLASSES, N_REPORTS, N_SENSORS
from pipeline.model.traces import Trace
from stages.bench.baselines import bare_pass
from stages.bench.harness import BenchSizes, Check, Measurement, Progress, best_time
from stages.bench.problems import koenig96, koenig96_arrays, tiled_trace, uniform

__all__ = ["estep_floor"]


def estep_floor(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
    """The real E-step (memory mode, one worker) against one bare CSR pass, koenig96 [2, lmax]."""
    out = Measurement("estep-floor", "E-step against a bare CSR pass")
    topomap, truth, _ = koenig96()
    arrays = koenig96_arrays(topomap, sizes.estep_lmax)
    trace = tiled_trace(topomap, truth, sizes.estep_steps, 1, sizes.base_coverage, "estep")
    n, nnz = arrays.n_states, len(arrays.dst)
    plan = EStepPlan("memory", workers=1)
    start = uniform(n)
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
    start = uniform(n)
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
