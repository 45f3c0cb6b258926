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

"""Progress and resumption for long studies, for any pool (``RunPool`` or ``DaskPool``).

``TrackedPool`` wraps a pool and has its interface. Every task result is appended to a
journal (JSON lines: a header, then one ``{"key", "result"}`` line per finished task) as it
arrives; a task's key is a digest of the function and the item (``canonical``: their fields,
exact floats and array bytes), so a study run again with the same journal takes every
finished task from it and runs only the rest - it resumes where it stopped, whatever the engine.
Tasks are deterministic, so a resumed study ends with the same result as an uninterrupted one.

``ProgressBar`` shows tasks done, runs, runs/s and the ETA on stderr (redrawn in place on a
terminal, a line every few seconds otherwise).
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import pickle
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from sma_nodes.engine.cluster import make_pool
from sma_nodes.engine.journal import Journal


def canonical(value: Any) -> Any:
    """A stable, exact description of a task's function or item: dataclass fields, array
    bytes, float reprs and functions by qualified name (no addresses, no cached state)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__qualname__,
                tuple((f.name, canonical(getattr(value, f.name)))
                      for f in dataclasses.fields(value)))
    if isinstance(value, np.ndarray):
        return ("array", str(value.dtype), value.shape, value.tobytes().hex())
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, tuple(canonical(v) for v in value))
    if isinstance(value, dict):
        return ("dict", tuple((canonical(k), canonical(v)) for k, v in value.items()))
    if callable(value) and hasattr(value, "__qualname__"):
        return ("function", getattr(value, "__module__", ""), value.__qualname__)
    return repr(value)


def task_key(function: Callable, item: Any) -> str:
    """The journal's key of one task."""
    return hashlib.sha256(repr(canonical((function, item))).encode()).hexdigest()


def task_runs(function: Callable, result: Any) -> int:
    """Model runs one task stood for: a search's evaluations times the runs one evaluation of
    its objective takes (``runs_per_evaluation``), else one."""
    objective = getattr(function, "evaluate", getattr(function, "objective", function))
    per = int(getattr(objective, "runs_per_evaluation", 1))
    return int(getattr(result, "evaluations", 1)) * per


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class ProgressBar:
    """Tasks done / total, runs, runs/s, elapsed time and ETA of the current phase, on
    ``stream``: redrawn as tasks finish and, while a long task runs, every ``heartbeat_s``."""

    WIDTH = 24

    def __init__(self, stream: TextIO | None = None, every_s: float = 0.2,
                 plain_every_s: float = 5.0, heartbeat_s: float | None = None) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s if self.tty else plain_every_s
        self.heartbeat_s = heartbeat_s or (1.0 if self.tty else 30.0)
        self.total_runs = 0
        self.total = self.done = 0
        self._drawn = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None

    def begin(self, label: str, total: int, done: int) -> None:
        with self._lock:
            self.label, self.total, self.done, self.skipped = label, total, done, done
            self.runs, self.began = 0, time.perf_counter()
            self._draw(force=True)
        if self._ticker is None and self.total > self.done:
            self._ticker = threading.Thread(target=self._beat, daemon=True)
            self._ticker.start()

    def advance(self, runs: int) -> None:
        with self._lock:
            self.done += 1
            self.runs += runs
            self.total_runs += runs
            self._draw(force=self.done == self.total)

    def close(self) -> None:
        self._stop.set()

    def _beat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            with self._lock:
                if self.done < self.total and (time.perf_counter() - self._drawn
                                               >= self.heartbeat_s):
                    self._draw(force=True)

    def line(self) -> str:
        elapsed = max(time.perf_counter() - self.began, 1e-9)
        fresh = self.done - self.skipped
        filled = int(self.WIDTH * self.done / max(self.total, 1))
        eta = (elapsed / fresh * (self.total - self.done)) if fresh else None
        resumed = f" ({self.skipped} from the journal)" if self.skipped else ""
        return (f"{self.label} [{'#' * filled}{'.' * (self.WIDTH - filled)}] "
                f"{self.done}/{self.total} tasks{resumed}, {self.runs:,} runs, "
                f"{self.runs / elapsed:,.0f} runs/s, {_clock(elapsed)} elapsed, "
                f"ETA {_clock(eta) if eta is not None else '?'}")

    def _draw(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._drawn < self.every_s:
            return
        self._drawn = now
        if self.tty:
            end = "\n" if self.done == self.total else ""
            self.stream.write("\r\033[K" + self.line() + end)
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()


STALE = object()  # a journaled result that this code cannot load: its task runs again


def task_entry(entry: Any) -> tuple[str, Any] | None:
    """A study's entries, ``{"key": digest, "result": base64 pickle}``."""
    if not isinstance(entry, dict) or set(entry) != {"key", "result"}:
        return None
    try:
        return entry["key"], pickle.loads(base64.b64decode(entry["result"]))
    except (ValueError, TypeError, pickle.UnpicklingError, EOFError, AttributeError,
            ImportError):
        return entry["key"], STALE  # of older code


class TrackedPool:
    """A pool whose maps are journaled (``journal``) and shown (``progress``)."""

    def __init__(self, pool, journal: str | Path | None = None, header: dict | None = None,
                 progress: ProgressBar | None = None) -> None:
        self.pool = pool
        self.progress = progress
        self.label = "tasks"
        self.known: dict[str, Any] = {}
        self.reused = 0
        self.journal = None
        if journal is not None:
            self.journal = Journal(journal, header or {}, task_entry, what="study")
            self.known = {key: value for key, value in self.journal.entries.items()
                          if value is not STALE}

    @property
    def workers(self) -> int:
        return self.pool.workers

    def phase(self, label: str) -> TrackedPool:
        """Name the next maps on the progress bar."""
        self.label = label
        return self

    def map(self, function: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        items = list(items)
        keys = [task_key(function, item) for item in items]
        todo = [item for item, key in zip(items, keys) if key not in self.known]
        results = iter(self.pool.map(function, todo)) if todo else iter(())
        if self.progress:
            self.progress.begin(self.label, len(items), len(items) - len(todo))
        return self._collect(function, keys, results)

    def _collect(self, function, keys: list[str], results: Iterator[Any]) -> Iterator[Any]:
        for key in keys:
            if key in self.known:
                self.reused += 1
                yield self.known[key]
                continue
            result = next(results)
            self.known[key] = result
            if self.journal:
                data = base64.b64encode(pickle.dumps(result, protocol=4)).decode()
                self.journal.append({"key": key, "result": data})
            if self.progress:
                self.progress.advance(task_runs(function, result))
            yield result

    def close(self) -> None:
        """Close the journal and the wrapped pool."""
        if self.journal:
            self.journal.close()
            self.journal = None
        if self.pool is not None:
            self.pool.close()
        if self.progress:
            self.progress.close()

    def __enter__(self) -> TrackedPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def study_pool(cluster: str | None = None, workers: int | None = None,
               journal: str | Path | None = None, header: dict | None = None,
               progress: bool = True) -> TrackedPool:
    """The engine of a long study: the local pool or a Dask cluster, journaled and shown."""
    tracked = TrackedPool(None, journal, header, ProgressBar() if progress else None)
    try:
        tracked.pool = make_pool(cluster, workers)
    except BaseException:
        tracked.close()
        raise
    return tracked
