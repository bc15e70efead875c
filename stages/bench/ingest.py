"""`ingest`: `ingest_log` against merely deserialising the log with rosbags' AnyReader.

The log readers are imported when the benchmark runs, not with the registry: the memory
benchmark's child processes import `stages.bench` and should stay small."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from stages.bench.harness import EXAMPLES, BenchSizes, Check, Measurement, Progress, best_time

__all__ = ["ingest_vs_anyreader"]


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
