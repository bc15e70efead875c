"""`grow-vs-bw`: GROW-BW against extended Baum-Welch [2, 14] (the paper's Table 1)."""

from __future__ import annotations

from pathlib import Path

from stages.bench.harness import BenchSizes, Check, Measurement, Progress
from stages.bench.problems import koenig96
from stages.experiments.table1 import paper_experiment

__all__ = ["grow_vs_bw"]


def grow_vs_bw(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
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
