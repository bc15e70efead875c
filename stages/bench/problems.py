"""The problems benchmarks measure on: the paper's koenig96 building, its kernel arrays,
and traces of any length tiled from one sampled trace."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from pipeline.learn.grow_bw import LearnSettings
from pipeline.learn.ranges import initial_params
from pipeline.learn.inference import ModelArrays, model_arrays
from pipeline.model.params import LengthBounds
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.topomap import TopoMap, load_map
from pipeline.model.traces import Trace
from pipeline.model.truth import load_truth
from pipeline.sim.sampling import sample_traces
from stages.bench.harness import EXAMPLES

__all__ = ["koenig96", "koenig96_arrays", "tiled_trace", "uniform"]


def koenig96() -> tuple[TopoMap, dict[str, int], Path]:
    """The paper's example building: its map, true lengths and map file."""
    path = EXAMPLES / "koenig96" / "map.yaml"
    topomap = load_map(path)
    return topomap, load_truth(EXAMPLES / "koenig96" / "truth.csv", topomap), path


def koenig96_arrays(topomap: TopoMap, lmax: int) -> ModelArrays:
    """Kernel arrays of koenig96 compiled with lengths [2, lmax] in every group, under the
    learner's starting parameters."""
    settings = LearnSettings()
    bounds = {g.name: LengthBounds(2, lmax) for g in topomap.groups}
    pomdp = compile_pomdp(topomap, bounds, q=settings.grow.q)
    return model_arrays(pomdp, initial_params(topomap, bounds, settings))


def tiled_trace(
    topomap: TopoMap, truth: Mapping[str, int], steps: int, seed: int, coverage: int, name: str
) -> Trace:
    """A trace of exactly `steps` steps: one trace sampled from the true model (every
    corridor `coverage` times), repeated. At each seam the robot jumps, as if carried; the
    noisy sensor model explains that, and the belief relocalises a few steps later."""
    base = sample_traces(topomap, truth, np.random.default_rng(seed), n_traces=1, coverage=coverage)[0].trace
    reps = -(-steps // len(base))
    return Trace(name, np.tile(base.actions, reps)[:steps], np.tile(base.reports, (reps, 1))[:steps])


def uniform(n: int) -> np.ndarray:
    """The uniform belief over `n` states, shape (n,)."""
    return np.full(n, 1.0 / n)
