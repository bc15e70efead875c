"""A big building, generated: 100 corridors of 10-50 m on a grid, simulated and learned.

    python -m stages.experiments.bigbuilding [--corridors 100] [--seed 1] [--coverage 1] [--json OUT]
        [--variants sketch,topology] [--corridor-models parallel]

Reports, per learner variant, the final model's states, the learning time, and mistakes
(exact, and within 1 m). `sketch` gives the map rough sketch coordinates (off by about
15 % of a spacing); `topology` gives none, so GROW-BW grows every corridor from 3 m.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from ruamel.yaml import YAML

from pipeline.sim.buildings import grid_building
from pipeline.learn.grow_bw import LearnSettings
from pipeline.settings import CorridorModel
from pipeline.tables import atomic_write_text
from stages import batchjob
from stages.evaluate import evaluate_run
from stages.learn import learn_inputs
from stages.simulate import simulate_log


def write_building(directory: Path, spec: dict, truth: dict[str, int]) -> tuple[Path, Path]:
    directory.mkdir(parents=True, exist_ok=True)
    map_path, truth_path = directory / "map.yaml", directory / "truth.csv"
    yaml_writer = YAML()
    yaml_writer.default_flow_style = None
    with map_path.open("w") as f:
        yaml_writer.dump(spec, f)
    truth_path.write_text("corridor,length_m\n" + "".join(f"{c},{v}\n" for c, v in truth.items()))
    return map_path, truth_path


app = batchjob.batch_app()


@app.command()
def main(
    corridors: Annotated[int, typer.Option(min=1, help="corridors of the generated grid building")] = 100,
    seed: Annotated[int, typer.Option(min=0, help="seed of the building and of the simulation")] = 1,
    coverage: Annotated[int, typer.Option(min=1, help="traversals of every corridor")] = 1,
    variants: Annotated[str, typer.Option(help="sketch (rough sketch coordinates) and/or topology (none), comma-separated")] = "sketch,topology",
    corridor_models: Annotated[str, typer.Option("--corridor-models", help="parallel and/or linear, comma-separated")] = "parallel",
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the rows as JSON")] = None,
) -> None:
    """A big building, generated: simulated and learned; states, time and mistakes per learner variant."""
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="growbw-big-") as tmp:
        work = Path(tmp)
        for variant in variants.split(","):
            rng = np.random.default_rng(seed)
            building = grid_building(
                corridors, rng, sketch_error=0.15 if variant == "sketch" else None,
                name=f"grid{corridors}",
            )
            map_path, truth_path = write_building(work / variant, building.spec, building.truth)
            log = work / variant / "run.mcap"
            started = time.perf_counter()
            sim = simulate_log(map_path, truth_path, log, seed, coverage, "laser", "mcap")
            sim_s = time.perf_counter() - started
            for model in corridor_models.split(","):
                out = work / variant / f"out-{model}"
                settings = LearnSettings(max_m=60, seed=seed, corridor_model=CorridorModel.parse(model, "--corridor-models"))
                started = time.perf_counter()
                outcome = learn_inputs([log], map_path, out, settings)
                learn_s = time.perf_counter() - started
                exact = evaluate_run(out, truth_path, 0)
                within = evaluate_run(out, truth_path, 1)
                r = outcome.result
                if r is None:  # a fresh directory is never up to date
                    continue
                rows.append({
                    "variant": variant, "corridor_model": model, "corridors": corridors,
                    "total_length_m": int(sum(building.truth.values())),
                    "driven_m": round(sim.distance_m), "simulated_s": round(sim.duration_s),
                    "simulation_seconds": round(sim_s, 1), "steps": r.steps,
                    "states": r.pomdp.n_states, "transitions": r.pomdp.n_transitions,
                    "bw_calls": len(r.rounds), "iterations": r.iterations,
                    "largest_round_states": max(x.states for x in r.rounds),
                    "learn_seconds": round(learn_s, 1),
                    "mistakes": exact.corridor_mistakes, "mistakes_over_1m": within.corridor_mistakes,
                    "max_error_m": exact.max_error_m,
                })
                print(json.dumps(rows[-1]), flush=True)
    head = f"{'variant':<9} {'model':<9} {'states':>7} {'largest':>8} {'calls':>5} {'iters':>5} {'learn s':>8} {'mistakes':>8} {'>1 m':>5} {'max err':>7}"
    print(head)
    for row in rows:
        print(f"{row['variant']:<9} {row['corridor_model']:<9} {row['states']:>7} {row['largest_round_states']:>8} "
              f"{row['bw_calls']:>5} {row['iterations']:>5} {row['learn_seconds']:>8} {row['mistakes']:>4}/{row['corridors']:<3} "
              f"{row['mistakes_over_1m']:>5} {row['max_error_m']:>7}")
    if json_path:
        atomic_write_text(json_path, json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    batchjob.run(app, "python -m stages.experiments.bigbuilding")
