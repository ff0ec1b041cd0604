"""Where the populations run: in this process, or spread over a dask.distributed cluster.

`--dask ADDRESS` connects to a running scheduler; `--dask local` starts a LocalCluster of
worker processes (one thread each: the Rust evaluator parallelizes inside a task). A task is
"advance these populations to generation g" or "re-evaluate this population": the same
functions run locally, so a cluster gives the same numbers as a local run.
"""

from __future__ import annotations

import os
from typing import Any, Callable

from nbcore.errors import UserError, require


class LocalExecutor:
    """Runs tasks in this process, in order."""

    name = "local"
    workers = 1

    def map(self, fn: Callable[..., Any], *iterables: Any) -> list[Any]:
        return [fn(*args) for args in zip(*iterables)]

    def close(self) -> None:
        pass


class DaskExecutor:
    """Runs tasks on a dask.distributed cluster (`address` or "local")."""

    name = "dask"

    def __init__(self, address: Any, *, n_workers: int | None = None) -> None:
        require("distributed", "evolve")
        from distributed import Client, LocalCluster

        self._cluster = None
        self._own_client = not isinstance(address, Client)
        try:
            if isinstance(address, Client):
                self.client = address
            elif address == "local":
                n = n_workers or max(1, min(4, os.cpu_count() or 1))
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             dashboard_address=None)
                self.client = Client(self._cluster)
            else:
                self.client = Client(address, timeout="10s")
        except OSError as exc:
            self.close()
            raise UserError(f"cannot reach the dask scheduler {address!r}: {exc}") from None
        self.address = address
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))

    def map(self, fn: Callable[..., Any], *iterables: Any) -> list[Any]:
        futures = self.client.map(fn, *iterables, pure=False)
        return self.client.gather(futures)

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None and self._own_client:
            client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(dask: Any = None) -> Any:
    """None: local; "local" or an address: dask; an executor object: itself."""
    if dask is None:
        return LocalExecutor()
    if isinstance(dask, str):
        return DaskExecutor(dask)
    if type(dask).__name__ == "Client":
        return DaskExecutor(dask)
    if hasattr(dask, "map"):
        return dask
    raise UserError(f"cannot use {dask!r} as a dask address")
