"""Fix a map's lengths and learn the rest: how well do given lengths explain a log?

A learned model's log-likelihood says little alone; against the same log explained with
other lengths it says which the model prefers. `fix_lengths` pins every corridor of a map
at given whole-metre lengths (hard bounds min_m = max_m, no sketch), so that learning on
the fixed map fits only the sensor and actuator models; `score_lengths` does that and
returns the fit, whose `log_likelihood` is comparable across lengths on the same traces.
The lengths come from a file in the truth format (`corridor,length_m`), e.g. the truth
itself or another run's learned lengths, for experiments.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

from pipeline.errors import ModelError
from pipeline.learn.grow_bw import LearnResult, learn
from pipeline.model.topomap import TopoMap
from pipeline.model.traces import Trace
from pipeline.settings import LearnSettings

__all__ = ["fix_lengths", "score_lengths"]


def fix_lengths(topomap: TopoMap, lengths_m: Mapping[str, int]) -> TopoMap:
    """The map with every group fixed at the length of its corridors in `lengths_m`
    (corridor -> metres; every corridor named, equal within a group)."""
    groups = []
    for group in topomap.groups:
        missing = [c for c in group.corridors if c not in lengths_m]
        if missing:
            raise ModelError(f"no fixed length for corridor {missing[0]!r} of map {topomap.source}")
        values = {int(lengths_m[c]) for c in group.corridors}
        if len(values) > 1:
            raise ModelError(f"equal_length group {group.name} given unequal lengths {sorted(values)}")
        length = values.pop()
        if length < 1:
            raise ModelError(f"corridor {group.corridors[0]}: a fixed length must be at least 1 m, got {length}")
        groups.append(dataclasses.replace(group, min_m=length, max_m=length, sketch_m=None, xy_m=None))
    return dataclasses.replace(topomap, groups=tuple(groups))


def score_lengths(
    topomap: TopoMap,
    traces: Sequence[Trace],
    lengths_m: Mapping[str, int],
    settings: LearnSettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> LearnResult:
    """Learn sensor and actuator models with the lengths fixed; the fit's log-likelihood
    is that of the lengths (with their best sensor and actuator models)."""
    settings = settings or LearnSettings()
    return learn(fix_lengths(topomap, lengths_m), traces, settings, progress=progress)
