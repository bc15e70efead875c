"""Learned results: the tables of CONTRACT section 5, evaluation, the catalog, pictures and
exports. Entry points are loaded on first use (the pictures need matplotlib, which the
catalog and the command line's fast paths do not)."""

from __future__ import annotations

from pipeline.lazy import lazy_exports


_ENTRY_POINTS = {
    "corridors_table": "learned", "corridor_lengths_table": "learned", "runs_table": "learned",
    "evaluate_corridors": "evaluate", "Evaluation": "evaluate",
    "register_runs": "catalog", "query_directory": "catalog", "connect_catalog": "catalog",
    "BriefConnection": "catalog", "CatalogBusy": "catalog",
    "STAMP": "rundir", "read_stamp": "rundir", "write_stamp": "rundir", "require_run": "rundir",
    "map_figure": "plots", "save_figure": "plots",
    "write_foxglove_map": "export", "write_model_json": "export", "load_model_json": "export",
}

__all__ = sorted(_ENTRY_POINTS)

__getattr__, __dir__ = lazy_exports(__name__, _ENTRY_POINTS)
