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
            lines = self.path.read_text().splitlines()
            first = json.loads(lines[0])
            if first.get("header") != header:
                raise SmaError(f"{self.path}: journal of another optimisation "
                               f"({first.get('header')}); use a new journal file")
            for line in lines[1:]:
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:  # a line cut short by a crash: evaluate again
                    continue
                self.known[tuple(entry["x"])] = entry["cost"]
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
