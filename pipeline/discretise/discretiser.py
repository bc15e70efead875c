"""Odometry plus range data -> the discretised trace of one log (the passes in order)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np

from pipeline.discretise import evidence as compiled_evidence
from pipeline.discretise import grid as compiled_grid
from pipeline.discretise import motion as compiled_motion
from pipeline.discretise.corners import corner_odometer
from pipeline.discretise.evidence import Evidence
from pipeline.discretise.grid import GridTrack, Observations, odometry_grid, side_echoes, sonar_wall_observations, unwrapped
from pipeline.discretise.records import DiscreteReports, Motion, Odometry, RayBatch, ScanBatch
from pipeline.discretise.reports import make_reports
from pipeline.discretise.scale import ahead_ranges, odometry_scale
from pipeline.discretise.settings import DiscretiseSettings

__all__ = ["COMPILED", "NumericPasses", "discretise"]


@dataclass(frozen=True)
class NumericPasses:
    """The numeric work of the discretiser, per ray and per odometry sample: the compiled
    kernels (`COMPILED`) or the numpy reference (`reference.REFERENCE`). What the numbers
    mean (scale, steps, reports) is decided alike for both."""

    scan_features: Callable[[RayBatch, DiscretiseSettings], tuple[Observations, Observations]]
    """A batch's grid observations and ranges straight ahead."""
    grid_track: Callable[[Odometry, Observations, DiscretiseSettings], GridTrack | None]
    segment_motion: Callable[[Odometry, GridTrack | None, DiscretiseSettings], Motion]
    wall_distances: Callable[[Odometry, Motion, Iterable[RayBatch], DiscretiseSettings], np.ndarray]
    accumulate_evidence: Callable[[Odometry, Motion, RayBatch, Evidence], None]
    make_reports: Callable[[Motion, Evidence], DiscreteReports] = make_reports
    """Each step's reports from the evidence (compiled loops; the reference's in Python)."""


def _compiled_scan_features(rays: RayBatch, settings: DiscretiseSettings) -> tuple[Observations, Observations]:
    if rays.laser:
        return compiled_grid.scan_features(rays)
    return compiled_grid.grid_observations(rays), ahead_ranges(rays, settings)


COMPILED = NumericPasses(
    scan_features=_compiled_scan_features,
    grid_track=compiled_grid.grid_track,
    segment_motion=compiled_motion.segment_motion,
    wall_distances=compiled_evidence.wall_distances,
    accumulate_evidence=compiled_evidence.accumulate_evidence,
)


def discretise(
    odometry: Odometry,
    ray_batches: Sequence[RayBatch | ScanBatch] | Callable[[], Iterable[RayBatch | ScanBatch]],
    settings: DiscretiseSettings | None = None,
    passes: NumericPasses = COMPILED,
) -> DiscreteReports:
    """Odometry plus range data -> reports. `ray_batches` is read three times: grid
    orientation and range ahead (and a sonar ring's echoes beside the way, for the walls'
    orientation once the scale is known), wall distances, open/closed evidence; pass a sequence, or
    a callable that returns a fresh iterator each time to stream from disk (a one-shot
    iterator would be used up by the first pass and is refused)."""
    settings = settings or DiscretiseSettings()
    if isinstance(ray_batches, Iterator):
        msg = "ray_batches: an iterator can be read only once; pass a sequence or a callable"
        raise TypeError(msg)

    def batches() -> Iterator[RayBatch | ScanBatch]:
        return iter(ray_batches()) if callable(ray_batches) else iter(ray_batches)

    obs, ahead, echoes = [], [], []
    laser = False
    for b in batches():
        laser = laser or b.laser
        if not b.laser:
            echoes.append(side_echoes(b, settings))
        o, a = passes.scan_features(b, settings)
        obs.append(o)
        ahead.append(a)
    scale = 1.0
    if settings.scale.calibrate_odometry and ahead:
        joined = tuple(np.concatenate([a[i] for a in ahead]) for i in range(3))
        scale = odometry_scale(odometry, joined, settings)
        if scale != 1.0:
            odometry = odometry.scaled(scale)
    grid = None
    if obs:
        t = np.concatenate([o[0] for o in obs])
        observations = (t, np.concatenate([o[1] for o in obs]), np.concatenate([o[2] for o in obs]))
        grid = passes.grid_track(odometry, observations, settings) if len(t) else None
    if grid is None and not laser:
        # unwrapped: a worn robot's grid turns through a wrap every few tens of metres (the
        # laser's track has the same wraps; unwrapping it too measured mixed on the harder
        # simulated buildings and on ACES, so it is left as it was)
        observations = sonar_wall_observations(odometry, echoes, settings)
        grid = unwrapped(passes.grid_track(odometry, observations, settings)) if len(observations[0]) else None
    if grid is None:
        grid = odometry_grid(odometry, settings)
    motion = passes.segment_motion(odometry, grid, settings)
    odometer_m, segment_odometer_m = corner_odometer(odometry, motion)
    motion = replace(motion, step_odometer_m=odometer_m, segment_odometer_m=segment_odometer_m)
    evidence = Evidence.for_motion(motion, settings)
    if motion.n_segments:
        evidence.wall_m = passes.wall_distances(odometry, motion, batches(), settings)
        for rays in batches():
            passes.accumulate_evidence(odometry, motion, rays, evidence)
    return replace(passes.make_reports(motion, evidence), odometry_scale=scale)
