"""Benchmarks of a robot's day: the compiled discretiser against its numpy reference,
`growbw learn` end to end against a bare rosbags read of the same log, and the nightly
batch's ingest and discretise spread over Dask workers.

Each is a benchmark of `stages.bench` (sizes, workdir, progress -> Measurement), its figures ratios measured in one run, so that a loaded machine slows both
sides of each ratio alike.
"""

from __future__ import annotations

import functools
import math
import shutil
import time
from pathlib import Path

import numpy as np

from stages.bench.child import growbw_command, run_child
from stages.bench.harness import EXAMPLES, ROOT, BenchSizes, Check, Measurement, Progress, best_time
from stages.bench.ingest import _anyreader_loop

__all__ = ["DAY_COVERAGE", "discretise_vs_reference", "learn_vs_anyreader", "nightly_spread"]

DAY_COVERAGE = 13
"""Corridor traversals of the hospital example in about two hours of driving (`make bench`)."""
QUICK_DAY_COVERAGE = 2
PEAK_LEARN_MB = 453.0
"""Peak RSS of `growbw learn` on the two-hour laser log before the compiled discretiser."""
NIGHT_LOGS = 20
REFERENCE_ROUNDS = 2
"""Rounds of (compiled, reference) timings, the best of each kept (a reference run is a
minute; a shared machine's load comes and goes)."""


def _day_coverage(sizes: BenchSizes) -> int:
    return DAY_COVERAGE if sizes.ingest_coverage >= 3 else QUICK_DAY_COVERAGE


def _day_log(workdir: Path, sensor: str, coverage: int, progress: Progress) -> Path:
    """The hospital example driven `coverage` times over (seed 5) with `sensor`, as MCAP;
    simulated once per workdir."""
    from stages.simulate import simulate_log  # noqa: PLC0415

    ex = EXAMPLES / "hospital"
    log = workdir / f"hospital-{sensor}-c{coverage}.mcap"
    if not log.exists():
        summary = simulate_log(ex / "map.yaml", ex / "truth.csv", log, seed=5, coverage=coverage, sensor=sensor)
        progress(f"{log.name}: {summary.messages and sum(summary.messages.values())} messages simulated")
    return log


