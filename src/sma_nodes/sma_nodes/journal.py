"""The optimiser's journal: every evaluation (gains -> cost) appended to a JSON-lines file as it
happens. Nelder-Mead with the same starts is deterministic, so a resumed optimisation replays
the journal's evaluations instead of running them again and continues where it stopped."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from sma_nodes.core import Gains
from sma_nodes.errors import SmaError


class JournalCost:
    """Wraps an objective; answers from the journal when the gains were evaluated before."""

    def __init__(self, evaluate: Callable[[Gains], float], path: str | Path, header: dict,
                 on_evaluation: Callable[[Gains, float, bool], None] | None = None) -> None:
        self.evaluate = evaluate
        self.path = Path(path)
        self.header = header = json.loads(json.dumps(header))  # compare as stored
        self.on_evaluation = on_evaluation
        self.known: dict[tuple[float, float, float], float] = {}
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
                self.known[tuple(entry["gains"])] = entry["cost"]
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text(json.dumps({"header": header}) + "\n")
        self._file = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()

    def __call__(self, gains: Gains) -> float:
        key = (gains.kp, gains.ki, gains.kd)
        if key in self.known:
            self.reused += 1
            cost = self.known[key]
            if self.on_evaluation:
                self.on_evaluation(gains, cost, True)
            return cost
        cost = float(self.evaluate(gains))
        self.known[key] = cost
        self._file.write(json.dumps({"gains": list(key), "cost": cost}) + "\n")
        self._file.flush()
        if self.on_evaluation:
            self.on_evaluation(gains, cost, False)
        return cost

    def close(self) -> None:
        self._file.close()
