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

"""Many independent runs (multi-start optimisation, cross-evaluation, landscapes) spread over
the machine's cores. Worker processes are spawned (never forked: a parent may hold an rclpy
context or threads); each task is deterministic, so results equal running them one by one, in
the same order."""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from sma_nodes.errors import ParameterError

BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def check_workers(workers: int | None) -> None:
    """``workers`` is None (one per core) or a whole number >= 1."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ParameterError("workers", workers, "must be >= 1 (or unset: one per core)")


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent (which stops the pool): no traceback from each."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


class RunPool:
    """A pool of worker processes, or the calling process itself when ``workers <= 1``.

    A ``multiprocessing`` pool rather than ``concurrent.futures``: on an error or a signal
    (``__exit__`` with an exception) its workers are terminated at once, where an executor's
    shutdown waits for the searches under way (seconds each)."""

    def __init__(self, workers: int | None = None) -> None:
        check_workers(workers)
        self.workers = default_workers() if workers is None else workers
        self._executor = None

    def map(self, function: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        """``function`` over ``items``, results in order (lazily, as they complete in order)."""
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            return map(function, items)
        if self._executor is None:
            # one process per core: keep numpy's BLAS in each worker to a single thread
            for name in BLAS_THREADS:
                os.environ.setdefault(name, "1")
            self._executor = multiprocessing.get_context("spawn").Pool(
                self.workers, initializer=_ignore_sigint)
        chunk = max(1, len(items) // (4 * self.workers))
        return self._executor.imap(function, items, chunksize=chunk)

    def close(self, terminate: bool = False) -> None:
        """Let the workers finish (or, ``terminate``, end them now) and wait for them."""
        if self._executor is not None:
            if terminate:
                self._executor.terminate()
            else:
                self._executor.close()
            self._executor.join()
            self._executor = None

    def __enter__(self) -> RunPool:
        return self

    def __exit__(self, kind: type | None, *exc: object) -> None:
        self.close(terminate=kind is not None)
