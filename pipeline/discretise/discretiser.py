"""Odometry plus range data -> the discretised trace of one log (the passes in order)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import replace

import numpy as np

from pipeline.discretise.evidence import Evidence, accumulate_evidence, wall_distances
from pipeline.discretise.grid import grid_observations, grid_track, odometry_grid
from pipeline.discretise.motion import segment_motion
from pipeline.discretise.records import DiscreteReports, Odometry, RayBatch
from pipeline.discretise.reports import make_reports
from pipeline.discretise.scale import ahead_ranges, odometry_scale
from pipeline.discretise.settings import DiscretiseSettings

__all__ = ['discretise']


def discretise(
    odometry: Odometry,
    ray_batches: Sequence[RayBatch] | Callable[[], Iterable[RayBatch]],
    settings: DiscretiseSettings | None = None,
) -> DiscreteReports:
    """Odometry plus range data -> reports. `ray_batches` is read three times: grid
    orientation, wall distances, open/closed evidence; pass a sequence, or a callable that
    returns a fresh iterator each time to stream from disk (a one-shot iterator would be
    used up by the first pass and is refused)."""
    settings = settings or DiscretiseSettings()
    if isinstance(ray_batches, Iterator):
        msg = "ray_batches: an iterator can be read only once; pass a sequence or a callable"
        raise TypeError(msg)

    def batches() -> Iterator[RayBatch]:
        return iter(ray_batches()) if callable(ray_batches) else iter(ray_batches)

    obs, ahead = [], []
    for b in batches():
        obs.append(grid_observations(b))
        ahead.append(ahead_ranges(b, settings))
    scale = 1.0
    if settings.scale.calibrate_odometry and ahead:
        joined = tuple(np.concatenate([a[i] for a in ahead]) for i in range(3))
        scale = odometry_scale(odometry, joined, settings)  # type: ignore[arg-type]
        if scale != 1.0:
            odometry = odometry.scaled(scale)
    grid = None
    if obs:
        t = np.concatenate([o[0] for o in obs])
        grid = grid_track(
            odometry, (t, np.concatenate([o[1] for o in obs]), np.concatenate([o[2] for o in obs])), settings
        ) if len(t) else None
    if grid is None:
        grid = odometry_grid(odometry, settings)
    motion = segment_motion(odometry, grid, settings)
    evidence = Evidence.for_motion(motion, settings)
    if motion.n_segments:
        evidence.wall_m = wall_distances(odometry, motion, batches(), settings)
        for rays in batches():
            accumulate_evidence(odometry, motion, rays, evidence)
    return replace(make_reports(motion, evidence), odometry_scale=scale)
