"""Scale-out on Dask (`dask.distributed`): a cluster of this machine's cores, or one that
already runs (`tcp://HOST:8786`). The compiled model goes to every worker once per
Baum-Welch call; each E-step task is a bundle of a robot's traces (`pipeline.fleet.tasks.bundles`) and
returns its pooled counts, which are summed for the M-step. Workers share the file system
with the driver (as on one machine, or a cluster over NFS): ingest tasks read logs and
write Parquet where the driver looks.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import replace

from pipeline.errors import GrowbwError
from pipeline.fleet.tasks import Work, bundles, summed_by_robot, trace_stats
from pipeline.learn.baum_welch import SufficientStats
from pipeline.learn.estep import EStepPlan, default_workers
from pipeline.model.pomdp import Pomdp

__all__ = ["DaskRunner", "dask_client"]


class DaskRunner:
    """The E-step on a Dask cluster: a task per bundle of a robot's traces (`bundles`),
    the counts summed per robot."""

    def __init__(self, client) -> None:  # noqa: ANN001 (distributed.Client)
        self.client = client
        self._pomdp: Pomdp | None = None
        self._scattered: object = None

    def _model(self, pomdp: Pomdp) -> object:
        if pomdp is not self._pomdp:
            self._pomdp = pomdp
            self._scattered = self.client.scatter(pomdp, broadcast=True, hash=False)
        return self._scattered

    def counts(self, pomdp: Pomdp, work: Work, plan: EStepPlan) -> dict[str, SufficientStats]:
        model = self._model(pomdp)
        one_core = replace(plan, workers=1)  # a task per core
        tasks = bundles(work)
        futures = [self.client.submit(trace_stats, model, params, traces, one_core, pure=False) for _, params, traces in tasks]
        return summed_by_robot(tasks, self.client.gather(futures))


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[object]:
    """A client of an existing scheduler, or of a local cluster of `workers` processes
    (default: every core), closed on exit."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as err:
            raise GrowbwError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({err})") from err
        try:
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(
        n_workers=workers or default_workers(), threads_per_worker=1, processes=True,
        dashboard_address=None, host="127.0.0.1",
    )
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
