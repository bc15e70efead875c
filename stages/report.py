"""Stage `report`: a learned run's directory -> pictures, report.html and exports.

Writes into the run's directory: `plots/` (map, lengths, bounds, entropy as PNG and SVG),
`report.html` (the pictures and the tables), `map.mcap` (the learned map for Foxglove),
`model.json` (the learned POMDP for navigation code) and `map.yaml` (the map learned
against, so that the directory stands on its own).
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from pathlib import Path

from ruamel.yaml import YAML

from pipeline.results.export import write_foxglove_map, write_model_json
from pipeline.learn.grow_bw import LearnResult
from pipeline.results.plots import bounds_figure, entropy_figure, lengths_figure, map_figure, save_figure
from pipeline.tables import atomic_write_text, read_table
from pipeline.model.topomap import TopoMap, load_map, map_to_spec
from pipeline.model.truth import load_truth

__all__ = ["write_map_copy", "write_pictures", "write_report", "report_run"]


def write_map_copy(run_dir: Path, topomap: TopoMap) -> Path:
    import io

    buf = io.StringIO()
    YAML().dump(map_to_spec(topomap), buf)
    path = run_dir / "map.yaml"
    atomic_write_text(path, buf.getvalue())
    return path


def _rows(run_dir: Path, name: str) -> list[dict]:
    path = run_dir / f"{name}.parquet"
    return read_table(name, path).to_pylist() if path.exists() else []


def write_pictures(run_dir: Path, topomap: TopoMap, truth: Mapping[str, int] | None = None) -> list[Path]:
    """The run's pictures, from its tables, into `run_dir/plots/`."""
    plots = run_dir / "plots"
    plots.mkdir(exist_ok=True)
    corridors = _rows(run_dir, "corridors")
    groups = {r["corridor"]: r["grp"] for r in corridors}
    out = save_figure(map_figure(topomap, corridors, truth, issues=_rows(run_dir, "map_issues")), plots / "map")
    out += save_figure(lengths_figure(_rows(run_dir, "corridor_lengths"), groups), plots / "lengths")
    out += save_figure(bounds_figure(_rows(run_dir, "rounds")), plots / "bounds")
    posteriors = _rows(run_dir, "posteriors")
    if posteriors:
        out += save_figure(entropy_figure(posteriors), plots / "entropy")
    return out


def _table_html(rows: Sequence[Mapping], columns: Sequence[str]) -> str:
    def cell(v: object) -> str:
        return html.escape(f"{v:.3g}" if isinstance(v, float) else str(v))

    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{cell(r.get(c))}</td>" for c in columns) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def write_report(run_dir: Path) -> Path:
    """`report.html`: the pictures (inline SVG) and the learned tables."""
    run = (_rows(run_dir, "runs") or [{}])[0]
    parts = [
        "<!doctype html><meta charset='utf-8'><title>growbw run</title>",
        "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #ccc;padding:2px 6px;font-size:12px}svg{max-width:100%;height:auto}</style>",
        f"<h1>{html.escape(str(run.get('map', '')))}: learned by {html.escape(str(run.get('algorithm', '')))}</h1>",
        _table_html([run], list(run)),
    ]
    for name, title in (("map", "The map to the learned scale"), ("lengths", "Length distributions"),
                        ("bounds", "GROW-BW's bounds"), ("entropy", "Belief entropy along each log")):
        svg = run_dir / "plots" / f"{name}.svg"
        if svg.exists():
            text = svg.read_text()
            parts.append(f"<h2>{title}</h2>" + text[text.index("<svg"):])
    for name, columns in (
        ("map_issues", ["rank", "kind", "place", "heading", "evidence_bits", "detail", "suggestion"]),
        ("corridors", ["corridor", "grp", "learned_length_m", "probability", "min_m", "max_m", "open_ended", "sketch_m"]),
        ("metrics", ["corridor_mistakes", "corridors", "group_mistakes", "groups", "tolerance_m", "max_error_m"]),
        ("usage", ["log_id", "steps", "usable_steps", "unexplained_steps", "used_steps", "pieces", "used_fraction"]),
        ("actuator_model", ["action", "outcome", "probability"]),
        ("sensor_model", ["sensor", "truth", "report", "probability"]),
    ):
        rows = _rows(run_dir, name)
        if rows:
            parts.append(f"<h2>{name}</h2>" + _table_html(rows, columns))
    path = run_dir / "report.html"
    atomic_write_text(path, "\n".join(parts) + "\n")
    return path


def report_run(run_dir: Path, result: LearnResult | None = None, truth_path: Path | None = None) -> list[Path]:
    """Everything of this stage for a run (the model exports need the LearnResult)."""
    topomap = result.pomdp.topomap if result is not None else load_map(run_dir / "map.yaml")
    truth = load_truth(truth_path, topomap) if truth_path is not None else None
    out = [write_map_copy(run_dir, topomap)] if result is not None else []
    if result is not None:
        out.append(write_model_json(run_dir / "model.json", result.pomdp, result.params))
        out.append(write_foxglove_map(run_dir / "map.mcap", topomap, _rows(run_dir, "corridors")))
    out += write_pictures(run_dir, topomap, truth)
    out.append(write_report(run_dir))
    return out
