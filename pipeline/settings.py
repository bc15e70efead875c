"""What a learning run depends on besides its map and traces, and where results go by
default. Plain data, cheap to import (the command line builds these before any numerics)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["GrowSettings", "LearnSettings", "DEFAULT_CATALOG"]

DEFAULT_CATALOG = Path("data") / "derived" / "growbw.duckdb"
"""The DuckDB catalog that runs are registered in unless told otherwise."""


@dataclass(frozen=True)
class GrowSettings:
    """GROW-BW's parameters, named as in the paper.

    x: initial range above lmin; y: how far below lmax the "top" begins; z: growth step
    minus one; p: mass at the top that triggers growth; q: self-transition probability
    of the open-ended chain (0.5 by default, where the paper used 0.05); max_rounds: a
    cap on Baum-Welch calls, reached with a warning.
    """

    x: int = 0
    y: int = 0
    z: int = 1
    p: float = 0.05
    q: float = 0.5
    max_rounds: int = 100


@dataclass(frozen=True)
class LearnSettings:
    """Everything a learning run depends on besides the map and the traces.

    min_m / max_m: bounds for groups whose map gives none; for GROW-BW `max_m` caps growth
    (default 50 m), for plain Baum-Welch it is the fixed lmax (default 14 m, the paper's).
    Prior strengths are pseudo-counts: in total per length distribution, per row of the
    sensor model and per row of the actuator model, centred on the factory models.
    """

    algorithm: str = "grow-bw"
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
    e_step: str | None = None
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
    corridor_model: str = "parallel"
    """How corridors are compiled: `parallel` (a chain per length, the paper's) or `linear`
    (one chain of lmax - 1 cells: fewer states, less accurate; see `pipeline.model.pomdp`)."""

    @property
    def cap_m(self) -> int:
        if self.max_m is not None:
            return self.max_m
        return 50 if self.algorithm == "grow-bw" else 14
