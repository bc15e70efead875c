"""Stage `report`: a learned run's directory -> pictures, report.html and exports.

Writes into the run's directory: `plots/` (map, lengths, bounds, entropy as PNG and SVG),
`report.html` (the pictures and the tables), `map.mcap` (the learned map for Foxglove),
`model.json` (the learned POMDP for navigation code) and `map.yaml` (the map learned
against, as its file was written, so that the directory stands on its own). A fleet
version is a run too: its map is read from its `model.json`, and its report shows the
robots' models and health.

Mistakes are marked against a truth at a tolerance: those given, or else those of the
run's evaluation (`metrics.parquet`), so the picture and the score always agree.
"""

from __future__ import annotations

import html
import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from ruamel.yaml import YAML

from pipeline.errors import GrowbwError
from pipeline.learn.grow_bw import LearnResult
from pipeline.model.topomap import TopoMap, load_map, map_to_spec, parse_map
from pipeline.model.truth import load_truth
from pipeline.results.export import write_foxglove_map, write_model_json
from pipeline.results.plots import (
    bounds_figure,
    entropy_figure,
    lengths_figure,
    map_figure,
    save_figure,
)
from pipeline.results.rundir import find_tables, read_stamp, require_run
from pipeline.tables import atomic_write_text, read_table

__all__ = ["PICTURES", "Marking", "write_map_copy", "write_pictures", "write_report", "report_run", "plot_run", "run_map"]


@dataclass(frozen=True)
class Marking:
    """The truth mistakes are marked against, and the error allowed before one counts."""

    truth: Mapping[str, int]
    tolerance_m: int
    source: str


def write_map_copy(run_dir: Path, topomap: TopoMap) -> Path:
    """The map a run learned with, as `map.yaml` in its directory: the file it was read
    from, as written (its comments and style are what `growbw check RUN --fix` keeps),
    where that file still is this map; else the map itself, written out."""
    path = run_dir / "map.yaml"
    source = Path(topomap.source)
    try:
        as_written = source.is_file() and source.resolve() != path.resolve()
        if as_written and map_to_spec(load_map(source)) == map_to_spec(topomap):
            atomic_write_text(path, source.read_text(encoding="utf-8"))
            return path
    except (OSError, GrowbwError):
        pass  # gone or changed since: the map itself
    buf = io.StringIO()
    YAML().dump(map_to_spec(topomap), buf)
    atomic_write_text(path, buf.getvalue())
    return path


def run_map(run_dir: Path) -> TopoMap:
    """The map a run learned against: its `map.yaml`, or (a fleet version) its model.json's."""
    if (run_dir / "map.yaml").exists():
        return load_map(run_dir / "map.yaml")
    model = run_dir / "model.json"
    if model.exists():
        try:
            return parse_map(json.loads(model.read_text())["map"], source=str(model))
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise GrowbwError(f"{model}: no map in it ({err})") from None
    raise GrowbwError(f"{run_dir}: neither map.yaml nor model.json: not a learned run")


def _rows(run_dir: Path, name: str) -> list[dict]:
    path = run_dir / f"{name}.parquet"
    return read_table(name, path).to_pylist() if path.exists() else []


def _log_names(run_dir: Path) -> dict[str, str]:
    """log_id (a content hash) -> the log's file name, from the manifests under `logs/`."""
    names = {}
    for path in find_tables([run_dir / "logs"]).other_files.get("logs", []):
        for row in read_table("logs", path).select(["log_id", "path"]).to_pylist():
            names[row["log_id"]] = Path(row["path"]).name
    return names


PICTURES = ("map", "lengths", "bounds", "entropy")
"""The run's pictures (`plots/NAME.png` and `.svg`); only the map shows the map check's findings."""


