"""Stage `sample`: map + truth -> a reports table of traces sampled from the POMDP itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.sim.sampling import sample_traces
from pipeline.tables import write_table
from pipeline.model.topomap import load_map
from pipeline.model.traces import Trace, traces_to_table
from pipeline.model.truth import load_truth

__all__ = ["sample_reports"]


def sample_reports(
    map_path: Path, truth_path: Path, out_path: Path, seed: int, coverage: int = 1, n_traces: int = 2
) -> list[Trace]:
    """Sample `n_traces` traces that together traverse every corridor `coverage` times."""
    topomap = load_map(map_path)
    truth = load_truth(truth_path, topomap)
    rng = np.random.default_rng(seed)
    sampled = sample_traces(
        topomap, truth, rng, n_traces=n_traces, coverage=coverage, name=f"{topomap.name}-s{seed}"
    )
    traces = [s.trace for s in sampled]
    write_table(traces_to_table(traces), out_path)
    return traces
