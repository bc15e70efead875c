"""`make localization`: how much the learned model helps a robot know where it is.

    python -m stages.experiments.localization [--buildings koenig96 hallway hospital] [--json OUT]

Per example building: learn from a simulated log (coverage 2), then localise a held-out
log (another seed, coverage 1) with four models of the same building:
- initial: before learning: factory sensor and actuator models, every length from 2 m to
  the learned model's longest equally likely;
- learned: what GROW-BW learned;
- pruned 1 % and 5 %: the learned model without the chains of its shortest and longest
  lengths that together have that little probability (section 6);
- true lengths: the learned model with every length distribution replaced by the truth
  (99 % on the true length, the rest spread over the other chains, which a discretiser's
  one-metre slips need), sensor and actuator models as learned.
Reports mean belief entropy (online, filtered), log-likelihood per step, and the share of
steps whose most probable place (node or corridor) is the true one, for the online belief
and for the decoded (Viterbi) route, against the simulator's true route.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated

import numpy as np
import pyarrow.parquet as pq
import typer

from pipeline.results.export import load_model_json
from pipeline.learn.grow_bw import LearnSettings
from pipeline.learn.ranges import initial_params
from pipeline.learn.localize import decoded, filtered, prune_model
from pipeline.model.params import LengthBounds, ModelParams, factory_actuator_model, factory_sensor_model
from pipeline.model.pomdp import Pomdp, compile_pomdp
from pipeline.model.traces import Trace
from pipeline.learn.posteriors import PlaceIndex
from pipeline.tables import atomic_write_text
from pipeline.model.truth import load_truth
from stages import batchjob
from stages.learn import learn_inputs
from stages.localize import log_traces
from stages.simulate import route_path_for, simulate_log

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def true_places(route_path: Path, t_ns: np.ndarray) -> np.ndarray:
    """The simulator's true place (node or corridor name) at each step's time."""
    route = pq.read_table(route_path, columns=["t_ns", "place"])
    times = route["t_ns"].to_numpy()
    places = np.array(route["place"].to_pylist(), dtype=object)
    i = np.clip(np.searchsorted(times, t_ns), 0, len(times) - 1)
    return places[i]


def score(pomdp: Pomdp, params: ModelParams, trace: Trace, truth_places: np.ndarray) -> dict[str, float]:
    """Belief entropy, log-likelihood and how often the online belief and the route are right."""
    index = PlaceIndex(pomdp)
    names = np.array([*index.names, None], dtype=object)
    f = filtered(pomdp, params, trace)
    route = decoded(pomdp, params, trace)
    online = names[np.where(f["place"] >= 0, f["place"], -1)]
    path = names[np.where(route >= 0, index.place[np.maximum(route, 0)], -1)]
    return {
        "states": pomdp.n_states,
        "mean_entropy_bits": float(np.nanmean(f["entropy_bits"])),
        "log_likelihood_per_step": float(np.nanmean(f["log_likelihood"])),
        "online_accuracy": float(np.mean(online == truth_places)),
        "route_accuracy": float(np.mean(path == truth_places)),
    }


def true_lengths_model(pomdp: Pomdp, params: ModelParams, truth: Mapping[str, int]) -> tuple[Pomdp, ModelParams]:
    """The learned model's structure (widened to cover the truth) with true lengths."""
    bounds, lengths = {}, {}
    for g in pomdp.topomap.groups:
        b, length = pomdp.bounds[g.name], truth[g.corridors[0]]
        wide = LengthBounds(min(b.lmin, length), max(b.lmax, length + (1 if b.open_ended else 0)), b.open_ended)
        p = np.full(wide.n_chains, 0.01 / max(wide.n_chains - 1, 1))
        p[length - wide.lmin] = 0.99 if wide.n_chains > 1 else 1.0
        bounds[g.name], lengths[g.name] = wide, p / p.sum()
    exact = compile_pomdp(pomdp.topomap, bounds, q=pomdp.q, corridor_model=pomdp.corridor_model)
    return exact, ModelParams(lengths, params.sensor, params.actuator)


def evaluate_building(building: str, work: Path, seed: int = 1) -> list[dict]:
    base = EXAMPLES / building
    train, held = work / building / "train.mcap", work / building / "held.mcap"
    simulate_log(base / "map.yaml", base / "truth.csv", train, seed, 2, "laser", "mcap")
    simulate_log(base / "map.yaml", base / "truth.csv", held, seed + 100, 1, "laser", "mcap")
    learn_inputs([train], base / "map.yaml", work / building / "run", LearnSettings(seed=seed))
    model = load_model_json(work / building / "run" / "model.json")
    (trace,) = log_traces(held, work / building / "held")
    truth_places = true_places(route_path_for(held), trace.t_ns)
    learned = (model.pomdp, model.params)
    topomap = model.pomdp.topomap
    wide = {g: LengthBounds(2, max(b.lmax, 3), b.open_ended) for g, b in model.pomdp.bounds.items()}
    start = initial_params(topomap, wide, LearnSettings(use_xy=False))
    initial = (compile_pomdp(topomap, wide, q=model.pomdp.q), ModelParams(start.lengths, factory_sensor_model(), factory_actuator_model()))
    truth = load_truth(base / "truth.csv", topomap)
    exact = true_lengths_model(model.pomdp, model.params, truth)
    rows = []
    models = [
        ("initial", initial), ("learned", learned),
        ("pruned 1%", prune_model(*learned, mass=0.01)), ("pruned 5%", prune_model(*learned, mass=0.05)),
        ("true lengths", exact),
    ]
    for name, (pomdp, params) in models:
        rows.append({"building": building, "model": name, "steps": len(trace), **score(pomdp, params, trace, truth_places)})
    return rows


def format_rows(rows: list[dict]) -> str:
    head = f"{'building':<9} {'model':<12} {'states':>7} {'entropy':>8} {'ll/step':>8} {'online':>7} {'route':>7}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['building']:<9} {r['model']:<12} {r['states']:>7} {r['mean_entropy_bits']:>8.2f} "
            f"{r['log_likelihood_per_step']:>8.3f} {100 * r['online_accuracy']:>6.1f}% {100 * r['route_accuracy']:>6.1f}%"
        )
    return "\n".join(lines)


app = batchjob.batch_app()


@app.command()
def main(
    buildings: Annotated[list[str], typer.Option(help="example buildings (several: koenig96 hallway)")] = ["koenig96", "hallway", "hospital"],  # noqa: B006
    seed: Annotated[int, typer.Option(min=0, help="seed of the training log; the held-out log's is seed + 100")] = 1,
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the rows as JSON")] = None,
) -> None:
    """How much the learned model helps a robot know where it is, on held-out logs."""
    with tempfile.TemporaryDirectory(prefix="growbw-localization-") as tmp:
        rows = [r for b in buildings for r in evaluate_building(b, Path(tmp), seed)]
    print("entropy: mean bits of the online belief; ll/step: log-likelihood per step; online, route:")
    print("share of steps whose most probable place is the true one (filtered belief, Viterbi route)")
    print(format_rows(rows))
    if json_path:
        atomic_write_text(json_path, json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    batchjob.run(app, "python -m stages.experiments.localization", {"--buildings"})
