"""The sensor interpretation module (paper section 4): odometry and range data -> reports.

Actions. Odometry is integrated along a reference heading, the corridor axis the robot
drives along: a forward report for every metre of progress along it, a turn report when
the heading has left it by more than 60 degrees (the new reference is then 90 degrees
away, so a wide turn or a wobble gives exactly one report, and a turn-around two). At a
turn the progress is rounded to the nearest metre. The reference follows the building's
grid, corridors being straight and perpendicular: with a laser, the orientation of the
walls in each scan (modulo 90 degrees) corrects the odometry's heading drift; with a sonar
ring, the line that a side sonar's echoes draw along a wall over a metre of driving does;
with neither, the headings of straight driving over the last and next 30 m. Before all this, the
odometry's scale error is measured against the range to walls straight ahead
(`odometry_scale`) and corrected.

Features. Every range reading is a ray in the frame of the current straight stretch
("segment": between two turns): position `s` along the axis, offset to the left or right.
Rays to the side say, at positions along the axis, whether the space just beyond the
corridor's wall is closed (a wall) or open. Runs of open positions are openings; their
extent along the axis sizes them (small: a door; medium: a corridor; large: an open
area). Conservative: an opening needs evidence over some distance (a minimum extent) and
is reported once, at the step nearest its middle. A side whose wall is seen all along a
step reports `wall`; without any reading near a step a sensor reports nothing at all
(NO_READING), so sparse or late scans are no evidence rather than false evidence. The
front sensor looks across the robot's way at a node's half width ahead: `wall` when it is
closed in front, an opening sized by its width when a gap in a wall is in front (a door
at the end of a corridor), nothing when the way is open.

Stretches a corridor map cannot explain (rooms, open areas, driving off the axes) are
flagged not `usable`; learning leaves them out.

Modules, in the order of the passes (`discretiser.discretise` runs them): `settings` (the
thresholds, by concern), `records` (odometry, rays and scans, motion, reports), `scale`
(the odometry's scale by the range ahead), `grid` (the building grid's orientation),
`motion` (steps and segments), `evidence` (open and closed counts beside the way, wall
distances, the front grid), `front` and `openings` (what the front grid and runs of open
bins mean), `reports` (each step's reports and usability). The numeric work per beam and
per sample is compiled (`kernels`, `time_kernels`); `reference` keeps the numpy
implementation it replaced, the oracle the kernels are tested against.
"""

from pipeline.discretise.discretiser import COMPILED, NumericPasses, discretise
from pipeline.discretise.evidence import Evidence, accumulate_evidence, wall_distances
from pipeline.discretise.grid import grid_observations
from pipeline.discretise.motion import segment_motion
from pipeline.discretise.records import (
    DiscreteReports,
    Motion,
    Odometry,
    RayBatch,
    sonar_rounds,
)
from pipeline.discretise.reports import make_reports
from pipeline.discretise.scale import ahead_ranges, odometry_scale
from pipeline.discretise.settings import DiscretiseSettings

__all__ = [
    "DiscretiseSettings",
    "Odometry",
    "RayBatch",
    "Motion",
    "Evidence",
    "DiscreteReports",
    "discretise",
    "NumericPasses",
    "COMPILED",
    "grid_observations",
    "sonar_rounds",
    "ahead_ranges",
    "odometry_scale",
    "segment_motion",
    "accumulate_evidence",
    "wall_distances",
    "make_reports",
]
