"""`make paper`: the paper's Table 1 on the koenig96 example, one row per seed.

    python -m stages.experiments.paper [--seeds 8] [--map M --truth T] [--json OUT] [--q Q] [--coverage N]
        [--corridor-model parallel|linear]
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from pipeline.model.topomap import load_map
from pipeline.model.truth import load_truth
from pipeline.settings import CorridorModel, GrowSettings, LearnSettings
from pipeline.tables import atomic_write_text
from stages import batchjob
from stages.experiments.table1 import format_table, paper_experiment

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "koenig96"


app = batchjob.batch_app()
GROW = GrowSettings()


@app.command()
def main(
    seeds: Annotated[int, typer.Option(min=1, help="number of seeds (1..N)")] = 8,
    map_path: Annotated[Path, typer.Option("--map", exists=True, dir_okay=False, help="the building")] = EXAMPLE / "map.yaml",
    truth_path: Annotated[Path, typer.Option("--truth", exists=True, dir_okay=False, help="its true lengths")] = EXAMPLE / "truth.csv",
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the rows as JSON")] = None,
    q: Annotated[float, typer.Option("--q", help="GROW-BW's Q (the paper: 0.05)")] = GROW.q,
    coverage: Annotated[int, typer.Option(min=1, help="traversals of every corridor by a seed's two traces")] = 1,
    corridor_model: Annotated[CorridorModel, typer.Option("--corridor-model", help="both learners' corridor model (linear: fewer states, less exact)")] = CorridorModel.PARALLEL,
) -> None:
    """The paper's Table 1 on the koenig96 example, one row per seed."""
    topomap = load_map(map_path)
    truth = load_truth(truth_path, topomap)
    settings = LearnSettings(corridor_model=corridor_model, grow=replace(GROW, q=q))
    paper_experiment(topomap, truth, [0], settings)  # compile the kernels before timing
    rows = paper_experiment(topomap, truth, range(1, seeds + 1), settings, coverage)
    print(f"{topomap.name}: {len(topomap.corridors)} corridors in {len(topomap.groups)} groups, "
          f"two traces per seed covering every corridor {coverage}x; GROW-BW X={GROW.x} Y={GROW.y} Z={GROW.z} "
          f"P={GROW.p} Q={q}; {corridor_model} corridors")
    print(format_table(rows, len(topomap.corridors), len(topomap.groups)))
    if json_path:
        atomic_write_text(json_path, json.dumps([r.as_dict() for r in rows], indent=2) + "\n")


if __name__ == "__main__":
    batchjob.run(app, "python -m stages.experiments.paper")