def write_pictures(
    run_dir: Path, topomap: TopoMap, marking: Marking | None = None, which: Sequence[str] = PICTURES
) -> list[Path]:
    """The run's pictures named in `which`, from its tables, into `run_dir/plots/`."""
    plots = run_dir / "plots"
    plots.mkdir(exist_ok=True)
    corridors = _rows(run_dir, "corridors")
    groups = {r["corridor"]: r["grp"] for r in corridors}
    truth, tolerance = (marking.truth, marking.tolerance_m) if marking else (None, 0)
    out: list[Path] = []
    if "map" in which:
        out += save_figure(
            map_figure(topomap, corridors, truth, tolerance_m=tolerance, issues=_rows(run_dir, "map_issues")), plots / "map"
        )
    if "lengths" in which:
        out += save_figure(lengths_figure(_rows(run_dir, "corridor_lengths"), groups), plots / "lengths")
    rounds = _rows(run_dir, "rounds")
    if rounds and "bounds" in which:
        out += save_figure(bounds_figure(rounds), plots / "bounds")
    posteriors = _rows(run_dir, "posteriors") if "entropy" in which else []
    if posteriors:
        out += save_figure(entropy_figure(posteriors, _log_names(run_dir)), plots / "entropy")
    return out


def utc(t_ns: object) -> str:
    """Nanoseconds since the epoch as readable UTC."""
    if not isinstance(t_ns, int):
        return "" if t_ns is None else str(t_ns)
    return datetime.fromtimestamp(t_ns / 1e9, tz=UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"


def _table_html(rows: Sequence[Mapping], columns: Sequence[str]) -> str:
    def cell(v: object) -> str:
        return html.escape(f"{v:.3g}" if isinstance(v, float) else "" if v is None else str(v))

    columns = [c for c in columns if any(c in r for r in rows)]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{cell(r.get(c))}</td>" for c in columns) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _score_html(metrics: Sequence[Mapping], marking: Marking | None) -> str:
    if marking is None:
        return "<p class='note'>Not evaluated: no truth, so no mistakes are marked (<code>growbw evaluate DIR --truth T</code>).</p>"
    line = f"Mistakes are marked against <code>{html.escape(marking.source)}</code> at a tolerance of {marking.tolerance_m} m"
    line += " (a corridor counts as a mistake when its most probable length is off by more than that)."
    if metrics:
        m = metrics[0]
        line += (f" Score: {m['corridor_mistakes']} of {m['corridors']} corridors, {m['group_mistakes']} of "
                 f"{m['groups']} groups wrong; largest error {m['max_error_m']} m.")
    return f"<p class='score'>{line}</p>"


_STYLE = (
    "<style>body{font-family:sans-serif;margin:2em;max-width:1300px}table{border-collapse:collapse;margin:1em 0}"
    "td,th{border:1px solid #ccc;padding:2px 6px;font-size:12px}th{background:#f3f3f3}"
    "svg{max-width:100%;height:auto}.score{font-size:15px;background:#f6f8fa;padding:.6em;border-left:4px solid #2e7d32}"
    ".note{color:#555}</style>"
)


def write_report(run_dir: Path, marking: Marking | None = None) -> Path:
    """`report.html`: the score, the pictures (inline SVG) and the learned tables."""
    run = (_rows(run_dir, "runs") or [{}])[0]
    run_id = read_stamp(run_dir) or run.get("run_id", "")
    names = _log_names(run_dir)
    title = f"{run.get('map') or run_map(run_dir).name}: run {run_id}"
    if run.get("algorithm"):
        title += f", learned by {run['algorithm']}"
    health = _rows(run_dir, "fleet_health")
    if health:  # a fleet version
        title += f": night {health[0]['night']}, {len({h['robot'] for h in health})} robot(s)"
    shown = {**run, "first_t_ns": utc(run.get("first_t_ns")), "last_t_ns": utc(run.get("last_t_ns"))} if run else {}
    if run:
        shown["data_from"], shown["data_to"] = shown.pop("first_t_ns"), shown.pop("last_t_ns")
    parts = [
        f"<!doctype html><meta charset='utf-8'><title>growbw {html.escape(str(run_id))}</title>",
        _STYLE,
        f"<h1>{html.escape(title)}</h1>",
        _score_html(_rows(run_dir, "metrics"), marking),
    ]
    if shown:
        parts.append(_table_html([shown], list(shown)))
    for name, heading in (("map", "The map to the learned scale"), ("lengths", "Length distributions"),
                          ("bounds", "GROW-BW's bounds"), ("entropy", "Belief entropy along each log")):
        svg = run_dir / "plots" / f"{name}.svg"
        if svg.exists():
            text = svg.read_text()
            parts.append(f"<h2>{heading}</h2>" + text[text.index("<svg"):])
    usage = [{**u, "log": names.get(u["log_id"], u["log_id"])} for u in _rows(run_dir, "usage")]
    for name, columns, rows in (
        ("map_issues", ["rank", "kind", "place", "heading", "evidence_bits", "detail", "suggestion"], None),
        ("corridors", ["corridor", "grp", "learned_length_m", "probability", "length_m", "length_lo_m", "length_hi_m", "min_m", "max_m", "open_ended", "sketch_m"], None),
        ("metrics", ["corridor_mistakes", "corridors", "group_mistakes", "groups", "tolerance_m", "max_error_m", "truth_path"], None),
        ("usage", ["log", "steps", "usable_steps", "unexplained_steps", "used_steps", "pieces", "used_fraction"], usage),
        ("fleet_health", ["night", "robot", "steps", "sensor_moved", "actuator_moved", "sensor_from_fleet", "actuator_from_fleet", "flagged"], None),
        ("actuator_model", ["action", "outcome", "probability"], None),
        ("sensor_model", ["sensor", "truth", "report", "probability"], None),
        ("robot_actuator_model", ["robot", "action", "outcome", "probability"], None),
        ("robot_sensor_model", ["robot", "sensor", "truth", "report", "probability"], None),
    ):
        rows = _rows(run_dir, name) if rows is None else rows
        if rows:
            parts.append(f"<h2>{name}</h2>" + _table_html(rows, columns))
    path = run_dir / "report.html"
    atomic_write_text(path, "\n".join(parts) + "\n")
    return path


def _marking(run_dir: Path, topomap: TopoMap, truth_path: Path | None, tolerance_m: int | None) -> Marking | None:
    """What to mark mistakes against: the truth and tolerance given, else the evaluation's."""
    metrics = (_rows(run_dir, "metrics") or [{}])[0]
    if truth_path is None and metrics.get("truth_path") and Path(metrics["truth_path"]).exists():
        truth_path = Path(metrics["truth_path"])
    if truth_path is None:
        return None
    if tolerance_m is None:
        same = metrics.get("truth_path") == str(Path(truth_path).resolve())
        tolerance_m = int(metrics["tolerance_m"]) if same and metrics.get("tolerance_m") is not None else 0
    return Marking(load_truth(truth_path, topomap), tolerance_m, _shown(Path(truth_path)))


def _shown(path: Path) -> str:
    """A path as the user would type it here: relative to the working directory when inside it."""
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def report_run(
    run_dir: Path, result: LearnResult | None = None, truth_path: Path | None = None, tolerance_m: int | None = None,
    pictures: Sequence[str] = PICTURES,
) -> list[Path]:
    """Everything of this stage for a run (the model exports need the LearnResult);
    `pictures`: those to draw (the others drawn already, as `learn` does during its check)."""
    topomap = result.pomdp.topomap if result is not None else run_map(run_dir)
    out = []
    if result is not None:
        out.append(write_map_copy(run_dir, topomap))
        out.append(write_model_json(run_dir / "model.json", result.pomdp, result.params))
    if result is not None or not (run_dir / "map.mcap").exists():
        out.append(write_foxglove_map(run_dir / "map.mcap", topomap, _rows(run_dir, "corridors")))
    marking = _marking(run_dir, topomap, truth_path, tolerance_m)
    out += write_pictures(run_dir, topomap, marking, pictures)
    out.append(write_report(run_dir, marking))
    return out


def plot_run(run_dir: Path, truth_path: Path | None = None, tolerance_m: int | None = None) -> list[Path]:
    """`growbw plot`: the pictures and report of a complete run or fleet version."""
    require_run(run_dir)
    return report_run(run_dir, None, truth_path, tolerance_m)
