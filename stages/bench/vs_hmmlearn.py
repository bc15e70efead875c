"""`hmmlearn`: one EM iteration of ours against hmmlearn's dense `CategoricalHMM`."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.learn.estep import EStepPlan, e_step
from pipeline.model.params import N_REPORTS, N_SENSORS
from pipeline.model.traces import NO_READING, Trace
from stages.bench.baselines import SparseHmm, random_sparse_hmm
from stages.bench.harness import BenchSizes, Check, Measurement, Progress, best_time
from stages.bench.problems import uniform

__all__ = ["hmmlearn_iteration"]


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


def hmmlearn_iteration(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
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
            model.startprob_ = uniform(hmm.n_states) @ hmm.dense()  # our belief after one step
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
