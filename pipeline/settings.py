"""What a learning run depends on besides its map and traces, and where results go by
default. Plain data, cheap to import (the command line builds these before any numerics).

The options a user picks from (algorithm, E-step mode, corridor model) are `StrEnum`s, so
`settings.algorithm == "grow-bw"` still holds; the settings objects check every value once,
when they are made, and a bad one is a `SettingsError` naming the command-line option.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from pipeline.errors import GrowbwError

__all__ = [
    "GrowSettings",
    "LearnSettings",
    "Algorithm",
    "EStepMode",
    "CorridorModel",
    "SettingsError",
    "DEFAULT_Q",
    "DEFAULT_CATALOG",
]

DEFAULT_CATALOG = Path("data") / "derived" / "growbw.duckdb"
"""The DuckDB catalog that runs are registered in unless told otherwise."""

DEFAULT_Q = 0.5
"""Self-transition probability of an open-ended chain (the paper used 0.05; README says why not)."""


class SettingsError(GrowbwError, ValueError):
    """A learning setting has a value the learner cannot use."""


class _Option(StrEnum):
    """A choice among named values: compares equal to its string, and its repr is the
    string's, so that settings keep the repr (and run ids) they had as plain strings."""

    def __repr__(self) -> str:
        return repr(self.value)

    @classmethod
    def parse(cls, value: Any, option: str) -> Any:
        """`value` as a member; SettingsError naming `option` if it is none of them."""
        try:
            return cls(value)
        except ValueError:
            choices = ", ".join(m.value for m in cls)
            raise SettingsError(f"{option}: {value!r} is not one of {choices}") from None


class Algorithm(_Option):
    """GROW-BW (the paper's, growing the length ranges) or plain extended Baum-Welch."""

    GROW_BW = "grow-bw"
    BW = "bw"


class EStepMode(_Option):
    """How the E-step holds its messages (`pipeline.learn.estep`)."""

    MEMORY = "memory"
    CHECKPOINT = "checkpoint"
    WINDOW = "window"


class CorridorModel(_Option):
    """How a corridor is compiled (`pipeline.model.pomdp`): a chain per length, or one chain."""

    PARALLEL = "parallel"
    LINEAR = "linear"


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise SettingsError(message)


@dataclass(frozen=True)
class GrowSettings:
    """GROW-BW's parameters, named as in the paper.

    x: initial range above lmin; y: how far below lmax the "top" begins; z: growth step
    minus one; p: mass at the top that triggers growth; q: self-transition probability
    of the open-ended chain (DEFAULT_Q, where the paper used 0.05); max_rounds: a cap on
    Baum-Welch calls, reached with a warning.
    """

    x: int = 0
    y: int = 0
    z: int = 1
    p: float = 0.05
    q: float = DEFAULT_Q
    max_rounds: int = 100

    def __post_init__(self) -> None:
        _check(self.x >= 0, f"--first-range-m (X): {self.x} is negative")
        _check(self.y >= 0, f"--top-m (Y): {self.y} is negative")
        _check(self.z >= 0, f"--grow-by-m (Z): {self.z} is negative")
        _check(0.0 <= self.p <= 1.0, f"--grow-mass (P): {self.p} is not a probability")
        _check(0.0 < self.q < 1.0, f"--loop-probability (Q): {self.q} must be strictly between 0 and 1")
        _check(self.max_rounds >= 1, f"max_rounds: {self.max_rounds} is below 1")


@dataclass(frozen=True)
class LearnSettings:
    """Everything a learning run depends on besides the map and the traces.

    min_m / max_m: bounds for groups whose map gives none; for GROW-BW `max_m` caps growth
    (default 50 m), for plain Baum-Welch it is the fixed lmax (default 14 m, the paper's).
    Prior strengths are pseudo-counts: in total per length distribution, per row of the
    sensor model and per row of the actuator model, centred on the factory models.
    Strings are accepted for the options and made members of their enum.
    """

    algorithm: Algorithm = Algorithm.GROW_BW
    min_m: int = 2
    max_m: int | None = None
    iterations: int = 100
    tol: float = 1e-2
    grow: GrowSettings = field(default_factory=GrowSettings)
    length_prior: float = 0.5
    sensor_prior: float = 50.0
    actuator_prior: float = 50.0
    use_xy: bool = True
    """Take the map's sketch coordinates as a (weaker) guess where it gives no sketch_m."""
    seed: int = 0
    memory_mb: int | None = None
    """Bound on the E-step's memory, MiB; None: 2048 (`pipeline.learn.estep.DEFAULT_MEMORY_MB`)."""
    e_step: EStepMode | None = None
    """Force an E-step mode (memory, checkpoint, window); None: the fastest that fits."""
    workers: int | None = None
    """Threads for the E-step; None: every core."""
    early_growth: bool = True
    prune_mass: float = 1e-3
    """GROW-BW raises lmin above lengths whose total probability is below this (0: never)."""
    starts: int = 4
    """GROW-BW runs from the default start and `starts - 1` hypotheses from the data; the
    best by log-likelihood is kept (`pipeline.learn.restarts`). 1: the default start only."""
    bridge_steps: int = 4
    """Off-map stretches of a log up to this many steps are bridged (reports blanked,
    actions kept) instead of cutting it (`pipeline.learn.evidence`); 0: always cut."""
    corridor_model: CorridorModel = CorridorModel.PARALLEL
    """How corridors are compiled: `parallel` (a chain per length, the paper's) or `linear`
    (one chain of lmax - 1 cells: fewer states, less accurate; see `pipeline.model.pomdp`)."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: the parsed values replace the given ones once
        set_(self, "algorithm", Algorithm.parse(self.algorithm, "--algorithm"))
        set_(self, "corridor_model", CorridorModel.parse(self.corridor_model, "--corridor-model"))
        if self.e_step is not None:
            set_(self, "e_step", EStepMode.parse(self.e_step, "--e-step"))
        _check(self.min_m >= 1, f"--min-m: {self.min_m} is below 1")
        if self.max_m is not None:
            _check(self.max_m >= 2, f"--max-m: {self.max_m} is below 2")
            _check(self.max_m >= self.min_m, f"--max-m {self.max_m} is below --min-m {self.min_m}")
        _check(self.iterations >= 1, f"--iterations: {self.iterations} is below 1")
        _check(self.tol >= 0.0, f"--tol: {self.tol} is negative")
        _check(self.seed >= 0, f"--seed: {self.seed} is negative")
        _check(self.memory_mb is None or self.memory_mb >= 1, f"--memory-mb: {self.memory_mb} is below 1")
        _check(self.workers is None or self.workers >= 1, f"--workers: {self.workers} is below 1")
        _check(self.starts >= 1, f"--starts: {self.starts} is below 1")
        _check(self.bridge_steps >= 0, f"--bridge-steps: {self.bridge_steps} is negative")
        for name in ("length_prior", "sensor_prior", "actuator_prior", "prune_mass"):
            _check(getattr(self, name) >= 0.0, f"{name}: {getattr(self, name)} is negative")

    @property
    def cap_m(self) -> int:
        """The longest length a group may take: `max_m`, else 50 (GROW-BW) or 14 (BW)."""
        if self.max_m is not None:
            return self.max_m
        return 50 if self.algorithm == Algorithm.GROW_BW else 14
