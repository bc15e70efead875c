"""Fleet health: how far each robot's models moved tonight, and how far they are from the
other robots'; a robot far from all the others (a failing sonar) is flagged.

Tonight's models come from tonight's counts alone under a light factory prior
(`night_estimates`), so that a robot's history does not hide what its sensors did tonight.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.fleet.state import FleetState
from pipeline.learn.baum_welch import SufficientStats
from pipeline.model.params import factory_actuator_model, factory_sensor_model

__all__ = ["HealthSettings", "health_rows", "model_distance", "night_estimates"]


@dataclass(frozen=True)
class HealthSettings:
    """When a robot is flagged, and how tonight's models are estimated.

    A robot is flagged when its sensor model is farther than `min_distance` from every
    other robot's and more than `typical_factor` times as far as the typical robot (the
    median of the others), and the fleet has more than `min_robots` robots that night.
    `prior_strength`: pseudo-counts per row of tonight's estimates, centred on the factory
    models.
    """

    min_distance: float = 0.15
    typical_factor: float = 2.5
    min_robots: int = 2
    prior_strength: float = 2.0


def night_estimates(
    counts: Mapping[str, SufficientStats], strength: float = HealthSettings.prior_strength
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each robot's sensor and actuator models from tonight's counts alone (a light
    factory prior): what its sensors did tonight, for health checks."""
    out = {}
    for robot, stats in counts.items():
        sensor = stats.sensor + strength * factory_sensor_model()
        actuator = stats.actuator + strength * factory_actuator_model()
        out[robot] = (sensor / sensor.sum(axis=-1, keepdims=True), actuator / actuator.sum(axis=-1, keepdims=True))
    return out


def model_distance(a: np.ndarray, b: np.ndarray, weight: np.ndarray) -> float:
    """How far two models are: per virtual sensor (or action), the total variation distance
    of their rows, weighted by how often the row was observed; the largest of these, so
    that one failing sensor is not averaged away by the others. Shapes (k, rows, reports)
    (a sensor model) or (k, outcomes) (an actuator model)."""
    tv = 0.5 * np.abs(a - b).sum(axis=-1)
    if tv.ndim == 1:
        return float((tv * weight).sum() / max(weight.sum(), 1e-12))
    per = (tv * weight).sum(axis=-1) / np.maximum(weight.sum(axis=-1), 1e-12)
    return float(per.max())


def health_rows(
    site: str,
    version: int,
    night: str,
    counts: Mapping[str, SufficientStats],
    before: FleetState | None,
    settings: HealthSettings = HealthSettings(),
) -> list[dict[str, Any]]:
    """The `fleet_health` rows of a night: per robot, its steps counted and left out
    (unexplained), how far its models moved since the last version, how far they are from
    the fleet's, and whether it is flagged.

    A robot's distance from the fleet is its distance to the nearest other robot (one
    failing robot then stands out, and does not drag the healthy ones with it, as a fleet
    mean would)."""
    tonight = night_estimates(counts, settings.prior_strength)
    rows: list[dict[str, Any]] = []
    for robot, (sensor, actuator) in tonight.items():
        own = counts[robot]
        ws, wa = own.sensor.sum(axis=-1), own.actuator.sum(axis=-1)
        others = [v for r, v in tonight.items() if r != robot]
        old = before.params if before is not None and robot in before.params.sensor else None
        rows.append({
            "site": site, "version": version, "night": night, "robot": robot, "steps": int(own.steps),
            "unexplained_steps": int(own.dropped),
            "sensor_moved": model_distance(sensor, old.sensor[robot], ws) if old else 0.0,
            "actuator_moved": model_distance(actuator, old.actuator[robot], wa) if old else 0.0,
            "sensor_from_fleet": min((model_distance(sensor, o[0], ws) for o in others), default=0.0),
            "actuator_from_fleet": min((model_distance(actuator, o[1], wa) for o in others), default=0.0),
        })
    spread: list[float] = [r["sensor_from_fleet"] for r in rows]
    for k, r in enumerate(rows):
        rest = spread[:k] + spread[k + 1 :]
        typical = float(np.median(rest)) if rest else 0.0
        r["flagged"] = bool(
            len(rows) > settings.min_robots
            and r["sensor_from_fleet"] > max(settings.min_distance, settings.typical_factor * typical)
        )
    return rows
