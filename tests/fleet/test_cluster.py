"""Starting the Dask cluster is not silent: it can take seconds."""

from __future__ import annotations

import dask.distributed

from pipeline.fleet.cluster import dask_client


class Stand:
    """Stands in for LocalCluster and Client: records that it was made and closed."""

    def __init__(self, *args, **kwargs) -> None:
        self.closed = False

    def close(self) -> None:
        self.closed = True


def test_a_local_cluster_says_when_it_starts_and_when_it_is_up(monkeypatch):
    monkeypatch.setattr(dask.distributed, "LocalCluster", Stand)
    monkeypatch.setattr(dask.distributed, "Client", Stand)
    heard: list[str] = []
    with dask_client(workers=3, progress=heard.append) as client:
        assert isinstance(client, Stand) and not client.closed
    assert heard == ["starting a local Dask cluster of 3 worker process(es)", "the Dask cluster is up"]
    assert client.closed
