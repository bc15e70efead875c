"""Does the model prefer the truth? The likelihood gap between true and learned lengths.

    python -m stages.experiments.lengthgap [--buildings koenig96 hallway hospital] [--sensors laser sonar]
        [--coverage 1] [--seeds 2] [--aces DIR] [--starts 4] [--bridge-steps 4] [--sketch] [--jobs 2]

For every simulated log of an example building (and, with `--aces`, a real log with its
`truth.csv`): learn the lengths (topology only unless `--sketch`), then fix the lengths
at the truth and at the learned lengths and learn only the sensor and actuator models
(`growbw learn --fix-lengths`). The gap is log-likelihood(truth) - log-likelihood(learned):
at least 0 when the model prefers the truth, whatever the search found.
"""

from __future__ import annotations

import json
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

import pyarrow.parquet as pq
import typer

from pipeline.model.topomap import load_map
from pipeline.model.truth import load_truth
from pipeline.settings import LearnSettings
from pipeline.tables import atomic_write_text
from stages import batchjob
from stages.evaluate import evaluate_run
from stages.learn import learn_inputs
from stages.simulate import simulate_log

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@dataclass(frozen=True)
class GapRow:
    log: str
    corridors: int
    mistakes_1m: int
    learned_ll: float
    truth_ll: float
    learned_fixed_ll: float

    @property
    def gap(self) -> float:
        return self.truth_ll - self.learned_fixed_ll


def measure(log: Path, map_path: Path, truth_path: Path, work: Path, settings: LearnSettings, name: str) -> GapRow:
    """Learn `log`, then score the truth and the learned lengths on the same traces."""
    learned = learn_inputs([log], map_path, work / "learned", settings)
    reports = sorted((work / "learned" / "logs").glob("*/reports.parquet"))
    lengths = {r["corridor"]: int(r["learned_length_m"]) for r in pq.read_table(work / "learned" / "corridors.parquet").to_pylist()}
    truth = load_truth(truth_path, load_map(map_path))
    fixed_truth = learn_inputs(reports, map_path, work / "truth", settings, fixed_lengths=truth)
    fixed_learned = learn_inputs(reports, map_path, work / "fixed", settings, fixed_lengths=lengths)
    ev = evaluate_run(work / "learned", truth_path, 1)
    assert learned.result and fixed_truth.result and fixed_learned.result
    return GapRow(
        name, len(ev.scores), ev.corridor_mistakes, learned.result.log_likelihood,
        fixed_truth.result.log_likelihood, fixed_learned.result.log_likelihood,
    )


def run_simulated(job: tuple[str, str, int, int, dict, str]) -> GapRow:
    building, sensor, coverage, seed, overrides, workdir = job
    base = EXAMPLES / building
    work = Path(workdir) / f"{building}-{sensor}-c{coverage}-s{seed}"
    log = work / "run.mcap"
    simulate_log(base / "map.yaml", base / "truth.csv", log, seed, coverage, sensor, "mcap")
    settings = LearnSettings(seed=seed, **overrides)
    return measure(log, base / "map.yaml", base / "truth.csv", work, settings, f"{building} {sensor} c{coverage} s{seed}")


app = batchjob.batch_app()
MULTI = {"--buildings", "--sensors", "--coverage"}


@app.command()
def main(
    buildings: Annotated[list[str], typer.Option(help="example buildings")] = ["koenig96", "hallway", "hospital"],  # noqa: B006
    sensors: Annotated[list[str], typer.Option(help="laser, sonar")] = ["laser", "sonar"],  # noqa: B006
    coverage: Annotated[list[int], typer.Option(min=1, help="traversals of every corridor")] = [1],  # noqa: B006
    seeds: Annotated[int, typer.Option(min=0, help="seeds per building, sensor and coverage")] = 2,
    aces: Annotated[Path | None, typer.Option(help="a real log's directory: bag/, map.yaml, truth.csv")] = None,
    starts: Annotated[int, typer.Option(min=1, help="GROW-BW starts (learn --starts)")] = LearnSettings.starts,
    bridge_steps: Annotated[int, typer.Option(min=0, help="off-map steps bridged (learn --bridge-steps)")] = LearnSettings.bridge_steps,
    sketch: Annotated[bool, typer.Option("--sketch", help="use the map's sketch coordinates")] = False,
    jobs: Annotated[int, typer.Option(min=1, help="runs at once (processes)")] = 2,
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the rows as JSON")] = None,
) -> None:
    """How much better the true lengths explain each log than the learned ones, both fixed."""
    overrides = {"starts": starts, "bridge_steps": bridge_steps, "use_xy": sketch}
    rows: list[GapRow] = []
    with tempfile.TemporaryDirectory(prefix="growbw-gap-") as workdir:
        if aces:
            settings = LearnSettings(max_m=40, **overrides)  # type: ignore[arg-type]
            rows.append(measure(aces / "bag", aces / "map.yaml", aces / "truth.csv",
                                Path(workdir) / "aces", settings, "aces"))
        work = [
            (b, s, c, seed, overrides, workdir)
            for b in buildings for s in sensors for c in coverage
            for seed in range(1, seeds + 1)
        ]
        with ProcessPoolExecutor(jobs) as pool:
            rows += list(pool.map(run_simulated, work))
    print(f"{'log':<26} {'wrong>1m':>8} {'learned ll':>11} {'truth fixed':>11} {'learned fixed':>13} {'gap':>7}")
    for r in rows:
        print(f"{r.log:<26} {r.mistakes_1m:>4}/{r.corridors:<3} {r.learned_ll:>11.2f} {r.truth_ll:>11.2f} "
              f"{r.learned_fixed_ll:>13.2f} {r.gap:>+7.2f}")
    if json_path:
        atomic_write_text(json_path, json.dumps([asdict(r) | {"gap": r.gap} for r in rows], indent=2) + "\n")


if __name__ == "__main__":
    batchjob.run(app, "python -m stages.experiments.lengthgap", MULTI)