def discretise_vs_reference(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
    """`discretise` (compiled kernels) against `reference.discretise_reference` (today's
    numpy passes), side by side on the ingested two-hour laser log; reports compared."""
    from pipeline.discretise import discretise  # noqa: PLC0415
    from pipeline.discretise.reference import discretise_reference  # noqa: PLC0415
    from stages.discretise import ray_batches, read_odometry  # noqa: PLC0415
    from stages.ingest import ingest_log  # noqa: PLC0415

    coverage = _day_coverage(sizes)
    out = Measurement("discretise", f"compiled discretiser against the numpy reference, hospital x{coverage}")
    log = _day_log(workdir, "laser", coverage, progress)
    ingested = ingest_log(log, workdir / "discretise-ingested")
    directory = ingested.directory
    assert directory is not None, ingested.error
    import pyarrow.parquet as pq  # noqa: PLC0415

    scans = pq.ParquetFile(directory / "scans.parquet").metadata.num_rows

    def compiled():  # noqa: ANN202
        return discretise(read_odometry(directory), ray_batches(directory))

    def reference():  # noqa: ANN202
        return discretise_reference(read_odometry(directory), ray_batches(directory, reference=True))

    compiled()  # load the kernels before timing
    compiled_s = reference_s = math.inf
    for _ in range(REFERENCE_ROUNDS if sizes.repeats >= 3 else 1):  # interleaved: both see the same load
        took, new = best_time(compiled, sizes.repeats)
        compiled_s = min(compiled_s, took)
        took, old = best_time(reference, 1)
        reference_s = min(reference_s, took)
    progress(f"discretise: compiled {compiled_s:.2f} s, reference {reference_s:.2f} s ({scans} scans)")
    same = (
        new.odometry_scale == old.odometry_scale
        and all(np.array_equal(getattr(new, k), getattr(old, k)) for k in ("t_ns", "actions", "reports", "usable"))
    )
    ratio = reference_s / compiled_s
    out.checks.append(Check(f"reference / compiled discretise ({scans} scans)", ratio, "x", ">= 10x", ratio >= 10.0))
    out.checks.append(Check("  compiled (s)", compiled_s, "s", "", None))
    out.checks.append(Check("  reference (s)", reference_s, "s", "", None))
    out.checks.append(Check(f"reports identical to the reference ({len(new)} steps)", float(same), "", "1 (identical)", same))
    out.figures.update(coverage=coverage, scans=scans, steps=len(new), compiled_s=compiled_s, reference_s=reference_s)
    return out


def learn_vs_anyreader(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
    """`growbw learn LOG` end to end (ingest, discretise, learn; a fresh process) against
    a bare rosbags AnyReader loop deserialising every message of the same log, for a
    laser and a sonar log of two hours; the laser run's peak RSS."""
    coverage = _day_coverage(sizes)
    out = Measurement("learn-day", f"growbw learn against an AnyReader loop, hospital x{coverage}")
    map_path = EXAMPLES / "hospital" / "map.yaml"
    for sensor in ("laser", "sonar"):
        log = _day_log(workdir, sensor, coverage, progress)
        reader_s, messages = best_time(functools.partial(_anyreader_loop, log), 1)
        learned = workdir / f"learn-{sensor}"
        shutil.rmtree(learned, ignore_errors=True)
        cmd = [*growbw_command(), "learn", str(log), "--map", str(map_path), "--out", str(learned), "--force",
               "--catalog", str(workdir / "bench.duckdb")]  # not the user's catalog
        run = run_child(cmd, ROOT)
        if run.returncode != 0:
            last = (run.stderr.strip().splitlines() or ["no output"])[-1]
            out.notes.append(f"{sensor}: growbw learn failed ({run.returncode}): {last}")
            out.checks.append(Check(f"{sensor}: growbw learn / AnyReader loop", math.nan, "x", "<= 2x", False))
            continue
        ratio = run.seconds / reader_s
        progress(f"learn-day: {sensor}: learn {run.seconds:.1f} s, AnyReader {reader_s:.1f} s, peak {run.peak_rss_mb:.0f} MiB")
        out.checks.append(Check(f"{sensor}: growbw learn / AnyReader loop ({messages} messages)", ratio, "x", "<= 2x", ratio <= 2.0))
        out.checks.append(Check(f"  {sensor}: growbw learn (s)", run.seconds, "s", "", None))
        out.checks.append(Check(f"  {sensor}: AnyReader loop (s)", reader_s, "s", "", None))
        ingest_s = _ingest_seconds(log, workdir / f"ingest-{sensor}")
        out.checks.append(Check(f"  {sensor}: growbw ingest / AnyReader loop", ingest_s / reader_s, "x", "", None))
        if sensor == "laser":
            out.checks.append(Check(
                "laser: peak RSS of growbw learn, default budget", run.peak_rss_mb, "MiB",
                f"<= {PEAK_LEARN_MB:.0f} MiB", run.peak_rss_mb <= PEAK_LEARN_MB,
            ))
        out.figures[sensor] = {"messages": messages, "learn_s": run.seconds, "anyreader_s": reader_s, "ingest_s": ingest_s,
                               "peak_rss_mb": run.peak_rss_mb, "log_bytes": log.stat().st_size}
    return out


def _ingest_seconds(log: Path, out_dir: Path) -> float:
    """`growbw ingest LOG` in a fresh process (NaN if it fails), its output removed after."""
    shutil.rmtree(out_dir, ignore_errors=True)
    run = run_child([*growbw_command(), "ingest", str(log), "--out", str(out_dir)], ROOT)
    shutil.rmtree(out_dir, ignore_errors=True)
    return run.seconds if run.returncode == 0 else math.nan


def nightly_spread(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
    """`growbw nightly` over 20 new logs (4 robots x 5 runs of the hospital) on a local
    Dask cluster of 1 and of 2 workers: the ingest and discretise phase, and the whole night."""
    from stages.nightly import nightly  # noqa: PLC0415
    from stages.simulate import simulate_log  # noqa: PLC0415

    out = Measurement("nightly-spread", f"nightly over {NIGHT_LOGS} logs, 1 against 2 workers")
    ex = EXAMPLES / "hospital"
    fleet = workdir / "night-fleet"
    robots = 4
    for k in range(NIGHT_LOGS):
        r, n = k % robots, k // robots
        log = fleet / f"robot{r}" / f"run{n:02d}" / "run.mcap"
        if not log.exists():
            simulate_log(ex / "map.yaml", ex / "truth.csv", log, seed=100 * r + n, coverage=1, sensor="laser", robot_seed=r)
    shutil.copy(ex / "map.yaml", fleet / "map.yaml")
    progress(f"nightly-spread: {NIGHT_LOGS} logs simulated")
    phases: dict[int, dict[str, float]] = {}
    for workers in (1, 2):
        catalog = workdir / f"night-{workers}" / "catalog.duckdb"
        shutil.rmtree(catalog.parent, ignore_errors=True)
        timings: dict[str, float] = {}
        started = time.perf_counter()
        nightly(fleet, "hospital", workspace=catalog.parent / "ws", catalog=catalog, workers=workers, timings=timings)
        timings["night"] = time.perf_counter() - started
        phases[workers] = timings
        progress(f"nightly-spread: {workers} worker(s): " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
    for phase, target in (("prepare", 1.8), ("night", 1.7)):
        if phase not in phases[1] or phase not in phases[2]:
            continue
        speedup = phases[1][phase] / phases[2][phase]
        label = "ingest and discretise" if phase == "prepare" else "whole night"
        out.checks.append(Check(f"{label}, 1 worker / 2 workers", speedup, "x", f">= {target}x", speedup >= target))
        out.checks.append(Check(f"  {label}, 1 / 2 workers (s)", phases[1][phase], "s", f"{phases[2][phase]:.1f} s", None))
    out.figures["phases_s"] = phases
    return out
