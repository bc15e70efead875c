"""Stage `check`: a learned run's directory -> where its map disagrees with its logs.

Reads the run's model (`model.json`), the map it learned with and the reports of its
logs (`logs/<log_id>/reports.parquet`, or the reports tables listed in `reports.txt`),
checks the map (`pipeline.check.check_map`), writes `map_issues.parquet` and, with a fix
file, the map with the findings' edits applied (comments kept).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from pipeline.check import (
    MapEdit,
    CheckResult,
    CheckSettings,
    check_map,
    map_issues_table,
    write_fixed_map,
)
from pipeline.check.budget import check_budget
from pipeline.errors import GrowbwError, MapError
from pipeline.hashing import file_digest
from pipeline.model.params import ModelParams
from pipeline.model.pomdp import Pomdp
from pipeline.model.topomap import TopoMap, load_map, map_to_spec
from pipeline.model.traces import Trace, read_reports
from pipeline.settings import CorridorModel, GrowSettings, LearnSettings
from pipeline.tables import read_table, write_table

__all__ = ["REPORTS_LIST", "CheckOutcome", "check_learned", "check_run", "run_reports", "same_map"]

REPORTS_LIST = "reports.txt"
"""In a run's directory: the reports tables it learned from, one path a line."""


@dataclass(frozen=True)
class CheckOutcome:
    run_dir: Path
    run_id: str
    result: CheckResult
    fixed: Path | None = None
    left_out: tuple[tuple[MapEdit, str], ...] = ()
    """Suggested edits `--fix` left out of the fixed map, and why."""


def same_map(a: TopoMap, b: TopoMap) -> str | None:
    """None when two maps are the same map; else what differs, in a few words."""
    sa, sb = map_to_spec(a), map_to_spec(b)
    for section in ("nodes", "corridors"):
        if set(sa[section]) != set(sb[section]):
            extra = sorted(set(sa[section]) ^ set(sb[section]))
            return f"{section} differ ({', '.join(extra[:3])})"
        for name in sa[section]:
            if sa[section][name] != sb[section][name]:
                return f"{section}.{name} differs"
    if sorted(map(sorted, sa["equal_length"])) != sorted(map(sorted, sb["equal_length"])):
        return "equal_length differs"
    return None


def run_reports(run_dir: Path) -> list[Path]:
    """The reports tables of a run's logs."""
    usage = run_dir / "usage.parquet"
    if not usage.exists():
        raise GrowbwError(f"{run_dir}: no usage.parquet: not a learned run (run growbw learn first)")
    log_ids = read_table("usage", usage).column("log_id").to_pylist()
    listed = run_dir / REPORTS_LIST
    candidates = [Path(p) for p in listed.read_text().splitlines() if p.strip()] if listed.exists() else []
    found = []
    for log_id in log_ids:
        own = run_dir / "logs" / log_id / "reports.parquet"
        if own.exists():
            found.append(own)
    # a run directory copied or moved keeps its logs/ and lists the old ones: one log once
    held = {file_digest(p) for p in found}
    for path in candidates:
        if path.exists() and (digest := file_digest(path)) not in held:
            found.append(path)
            held.add(digest)
    if not found:
        raise GrowbwError(f"{run_dir}: the reports of its logs are gone (logs/<log_id>/reports.parquet)")
    return sorted(found)


def _settings_of(pomdp: Pomdp, seed: int = 0, min_m: int | None = None, max_m: int | None = None) -> LearnSettings:
    """The learn settings a check of `pomdp` needs: its Q and corridor model, the run's
    seed, and the bounds its learn gave groups the map leaves open (`--min-m`, `--max-m`:
    how short a new corridor starts, how far a dropped bound may grow)."""
    return LearnSettings(
        grow=GrowSettings(q=pomdp.q), corridor_model=CorridorModel(pomdp.corridor_model), seed=seed,
        min_m=LearnSettings.min_m if min_m is None else min_m, max_m=max_m,
    )


def _run_settings(run_dir: Path, pomdp: Pomdp) -> tuple[LearnSettings, float | None]:
    """The run's settings as its check needs them (`_settings_of`) and its learning's
    E-step work (None where not recorded), from `runs.parquet`; the defaults without it."""
    path = run_dir / "runs.parquet"
    row = (read_table("runs", path).to_pylist() or [{}])[0] if path.exists() else {}
    work = row.get("e_step_work")
    settings = _settings_of(pomdp, int(row.get("seed") or 0), row.get("min_m"), row.get("max_m"))
    return settings, None if work is None else float(work)


def check_learned(
    pomdp: Pomdp, params: ModelParams, logs: list[Trace], run_dir: Path, run_id: str,
    settings: LearnSettings | None = None, check: CheckSettings | None = None,
) -> CheckResult:
    """Check a model just learned and write `map_issues.parquet` into the run's directory."""
    result = check_map(pomdp, params, logs, settings or _settings_of(pomdp), check)
    write_table(map_issues_table(result, run_id), run_dir / "map_issues.parquet")
    return result


def check_run(
    run_dir: Path,
    map_path: Path | None = None,
    fix: Path | None = None,
    check: CheckSettings | None = None,
) -> CheckOutcome:
    """`growbw check RUN [--map M] [--fix OUT]`."""
    from pipeline.results.export import load_model_json
    from stages.report import report_run

    if not run_dir.is_dir() or not (run_dir / "model.json").exists():
        raise GrowbwError(f"{run_dir}: not a learned run (no model.json; run growbw learn first)")
    if (run_dir / "state.json").exists() and not (run_dir / "usage.parquet").exists():
        raise GrowbwError(
            f"{run_dir}: a nightly model version, not a run of growbw learn: the nightly checked its map "
            "already, and its findings are in its map_issues.parquet (the catalog's map_issues view)"
        )
    model = load_model_json(run_dir / "model.json")
    stamp = run_dir / "run_id"
    run_id = stamp.read_text().strip() if stamp.exists() else ""
    source = map_path or run_dir / "map.yaml"
    if map_path is not None:
        given = load_map(map_path)
        differs = same_map(given, model.pomdp.topomap)
        if differs:
            raise MapError(f"{map_path}: not the map run {run_id or run_dir} learned with: {differs}")
    logs = [t for path in run_reports(run_dir) for t in read_reports(path)]
    # as `learn` checked it: its seed, and its budget unless one is given
    settings, work = _run_settings(run_dir, model.pomdp)
    check = check or CheckSettings()
    if check.budget_work is None:
        check = replace(check, budget_work=check_budget(work))
    result = check_learned(model.pomdp, model.params, logs, run_dir, run_id, settings, check)
    report_run(run_dir, None)
    if fix is None:
        return CheckOutcome(run_dir, run_id, result)
    written = write_fixed_map(source, [f.edit for f in result.findings if f.edit is not None], fix)
    return CheckOutcome(run_dir, run_id, result, fix, written.left_out)
