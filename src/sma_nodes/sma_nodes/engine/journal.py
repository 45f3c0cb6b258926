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

"""The one journal of the package: a JSON-lines file, a header line, then one entry a line,
appended and flushed as each result arrives, so a stopped optimisation or study run again with
it resumes where it was. Opening an existing journal compares its header (as stored) with the
run's and reads its entries; a last line cut short by a crash is dropped (that work is done
again) and every complete line stays as it was, byte for byte; any other line that is not an
entry is refused, naming the file, the line and its text.

Two kinds of entry use it: the optimiser's evaluations (``JournalCost``: ``{"x": [...],
"cost": c}``, the header names the controller and its parameters, the order of x) and a study's
finished tasks (``engine.tracking.TrackedPool``: ``{"key": digest, "result": pickled}``)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sma_nodes.errors import SmaError, UsageError

# an entry's line as stored -> (key, value), or None if the line is not an entry
Decode = Callable[[Any], "tuple[Any, Any] | None"]


class Journal:
    """A journal file opened for one run: ``entries`` (key -> value) read from it, ``append``
    for each new one. ``what`` names the run in the refusal of another run's journal."""

    def __init__(self, path: str | Path, header: dict, decode: Decode,
                 what: str = "optimisation") -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise UsageError(f"--journal {self.path}: is a folder; give a file path")
        if not self.path.parent.is_dir():
            raise UsageError(f"--journal {self.path}: the folder {self.path.parent} does not "
                             "exist")
        self.header = header = json.loads(json.dumps(header))  # compare as stored
        self.entries: dict = {}
        if self.path.exists() and self.path.stat().st_size:
            self.entries = read_journal(self.path, header, decode, what)
            _drop_cut_line(self.path)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text(json.dumps({"header": header}) + "\n", encoding="utf-8")
        self._file = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()

    def append(self, entry: dict) -> None:
        self._file.write(json.dumps(entry) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_journal(path: Path, header: dict, decode: Decode,
                 what: str = "optimisation") -> dict:
    """The entries of a journal whose header is ``header``."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        raise SmaError(f"{path}: not a journal (not UTF-8 text); use a new journal "
                       "file") from None
    try:
        first = json.loads(lines[0])
    except ValueError:
        first = None
    if not isinstance(first, dict) or not isinstance(first.get("header"), dict):
        raise SmaError(f"{path}:1: not a journal header ({lines[0][:60]!r}); use a new journal "
                       "file")
    if first["header"] != header:
        raise SmaError(f"{path}: journal of another {what} ({first['header']}); use a new "
                       "journal file")
    entries = {}
    for number, line in enumerate(lines[1:], start=2):
        try:
            entry = decode(json.loads(line))
        except ValueError:
            entry = None
        if entry is None:
            if number == len(lines):  # cut short by a crash while writing: done again
                break
            raise SmaError(f"{path}:{number}: not a journal entry ({line[:60]!r})")
        entries[entry[0]] = entry[1]
    return entries


def _drop_cut_line(path: Path) -> None:
    """A last line cut short by a crash (no newline) is dropped before appending, so the next
    entry starts a line of its own."""
    data = path.read_bytes()
    if not data.endswith(b"\n"):
        with open(path, "r+b") as handle:
            handle.truncate(data.rfind(b"\n") + 1)


def cost_entry(size: int | None) -> Decode:
    """The optimiser's entries, ``{"x": [...], "cost": c}`` with ``size`` numbers in x."""

    def decode(entry: Any) -> tuple[tuple[float, ...], float] | None:
        if not isinstance(entry, dict) or set(entry) != {"x", "cost"}:
            return None
        x, cost = entry["x"], entry["cost"]
        numbers = (*x, cost) if isinstance(x, list) else ()
        if (size is not None and len(numbers) != size + 1) or len(numbers) < 2 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in numbers):
            return None
        return tuple(float(v) for v in x), float(cost)

    return decode


class JournalCost:
    """Wraps an objective; answers from the journal when the vector was evaluated before
    (Nelder-Mead with the same starts is deterministic, so a resumed optimisation replays the
    journal's evaluations instead of running them again)."""

    def __init__(self, evaluate: Callable[[np.ndarray], float], path: str | Path, header: dict,
                 on_evaluation: Callable[[np.ndarray, float, bool], None] | None = None) -> None:
        self.evaluate = evaluate
        names = header.get("parameters")
        self.journal = Journal(path, header, cost_entry(len(names) if isinstance(names, list)
                                                        else None))
        self.header = self.journal.header
        self.known = self.journal.entries
        self.on_evaluation = on_evaluation
        self.reused = 0

    def __call__(self, x: np.ndarray) -> float:
        key = tuple(float(v) for v in np.asarray(x, dtype=float).ravel())
        if key in self.known:
            self.reused += 1
            cost = self.known[key]
            if self.on_evaluation:
                self.on_evaluation(x, cost, True)
            return cost
        cost = float(self.evaluate(x))
        self.known[key] = cost
        self.journal.append({"x": list(key), "cost": cost})
        if self.on_evaluation:
            self.on_evaluation(x, cost, False)
        return cost

    def close(self) -> None:
        self.journal.close()
