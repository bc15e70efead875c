"""The discretiser's thresholds, grouped by the concern each one tunes (metres, radians)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "MotionSettings",
    "ScaleSettings",
    "SideSettings",
    "FrontSettings",
    "SizeSettings",
    "UsableSettings",
    "DiscretiseSettings",
]


@dataclass(frozen=True)
class MotionSettings:
    """Odometry -> forward and turn steps along a reference heading that follows the grid."""

    step_m: float = 1.0
    turn_rad: float = math.radians(60.0)
    axis_tolerance_rad: float = math.radians(25.0)
    """Scans taken further off the corridor axis (mid-turn) are not used."""
    drift_gain_per_m: float = 0.05
    """Without a grid estimate: how fast the reference follows the heading, per metre."""
    grid_min_resultant: float = 0.35
    grid_gain: float = 0.5
    grid_window_m: float = 30.0
    """Travel over which the odometry's headings estimate the grid (without a laser)."""
    grid_straight_rad_per_m: float = 0.15
    sonar_wall_m: float = 3.0
    """Sonar echoes nearer than this beside the way line up along the wall they come from."""
    sonar_pair_m: tuple[float, float] = (0.25, 1.5)
    """Two echoes of one side sonar give the wall's direction when the robot drove this far
    between them (longer: the wall may have turned)."""
    sonar_pair_weight: float = 0.5
    """How much one pair of echoes moves the grid's low-pass (a laser scan's is its resultant)."""


@dataclass(frozen=True)
class ScaleSettings:
    """Calibrating the odometry's scale by the range straight ahead (`odometry_scale`)."""

    calibrate_odometry: bool = True
    """Correct the odometry's scale by the range sensors."""
    scale_min_pairs: int = 20
    scale_baseline_m: float = 2.0
    """Readings paired for the scale are this far apart (a longer baseline, less noise)."""
    ahead_rad: float = math.radians(15.0)
    """A sonar facing within this of the robot's front ranges the wall ahead."""


@dataclass(frozen=True)
class SideSettings:
    """Rays to the side: open and closed evidence beyond the corridor's walls, per bin."""

    side_min_rad: float = math.radians(20.0)
    open_margin_m: float = 0.4
    """A side is open where rays pass this far beyond the corridor's wall."""
    default_wall_m: float = 1.0
    reach_m: float = 4.0
    bin_m: float = 0.1
    wall_fraction: float = 0.8
    attach_m: float = 0.75
    """An opening is reported at a forward step at most this far from its middle."""
    sonar_open_rad: float = math.radians(30.0)
    """A sonar's silence is a sign of an opening beside the way only when it faces the
    side within this of square on (further round, a wall reflects its ping away)."""


@dataclass(frozen=True)
class FrontSettings:
    """The front sensor: what is across the robot's way at a node's half width ahead."""

    front_halfwidth_m: float = 0.35
    front_wall_m: float = 1.6
    front_match_m: float = 0.7
    edge_margin_m: float = 0.15
    sonar_edge_margin_m: float = 0.3
    """The edges of a door ahead are this much inside the corridor's walls (a sonar places
    an echo anywhere in its cone: its side walls seem nearer than they are)."""


@dataclass(frozen=True)
class SizeSettings:
    """Openings sized by their extent: small (a door), medium (a corridor), large."""

    min_opening_m: float = 0.3
    small_max_m: float = 1.4
    medium_max_m: float = 3.2


@dataclass(frozen=True)
class UsableSettings:
    """Stretches a corridor map cannot explain (open areas, off the axes) are left out."""

    open_area_m: float = 3.0
    """Steps with nothing closed within this distance on either side are in an open area."""
    open_area_steps: int = 3
    off_axis_steps: int = 2


@dataclass(frozen=True)
class DiscretiseSettings:
    """Every threshold of the sensor interpretation, one group per concern."""

    motion: MotionSettings = field(default_factory=MotionSettings)
    scale: ScaleSettings = field(default_factory=ScaleSettings)
    side: SideSettings = field(default_factory=SideSettings)
    front: FrontSettings = field(default_factory=FrontSettings)
    size: SizeSettings = field(default_factory=SizeSettings)
    usable: UsableSettings = field(default_factory=UsableSettings)
