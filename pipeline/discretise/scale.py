"""The odometry's scale error, measured by the range straight ahead."""

from __future__ import annotations

import math

import numpy as np

from pipeline.discretise.grid import scan_features
from pipeline.discretise.records import Odometry, RayBatch, first_later
from pipeline.discretise.settings import DiscretiseSettings

__all__ = ['ahead_ranges', 'odometry_scale']


def ahead_ranges(rays: RayBatch, settings: DiscretiseSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Readings of the range straight ahead: time, sensor key and range, shapes (n,).

    A laser gives one per scan, the median of its hits within 5 degrees of the robot's
    front (key 0). A sonar facing within `ahead_rad` of the front (a Pioneer ring's pair at
    +-10 degrees) gives each of its readings, keyed by its mounting angle: a wall square
    ahead is inside its cone and echoes from the nearest point, along its normal. What
    else echoes (a door's edge beside the way, a side wall) ranges in a way that does not
    shrink one for one as the robot advances; `odometry_scale` leaves most of it out.
    """
    if rays.laser:
        return scan_features(rays)[1]
    direction = np.angle(np.exp(1j * rays.angle_rad))
    ahead = np.isfinite(rays.range_m) & (np.abs(direction) <= settings.scale.ahead_rad)
    key = np.round(np.degrees(direction[ahead]) * 10).astype(np.int64)
    return rays.t_ns[ahead], key, rays.range_m[ahead] + rays.origin_x_m[ahead]


def odometry_scale(
    odometry: Odometry, ahead: tuple[np.ndarray, np.ndarray, np.ndarray], settings: DiscretiseSettings
) -> float:
    """How far the robot really goes per odometry metre, from the range sensors.

    Wheel odometry has a scale error (worn or mis-sized wheels); a laser does not.
    Driving straight at a wall, the range ahead shrinks by the true distance travelled:
    the median of (range decrease) / (odometry distance) over pairs of readings of one
    sensor `scale_baseline_m` apart, without turning in between, is the scale. 1 when
    there are too few such pairs or they disagree.
    """
    t, key, rng = ahead
    if len(t) < 2 or len(odometry) < 2:
        return 1.0
    order = np.lexsort((t, key))
    t, key, rng = t[order], key[order], rng[order]
    travelled = odometry.travelled_m()
    here = np.interp(t, odometry.t_ns, travelled)
    yaw = np.interp(t, odometry.t_ns, odometry.yaw_rad)
    # pair each reading with the first of the same sensor a baseline further on
    baseline = settings.scale.scale_baseline_m
    later = first_later(key, here, baseline)
    i = np.arange(len(t))
    progress = here[later] - here[i]
    drop = rng[i] - rng[later]
    use = (
        (key[later] == key)
        & (np.abs(yaw[later] - yaw) < math.radians(2.0))
        & (progress >= baseline)
        & (progress < baseline + 1.0)
        & (rng[later] > 0.5)
        & (np.abs(drop - progress) < 0.2 * progress)
    )
    if use.sum() < settings.scale.scale_min_pairs:
        return 1.0
    ratio = drop[use] / progress[use]
    scale = float(np.median(ratio))
    spread = float(np.median(np.abs(ratio - scale)))
    if spread > 0.05 or not 0.8 < scale < 1.2:
        return 1.0
    return scale
