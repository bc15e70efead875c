"""What the fleet learns and keeps from night to night: the site's length distributions
and every robot's sensor and actuator models (`FleetParams`), their Dirichlet pseudo-counts
(`FleetPriors`), and the state a night leaves for the next (`FleetState`, a small JSON)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.model.params import LengthBounds, ModelParams, Priors
from pipeline.tables import atomic_write_text

__all__ = ["FleetParams", "FleetPriors", "FleetState", "as_saved", "read_state", "write_state"]


@dataclass(frozen=True)
class FleetParams:
    """The site's length distributions, and every robot's sensor and actuator models."""

    lengths: Mapping[str, np.ndarray]
    sensor: Mapping[str, np.ndarray]
    actuator: Mapping[str, np.ndarray]

    def for_robot(self, robot: str) -> ModelParams:
        return ModelParams(self.lengths, self.sensor[robot], self.actuator[robot])

    def site_model(self, robots: Sequence[str]) -> ModelParams:
        """The model for navigation code that knows no robot: the shared lengths, and the
        robots' sensor and actuator models averaged (each row still sums to one)."""
        return ModelParams(
            self.lengths,
            np.mean([self.sensor[r] for r in robots], axis=0),
            np.mean([self.actuator[r] for r in robots], axis=0),
        )


@dataclass(frozen=True)
class FleetPriors:
    """Dirichlet pseudo-counts: the site's per length group, each robot's per model row."""

    lengths: Mapping[str, np.ndarray]
    sensor: Mapping[str, np.ndarray]
    actuator: Mapping[str, np.ndarray]

    def for_robot(self, robot: str) -> Priors:
        return Priors(self.lengths, self.sensor[robot], self.actuator[robot])


@dataclass(frozen=True)
class FleetState:
    """What a night leaves for the next: bounds, the model, and its posterior counts."""

    bounds: Mapping[str, LengthBounds]
    params: FleetParams
    posterior: FleetPriors
    q: float


def _arrays(d: Mapping[str, np.ndarray]) -> dict[str, Any]:
    return {k: np.asarray(v, dtype=float).tolist() for k, v in d.items()}


def _state_doc(state: FleetState) -> dict[str, Any]:
    return {
        "q": state.q,
        "bounds": {g: [b.lmin, b.lmax, b.open_ended] for g, b in state.bounds.items()},
        "params": {k: _arrays(getattr(state.params, k)) for k in ("lengths", "sensor", "actuator")},
        "posterior": {k: _arrays(getattr(state.posterior, k)) for k in ("lengths", "sensor", "actuator")},
    }


def write_state(path: Path, state: FleetState) -> Path:
    """The state as JSON (small: a site's bounds, distributions and counts)."""
    atomic_write_text(path, json.dumps(_state_doc(state)) + "\n")
    return path


def read_state(path: Path) -> FleetState:
    return _state_of_doc(json.loads(Path(path).read_text()))


def as_saved(state: FleetState) -> FleetState:
    """The state as `read_state` would read it back once written: the next night learns
    from the same numbers whether the last version was read from disk or is still in hand."""
    return _state_of_doc(json.loads(json.dumps(_state_doc(state))))


def _state_of_doc(doc: Mapping[str, Any]) -> FleetState:
    def arrays(d: Mapping[str, Any]) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=float) for k, v in d.items()}

    return FleetState(
        bounds={g: LengthBounds(int(a), int(b), bool(o)) for g, (a, b, o) in doc["bounds"].items()},
        params=FleetParams(**{k: arrays(doc["params"][k]) for k in ("lengths", "sensor", "actuator")}),
        posterior=FleetPriors(**{k: arrays(doc["posterior"][k]) for k in ("lengths", "sensor", "actuator")}),
        q=float(doc["q"]),
    )
