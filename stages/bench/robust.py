"""`robust`: the robust learner (several starts) against one GROW-BW run, in time and memory.

On koenig96 and the hospital (simulated, laser, coverage 2) and on the real ACES log when
`../shared/data/real/aces/` (or `$GROWBW_REAL_DATA/aces`) is there: each learner in a fresh
process under the same `--memory-mb`, its learning time (the process's own measure, without
start-up and result tables) and its peak RSS.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from stages.bench.child import run_child
from stages.bench.harness import EXAMPLES, ROOT, BenchSizes, Check, Measurement, Progress

__all__ = ["robust_vs_single", "robust_child"]

MEMORY_MB = 600
"""The budget both learners get (`--memory-mb`)."""
TARGET_RATIO = 3.0
_CHILD = "import sys; from stages.bench.robust import robust_child; robust_child(sys.argv[1])"


def robust_child(spec_json: str) -> None:
    """In a fresh process: learn a reports table as `growbw learn` does with `starts`
    starts; print one JSON line: learning seconds, the process's peak RSS, the lengths."""
    from pipeline.learn.evidence import bridged_pieces  # noqa: PLC0415
    from pipeline.learn.restarts import learn_robust  # noqa: PLC0415
    from pipeline.model.topomap import load_map  # noqa: PLC0415
    from pipeline.model.traces import read_reports  # noqa: PLC0415
    from pipeline.results.learned import peak_rss_mb  # noqa: PLC0415
    from pipeline.settings import LearnSettings  # noqa: PLC0415

    spec = json.loads(spec_json)
    settings = LearnSettings(starts=spec["starts"], memory_mb=spec["memory_mb"], max_m=spec["max_m"], seed=1)
    logs = read_reports(Path(spec["reports"]))
    traces = [p for log in logs for p in bridged_pieces(log, settings.bridge_steps)]
    robust = learn_robust(load_map(spec["map"]), traces, settings)
    print(json.dumps({"seconds": robust.result.seconds, "peak_rss_mb": peak_rss_mb(), "steps": robust.result.steps}))


def _aces() -> Path | None:
    base = Path(os.environ.get("GROWBW_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))
    aces = base / "aces"
    return aces if (aces / "bag").exists() and (aces / "map.yaml").exists() else None


def _reports(name: str, log: Path, workdir: Path) -> Path:
    from stages.discretise import discretise_if_needed  # noqa: PLC0415
    from stages.ingest import ingest_log  # noqa: PLC0415

    ingested = ingest_log(log, workdir / f"robust-{name}")
    assert ingested.directory is not None and ingested.log_id is not None, ingested.error
    return discretise_if_needed(ingested.directory, ingested.log_id)


def _problems(workdir: Path, progress: Progress) -> list[tuple[str, Path, Path, int]]:
    """(name, reports, map, max_m) of each building measured."""
    from stages.simulate import simulate_log  # noqa: PLC0415

    out = []
    for building in ("koenig96", "hospital"):
        ex = EXAMPLES / building
        log = workdir / f"robust-{building}.mcap"
        if not log.exists():
            simulate_log(ex / "map.yaml", ex / "truth.csv", log, seed=2, coverage=2, sensor="laser")
        out.append((building, _reports(building, log, workdir), ex / "map.yaml", 30))
    aces = _aces()
    if aces is not None:
        out.append(("aces", _reports("aces", aces / "bag", workdir), aces / "map.yaml", 40))
    else:
        progress("robust: no ACES log (../shared/data/real/aces): koenig96 and the hospital only")
    return out


def _learn(reports: Path, map_path: Path, starts: int, max_m: int) -> dict[str, Any]:
    spec = {"reports": str(reports), "map": str(map_path), "starts": starts, "memory_mb": MEMORY_MB, "max_m": max_m}
    run = run_child([sys.executable, "-c", _CHILD, json.dumps(spec)], ROOT)
    if run.returncode != 0:
        last = (run.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"robust: learning {reports} with {starts} start(s) failed: {last}")
    row = json.loads(run.stdout.strip().splitlines()[-1])
    row["child_peak_rss_mb"] = run.peak_rss_mb
    return row


def robust_vs_single(sizes: BenchSizes, workdir: Path, progress: Progress) -> Measurement:
    """Per building: the robust learner's time over one GROW-BW run's, and both peaks."""
    from pipeline.settings import LearnSettings  # noqa: PLC0415

    starts = LearnSettings().starts
    out = Measurement("robust", f"the robust learner ({starts} starts) against one GROW-BW run, --memory-mb {MEMORY_MB}")
    for name, reports, map_path, max_m in _problems(workdir, progress):
        single = min((_learn(reports, map_path, 1, max_m) for _ in range(max(1, min(sizes.repeats, 2)))),
                     key=lambda r: r["seconds"])
        robust = _learn(reports, map_path, starts, max_m)
        ratio = robust["seconds"] / single["seconds"] if single["seconds"] > 0 else math.nan
        progress(f"robust: {name}: {robust['seconds']:.1f} s against {single['seconds']:.1f} s "
                 f"({ratio:.2f}x), peak {robust['child_peak_rss_mb']:.0f} / {single['child_peak_rss_mb']:.0f} MiB")
        out.checks.append(Check(f"{name} ({single['steps']} steps): robust / one run", ratio, "x",
                                f"<= {TARGET_RATIO:g}x", ratio <= TARGET_RATIO))
        out.checks.append(Check(f"  {name}: one run (s)", single["seconds"], "s", "", None))
        peak = robust["child_peak_rss_mb"]
        out.checks.append(Check(
            f"  {name}: peak RSS of the robust learner (one run: {single['child_peak_rss_mb']:.0f} MiB)", peak, "MiB",
            f"<= {MEMORY_MB} MiB", peak <= MEMORY_MB,
        ))
        out.figures[name] = {"single": single, "robust": robust, "ratio": ratio}
    out.notes.append("the whole process's peak, interpreter and libraries included, against the budget")
    return out
