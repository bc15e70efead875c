"""Learning a site from its whole fleet, night after night (`growbw nightly`).

What lives where:

- `learner`: one night's learning (`learn_night`): GROW-BW's own rounds and EM loop with
  the fleet's model plugged in (`FleetProblem`: the site's lengths shared, each robot's
  sensor and actuator models its own), warm-started from the last night's posterior.
- `state`: what a night keeps for the next (`FleetParams`, `FleetPriors`, `FleetState`).
- `tasks`: the E-step as bundles of a robot's traces, run by a `Runner` in this process.
- `cluster`: the same on Dask (`DaskRunner`, `dask_client`).
- `ledger`: the catalog's record of logs and versions, the lock, the crash points.
- `health`: how far each robot's models moved and stand from the fleet's (`HealthSettings`).
- `versions`: a night's model version written to disk.

The names below are imported on first use, so that `import pipeline.fleet` stays cheap.
"""

from __future__ import annotations

from pipeline.lazy import lazy_exports


__all__ = [
    "DaskRunner",
    "FleetParams",
    "FleetPriors",
    "FleetProblem",
    "FleetState",
    "HealthSettings",
    "LocalRunner",
    "NightResult",
    "dask_client",
    "health_rows",
    "learn_night",
    "read_state",
    "write_state",
    "write_version",
]

_HOME = {
    "DaskRunner": "cluster",
    "FleetParams": "state",
    "FleetPriors": "state",
    "FleetProblem": "learner",
    "FleetState": "state",
    "HealthSettings": "health",
    "LocalRunner": "tasks",
    "NightResult": "learner",
    "dask_client": "cluster",
    "health_rows": "health",
    "learn_night": "learner",
    "read_state": "state",
    "write_state": "state",
    "write_version": "versions",
}

__getattr__, __dir__ = lazy_exports(__name__, _HOME)
