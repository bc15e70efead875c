"""A night's state, written and read back, or kept in hand for the next night."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.fleet.state import FleetParams, FleetPriors, FleetState, as_saved, read_state, write_state
from pipeline.model.params import LengthBounds


def _state(seed: int) -> FleetState:
    rng = np.random.default_rng(seed)
    lengths = {"g1": rng.dirichlet(np.ones(5)), "g2": rng.dirichlet(np.ones(2)) / 3.0}
    sensor = {"r1": rng.random((3, 3, 3)) * 1e-7, "r2": rng.random((3, 3, 3))}
    actuator = {"r1": rng.random((3, 4)) * np.pi}
    return FleetState(
        {"g1": LengthBounds(2, 6, True), "g2": LengthBounds(1, 2, False)},
        FleetParams(lengths, sensor, actuator),
        FleetPriors({g: 10.0 * p for g, p in lengths.items()}, sensor, actuator),
        q=float(rng.random()),
    )


def _same(a: FleetState, b: FleetState) -> bool:
    def arrays(x: dict, y: dict) -> bool:
        return x.keys() == y.keys() and all(x[k].dtype == y[k].dtype and np.array_equal(x[k], y[k]) for k in x)

    return (
        a.bounds == b.bounds and a.q == b.q
        and all(arrays(getattr(a.params, k), getattr(b.params, k)) for k in ("lengths", "sensor", "actuator"))
        and all(arrays(getattr(a.posterior, k), getattr(b.posterior, k)) for k in ("lengths", "sensor", "actuator"))
    )


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_a_state_kept_in_hand_is_the_state_read_back_from_disk(tmp_path_factory, seed: int) -> None:
    """The nightly learns a night from the last version's state in hand while that
    version's check runs: it must be the very numbers a rerun reads from `state.json`."""
    state = _state(seed)
    path = write_state(tmp_path_factory.mktemp("state") / "state.json", state)
    assert _same(as_saved(state), read_state(path))
    assert _same(as_saved(state), state)  # JSON keeps every float64 exactly
