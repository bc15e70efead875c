"""The vocabulary of the POMDP and its learnable parameters (paper sections 3 and 4).

Structure (states, which transitions exist) lives in `pipeline.model.pomdp`; this module holds
what Baum-Welch estimates: the distance model (one length distribution per equality group),
the sensor model p(report | virtual sensor, true class) and the actuator model
p(outcome | action), each tied across all states, plus their Dirichlet priors.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np

__all__ = [
    "Action",
    "Outcome",
    "Sensor",
    "SensorClass",
    "Report",
    "INTENDED_OUTCOME",
    "LengthBounds",
    "ModelParams",
    "Priors",
    "factory_sensor_model",
    "factory_actuator_model",
    "uniform_lengths",
    "sketch_lengths",
]


class Action(IntEnum):
    """An action report: one metre forward, or a 90 degree turn."""

    FORWARD = 0
    TURN_LEFT = 1
    TURN_RIGHT = 2

    @property
    def label(self) -> str:
        return self.name.lower()


class Outcome(IntEnum):
    """What an action did to the orientation, in clockwise quarter turns."""

    STRAIGHT = 0
    RIGHT = 1
    AROUND = 2
    LEFT = 3

    @property
    def label(self) -> str:
        return self.name.lower()


INTENDED_OUTCOME = {
    Action.FORWARD: Outcome.STRAIGHT,
    Action.TURN_LEFT: Outcome.LEFT,
    Action.TURN_RIGHT: Outcome.RIGHT,
}


class Sensor(IntEnum):
    """The three virtual sensors of the paper (section 4)."""

    FRONT = 0
    LEFT = 1
    RIGHT = 2

    @property
    def label(self) -> str:
        return self.name.lower()


class SensorClass(IntEnum):
    """What truly is on one side of a state: a wall, a corridor, or a door (a node's opening)."""

    WALL = 0
    CORRIDOR = 1
    DOOR = 2

    @property
    def label(self) -> str:
        return self.name.lower()


class Report(IntEnum):
    """What a virtual sensor reports at one step; `NOTHING` when it reports no feature."""

    NOTHING = 0
    WALL = 1
    SMALL = 2
    MEDIUM = 3
    LARGE = 4

    @property
    def label(self) -> str:
        return self.name.lower()


N_ACTIONS, N_OUTCOMES = len(Action), len(Outcome)
N_SENSORS, N_CLASSES, N_REPORTS = len(Sensor), len(SensorClass), len(Report)


@dataclass(frozen=True)
class LengthBounds:
    """The modelled lengths [lmin, lmax] of a group, in whole metres.

    When `open_ended`, the chain of length lmax has a self-transition and stands for lmax
    and every longer length (paper section 5, Figure 8).
    """

    lmin: int
    lmax: int
    open_ended: bool = True

    def __post_init__(self) -> None:
        if not 1 <= self.lmin <= self.lmax:
            msg = f"length bounds must satisfy 1 <= lmin <= lmax, got [{self.lmin}, {self.lmax}]"
            raise ValueError(msg)
        if self.open_ended and self.lmax < 2:
            msg = "an open-ended chain needs lmax >= 2 (a cell to loop in)"
            raise ValueError(msg)

    @property
    def n_chains(self) -> int:
        return self.lmax - self.lmin + 1

    @property
    def lengths(self) -> np.ndarray:
        """The chain lengths, shape (n_chains,)."""
        return np.arange(self.lmin, self.lmax + 1)


@dataclass(frozen=True)
class ModelParams:
    """Learnable parameters.

    lengths: group -> probabilities of its chains lmin..lmax, shape (n_chains,); the last
        entry is the mass of the open-ended chain (lmax and longer) when it is open-ended.
    sensor: p(report | sensor, class), shape (N_SENSORS, N_CLASSES, N_REPORTS).
    actuator: p(outcome | action), shape (N_ACTIONS, N_OUTCOMES).
    """

    lengths: Mapping[str, np.ndarray]
    sensor: np.ndarray
    actuator: np.ndarray

    def with_lengths(self, lengths: Mapping[str, np.ndarray]) -> ModelParams:
        return replace(self, lengths=dict(lengths))


@dataclass(frozen=True)
class Priors:
    """Dirichlet priors as pseudo-counts, same shapes as `ModelParams`.

    The M-step's estimate is (expected counts + pseudo-counts), normalised: the MAP estimate
    under Dirichlet(pseudo-counts + 1). All zeros is plain maximum likelihood.
    """

    lengths: Mapping[str, np.ndarray] = field(default_factory=dict)
    sensor: np.ndarray = field(default_factory=lambda: np.zeros((N_SENSORS, N_CLASSES, N_REPORTS)))
    actuator: np.ndarray = field(default_factory=lambda: np.zeros((N_ACTIONS, N_OUTCOMES)))

    def length_prior(self, group: str, n_chains: int) -> np.ndarray:
        prior = self.lengths.get(group)
        return np.zeros(n_chains) if prior is None else np.asarray(prior, dtype=float)


def factory_sensor_model() -> np.ndarray:
    """The noisy "factory" sensor model, shape (N_SENSORS, N_CLASSES, N_REPORTS).

    Conservative virtual sensors: the side sensors miss an opening about half of the time
    (paper section 6) and mostly stay silent beside walls; the front sensor sees walls ahead.
    """
    #                        nothing wall  small medium large
    side = np.array(
        [
            [0.95, 0.045, 0.003, 0.001, 0.001],  # wall
            [0.48, 0.04, 0.08, 0.15, 0.25],  # corridor
            [0.48, 0.04, 0.30, 0.13, 0.05],  # door
        ]
    )
    front = np.array(
        [
            [0.12, 0.85, 0.01, 0.01, 0.01],  # wall
            [0.96, 0.02, 0.01, 0.005, 0.005],  # corridor
            [0.25, 0.40, 0.25, 0.07, 0.03],  # door
        ]
    )
    model = np.stack([front, side, side])
    return model / model.sum(axis=-1, keepdims=True)


def factory_actuator_model() -> np.ndarray:
    """Nearly deterministic actions, shape (N_ACTIONS, N_OUTCOMES), outcomes STRAIGHT..LEFT."""
    #                  straight right around left
    model = np.array(
        [
            [0.990, 0.004, 0.002, 0.004],  # forward
            [0.025, 0.005, 0.010, 0.960],  # turn left
            [0.025, 0.960, 0.010, 0.005],  # turn right
        ]
    )
    return model / model.sum(axis=-1, keepdims=True)


def uniform_lengths(bounds: LengthBounds) -> np.ndarray:
    """Equal probability for every chain, shape (n_chains,)."""
    return np.full(bounds.n_chains, 1.0 / bounds.n_chains)


def sketch_lengths(bounds: LengthBounds, sketch_m: float, spread: float = 0.2) -> np.ndarray:
    """A subjective prior around a person's guess: a discretised normal with a standard
    deviation of `spread` times the guess (at least 1 m).

    The open-ended chain gets the tail mass of every length >= lmax. Shape (n_chains,).
    """
    sigma = max(1.0, spread * sketch_m)
    upto = max(bounds.lmax, int(np.ceil(sketch_m + 6 * sigma))) + 1
    lengths = np.arange(bounds.lmin, upto)
    dens = np.exp(-0.5 * ((lengths - sketch_m) / sigma) ** 2)
    if bounds.open_ended:
        pmf = np.concatenate([dens[: bounds.n_chains - 1], [dens[bounds.n_chains - 1 :].sum()]])
    else:
        pmf = dens[: bounds.n_chains]
    pmf = pmf + 1e-3 * pmf.max()  # a person can be wrong: no length is ruled out
    return pmf / pmf.sum()
