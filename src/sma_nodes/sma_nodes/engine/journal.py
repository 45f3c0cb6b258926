"""The optimiser's journal: every evaluation (parameter vector x -> cost) appended to a
JSON-lines file as it happens; the header names the controller and its parameters (the order of
x). Nelder-Mead with the same starts is deterministic, so a resumed optimisation replays the
journal's evaluations instead of running them again and continues where it stopped."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sma_nodes.errors import SmaError


class JournalCost:
    """Wraps an objective; answers from the journal when the vector was evaluated before."""

    def __init__(self, evaluate: Callable[[np.ndarray], float], path: str | Path, header: dict,
                 on_evaluation: Callable[[np.ndarray, float, bool], None] | None = None) -> None:
        self.evaluate = evaluate
        self.path = Path(path)
        self.header = header = json.loads(json.dumps(header))  # compare as stored
        self.on_evaluation = on_evaluation
        self.known: dict[tuple[float, ...], float] = {}
        self.reused = 0
        if self.path.exists() and self.path.stat().st_size:
            self.known = read_journal(self.path, header)
            _drop_cut_line(self.path)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text(json.dumps({"header": header}) + "\n")
        self._file = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()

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
        self._file.write(json.dumps({"x": list(key), "cost": cost}) + "\n")
        self._file.flush()
        if self.on_evaluation:
            self.on_evaluation(x, cost, False)
        return cost

    def close(self) -> None:
        self._file.close()


def _entry(text: str, size: int | None) -> tuple[tuple[float, ...], float] | None:
    """(x, cost) of a journal line whose vector has ``size`` entries, or None if it is not
    one."""
    try:
        entry = json.loads(text)
    except ValueError:
        return None
    if not isinstance(entry, dict) or set(entry) != {"x", "cost"}:
        return None
    x, cost = entry["x"], entry["cost"]
    numbers = (*x, cost) if isinstance(x, list) else ()
    if (size is not None and len(numbers) != size + 1) or len(numbers) < 2 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in numbers):
        return None
    return tuple(float(v) for v in x), float(cost)


def _drop_cut_line(path: Path) -> None:
    """A last line cut short by a crash (no newline) is dropped before appending, so the next
    entry starts a line of its own; every complete line stays as it was, byte for byte."""
    data = path.read_bytes()
    if not data.endswith(b"\n"):
        with open(path, "r+b") as handle:
            handle.truncate(data.rfind(b"\n") + 1)


def read_journal(path: Path, header: dict) -> dict[tuple[float, ...], float]:
    """The evaluations of a journal whose header is ``header``. The last line may be cut
    short by a crash (it is evaluated again); anything else that is not a journal line is
    refused, naming the file, the line and its text."""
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
        raise SmaError(f"{path}: journal of another optimisation "
                       f"({first['header']}); use a new journal file")
    names = header.get("parameters")
    size = len(names) if isinstance(names, list) else None
    known = {}
    for number, line in enumerate(lines[1:], start=2):
        entry = _entry(line, size)
        if entry is None:
            if number == len(lines):  # cut short by a crash while writing: evaluate again
                break
            raise SmaError(f"{path}:{number}: not a journal entry ({line[:60]!r}); expected "
                           '{"x": [...], "cost": c}')
        known[entry[0]] = entry[1]
    return known
