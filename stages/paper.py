"""`make paper`: the paper's Table 1 on the koenig96 example, one row per seed.

    python -m stages.paper [--seeds 8] [--map M --truth T] [--json OUT] [--q Q] [--coverage N]
        [--corridor-model parallel|linear]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from stages.experiments import format_table, paper_experiment
from pipeline.learn.grow_bw import GrowSettings, LearnSettings
from pipeline.tables import atomic_write_text
from pipeline.model.topomap import load_map
from pipeline.model.truth import load_truth

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "koenig96"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8, help="number of seeds (1..N)")
    parser.add_argument("--map", type=Path, default=EXAMPLE / "map.yaml")
    parser.add_argument("--truth", type=Path, default=EXAMPLE / "truth.csv")
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    parser.add_argument("--q", type=float, default=GrowSettings().q, help="Q (the paper: 0.05)")
    parser.add_argument("--coverage", type=int, default=1)
    parser.add_argument("--corridor-model", choices=("parallel", "linear"), default="parallel",
                        help="both learners' corridor model (linear: fewer states, less exact)")
    args = parser.parse_args(argv)
    topomap = load_map(args.map)
    truth = load_truth(args.truth, topomap)
    settings = replace(LearnSettings(corridor_model=args.corridor_model), grow=replace(GrowSettings(), q=args.q))
    paper_experiment(topomap, truth, [0], settings)  # compile the kernels before timing
    rows = paper_experiment(topomap, truth, range(1, args.seeds + 1), settings, args.coverage)
    print(f"{topomap.name}: {len(topomap.corridors)} corridors in {len(topomap.groups)} groups, "
          f"two traces per seed covering every corridor {args.coverage}x; GROW-BW X=0 Y=0 Z=1 "
          f"P=0.05 Q={args.q}; {args.corridor_model} corridors")
    print(format_table(rows, len(topomap.corridors), len(topomap.groups)))
    if args.json:
        atomic_write_text(args.json, json.dumps([r.as_dict() for r in rows], indent=2) + "\n")


if __name__ == "__main__":
    main()
