# Copyright 2026 sma_nodes developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Runs on a Dask distributed cluster through the pool interface of ``engine.parallel.RunPool``
(``map(function, items)`` lazily in order, ``workers``, ``close``, a context manager), so that
the optimiser, the robust objective and the study use either engine unchanged.

Items go out in batches (the same rule as ``RunPool``'s chunks: about four batches per worker
thread), each batch one Dask task, so that scheduling is a small part of the time. Every task is
deterministic, so the results equal the local pool's to the bit. A worker lost mid-map is
survived: the scheduler re-runs the batches it held on the remaining or restarted workers (and
a batch that raises is retried ``retries`` times before its error is raised here). Workers warm
the compiled kernel once, when they join (the ``WarmUp`` plugin).

``--cluster local:N`` starts a ``LocalCluster`` of N single-threaded worker processes bound to
loopback; ``--cluster tcp://HOST:PORT`` connects to a scheduler started with ``dask scheduler``
whose workers (``dask worker tcp://HOST:PORT --nthreads 1``) can import this package.
"""

from __future__ import annotations

import logging
import os
import re
import socket
import warnings
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from sma_nodes.core.simulate import warm_up
from sma_nodes.engine.parallel import RunPool
from sma_nodes.errors import ParameterError

CLUSTER_FORMS = "local:N (a LocalCluster of N worker processes) or tcp://HOST:PORT"
CONNECT_TIMEOUT_S = 30.0
PROBE_TIMEOUT_S = 3.0  # a scheduler's port that neither accepts nor refuses within this is down
RETRIES = 3
# local:N: N worker processes, each with its own interpreter, numba and kernels (~150 MiB);
# runs are single-threaded and CPU-bound, so more than 4 a core only adds memory
MAX_LOCAL_WORKERS_PER_CORE = 4


def max_local_workers() -> int:
    return MAX_LOCAL_WORKERS_PER_CORE * (os.cpu_count() or 1)


def _run_batch(function: Callable[[Any], Any], batch: list) -> list:
    return [function(item) for item in batch]


def _warm_plugin():
    from distributed import WorkerPlugin  # deferred: Dask's distributed takes ~0.6 s (idle)
    # to import and only --cluster needs it

    class WarmUp(WorkerPlugin):
        """Compile (or load from numba's cache) every kernel once, as a worker joins."""

        name = "sma_nodes-warm-up"

        def setup(self, worker) -> None:

            warm_up()

    return WarmUp()


def parse_cluster(address: str) -> tuple[str, int | str]:
    """("local", N) or ("remote", "tcp://HOST:PORT"); a ParameterError names a bad value."""
    text = str(address).strip()
    local = re.fullmatch(r"local:(\d+)", text)
    if local:
        workers = int(local.group(1))
        if not 1 <= workers <= max_local_workers():
            raise ParameterError("cluster", address, f"local:N needs 1 <= N <= "
                                 f"{max_local_workers()} ({MAX_LOCAL_WORKERS_PER_CORE} worker "
                                 f"processes a core, {os.cpu_count() or 1} cores here)")
        return "local", workers
    remote = re.fullmatch(r"(tcp|tls)://([^\s/:]+):(\d+)", text)
    if remote:
        if not 1 <= int(remote.group(3)) <= 65535:
            raise ParameterError("cluster", address, "the port must be in [1, 65535]")
        return "remote", text
    raise ParameterError("cluster", address, f"must be {CLUSTER_FORMS}")


def check_cluster(address: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """A cluster address that can be used: its form, and for tcp:// / tls:// a port that
    accepts a connection (a refused or silent one is one ParameterError within ``timeout``,
    where Dask's client would retry for its whole connect timeout)."""
    kind, target = parse_cluster(address)
    if kind == "remote":
        host, port = str(target).split("://", 1)[1].rsplit(":", 1)
        try:
            socket.create_connection((host, int(port)), timeout=timeout).close()
        except OSError as error:
            reason = error.strerror or type(error).__name__
            raise ParameterError("cluster", address, f"no Dask scheduler answers there "
                                 f"({reason})") from None


class DaskPool:
    """A Dask distributed client behind the ``RunPool`` interface."""

    def __init__(self, address: str, retries: int = RETRIES,
                 timeout: float = CONNECT_TIMEOUT_S) -> None:
        kind, target = parse_cluster(address)
        check_cluster(address)
        from distributed import Client, LocalCluster  # deferred: see _warm_plugin

        self.address = address
        self.retries = retries
        self._cluster = None
        if kind == "local":
            with warnings.catch_warnings():  # "port 8787 in use": the metrics server moves
                warnings.simplefilter("ignore", UserWarning)
                self._cluster = LocalCluster(n_workers=target, threads_per_worker=1,
                                             processes=True, host="127.0.0.1",
                                             dashboard_address=None,
                                             silence_logs=logging.ERROR)
            self.client = Client(self._cluster, timeout=timeout)
        else:
            try:
                self.client = Client(target, timeout=timeout)
            except OSError as error:
                raise ParameterError("cluster", address,
                                     f"no Dask scheduler answers there ({error})") from None
        try:
            self.client.register_plugin(_warm_plugin())
            if kind == "remote":
                self.client.wait_for_workers(1, timeout=timeout)
        except BaseException:
            self.close()
            raise

    @property
    def workers(self) -> int:
        """Worker threads now in the cluster (each runs one batch at a time)."""
        return max(1, sum(self.client.nthreads().values()))

    def worker_pids(self) -> dict[str, int]:
        """Worker address -> process id (tests kill one to check that a map survives)."""
        return self.client.run(os.getpid)

    def map(self, function: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        """``function`` over ``items`` on the cluster, results in order. All batches are
        submitted now; results are gathered lazily, in order."""
        items = list(items)
        if not items:
            return iter(())
        chunk = max(1, len(items) // (4 * self.workers))
        futures = [self.client.submit(_run_batch, function, items[i:i + chunk],
                                      retries=self.retries, pure=False)
                   for i in range(0, len(items), chunk)]
        return self._gather(futures)

    def _gather(self, futures: list) -> Iterator[Any]:
        done = 0
        try:
            for future in futures:
                yield from future.result()
                done += 1
        finally:
            if done < len(futures):  # stopped early (an error, or the caller stopped)
                self.client.cancel(futures[done:])

    def close(self) -> None:
        client, cluster = getattr(self, "client", None), self._cluster
        self._cluster = None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    def __enter__(self) -> DaskPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_pool(cluster: str | None = None, workers: int | None = None) -> RunPool | DaskPool:
    """The local process pool, or a Dask cluster when ``cluster`` is given."""
    return DaskPool(cluster) if cluster else RunPool(workers)
