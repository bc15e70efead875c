"""`memory`: peak RSS of learning in fresh processes as the log grows, under a budget."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from pipeline.model.traces import traces_to_table
from pipeline.tables import write_table
from stages.bench.child import growbw_command, learn_in_child, run_child
from stages.bench.harness import MIB, ROOT, BenchSizes, Check, Measurement, Progress
from stages.bench.problems import koenig96, tiled_trace

__all__ = ["memory_peak"]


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
            runs[key] = learn_in_child(paths[steps], map_path, **spec)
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
    cmd = [*growbw_command(), "learn", str(reports), "--map", str(map_path), "--out", str(learned),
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
