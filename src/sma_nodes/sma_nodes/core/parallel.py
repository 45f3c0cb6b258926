"""Many independent runs (multi-start optimisation, cross-evaluation, landscapes) spread over
the machine's cores. Worker processes are spawned (never forked: a parent may hold an rclpy
context or threads); each task is deterministic, so results equal running them one by one, in
the same order."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any

BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


class RunPool:
    """A pool of worker processes, or the calling process itself when ``workers <= 1``."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = default_workers() if workers is None else max(1, int(workers))
        self._executor: ProcessPoolExecutor | None = None

    def map(self, function: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        """``function`` over ``items``, results in order (lazily, as they complete in order)."""
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            return map(function, items)
        if self._executor is None:
            # one process per core: keep numpy's BLAS in each worker to a single thread
            for name in BLAS_THREADS:
                os.environ.setdefault(name, "1")
            self._executor = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"))
        chunk = max(1, len(items) // (4 * self.workers))
        return self._executor.map(function, items, chunksize=chunk)

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(cancel_futures=True)
            self._executor = None

    def __enter__(self) -> RunPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
