"""`fleet`: `growbw nightly` on 1 and 2 Dask workers; night 5's learning against night 1's.

The fleet's modules are imported when the benchmark runs, not with the registry."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from stages.bench.harness import EXAMPLES, BenchSizes, Check, Measurement, Progress

__all__ = ["fleet_nights"]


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
