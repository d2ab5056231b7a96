"""Where the diagnosis's simulations run: dask.distributed or in-process.

:class:`DaskExecutor` starts a :class:`distributed.LocalCluster` (worker
processes, one thread each; 2 by default) or connects to an existing
scheduler; :class:`SerialExecutor` runs every task in the calling process
(tests, debugging).  Both offer ``map(fn, shared, items)`` = [fn(shared, x)
for x in items], with ``shared`` sent to the workers once.
"""
from __future__ import annotations

import logging

log = logging.getLogger(__name__)


class SerialExecutor:
    """Runs tasks one after the other in this process."""

    name = "serial"

    def map(self, fn, shared, items):
        return [fn(shared, item) for item in items]

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class DaskExecutor:
    """Tasks on a dask.distributed cluster: a local one, or ``scheduler`` (an address)."""

    def __init__(self, scheduler: str | None = None, workers: int = 2):
        from distributed import Client, LocalCluster
        self.cluster = None
        if scheduler:
            self.client = Client(scheduler)
            self.name = f"dask scheduler {scheduler}"
        else:
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            self.name = f"dask LocalCluster ({workers} worker processes)"
        log.info("diagnosis runs on %s", self.name)

    def map(self, fn, shared, items):
        items = list(items)
        if not items:
            return []
        handle = self.client.scatter(shared, broadcast=True)
        futures = [self.client.submit(fn, handle, item, pure=False) for item in items]
        return self.client.gather(futures)

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def make_executor(scheduler: str | None = None, workers: int = 2):
    """``scheduler``: None (a local cluster), ``"serial"`` (in-process) or an address."""
    if scheduler == "serial":
        return SerialExecutor()
    return DaskExecutor(scheduler, workers)
