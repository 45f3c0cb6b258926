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

"""Sample efficiency of the optimisers: every method on the same problem, several seeds each,
the best cost found against the runs spent. On hardware every run is an experiment, so what
matters in choosing a method is how many runs it needs to come near the optimum, not only
where it ends.

Each (method, seed) search runs as ``optimise`` would run it (its default settings, or the
given ``max_evaluations``), with every evaluation's cost traced in order; the trace is cut at
``budget`` runs (the search is stopped there). The best known optimum is the lowest cost of any
trace (or a lower ``best_known`` given), and "runs to within 1 %" is the first run at which a
search's best cost is within ``tolerance`` of it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sma_nodes.core.optimise import check_budget, check_method, initial_points, optimise
from sma_nodes.core.space import SearchSpace
from sma_nodes.engine.parallel import RunPool
from sma_nodes.errors import ParameterError


class _Stop(Exception):
    """The comparison's budget is spent."""


@dataclass(frozen=True)
class Trace:
    """One search: the cost of every run, in order, and the best point."""

    method: str
    seed: int
    costs: np.ndarray
    x: np.ndarray
    wall_time_s: float
    stopped: bool  # cut at the comparison's budget (else the search ended by itself)

    @property
    def best_so_far(self) -> np.ndarray:
        return np.minimum.accumulate(self.costs)


class _Traced:
    """An objective that remembers every cost and stops the search after ``budget`` runs."""

    def __init__(self, evaluate: Callable[[np.ndarray], float], budget: int) -> None:
        self.evaluate, self.budget = evaluate, budget
        self.costs: list[float] = []
        self.points: list[np.ndarray] = []

    def __call__(self, x: np.ndarray) -> float:
        if len(self.costs) >= self.budget:
            raise _Stop
        cost = float(self.evaluate(x))
        self.costs.append(cost if math.isfinite(cost) else math.inf)
        self.points.append(np.array(x, dtype=float))
        return cost


@dataclass(frozen=True)
class _Run:
    """One (method, seed) search (picklable, for the worker processes)."""

    evaluate: Callable[[np.ndarray], float]
    space: SearchSpace
    budget: int
    starts: int
    given: tuple
    max_evaluations: int | None

    def __call__(self, item: tuple[str, int]) -> Trace:

        method, seed = item
        traced = _Traced(self.evaluate, self.budget)
        began = time.perf_counter()
        stopped = False
        try:
            optimise(traced, self.space, initial_points(self.space, method, self.starts, seed,
                                                        self.given),
                     method=method, max_evaluations=self.max_evaluations, seed=seed)
        except _Stop:
            stopped = True
        wall = time.perf_counter() - began
        best = int(np.argmin(traced.costs))
        return Trace(method, seed, np.array(traced.costs), traced.points[best], wall, stopped)


@dataclass
class Comparison:
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: int
    traces: dict[str, list[Trace]]
    best_known: float
    tolerance: float = 0.01
    scale: float = 1.0  # reported value = cost x scale (e.g. J1 -> e_n)
    space_names: tuple[str, ...] = field(default_factory=tuple)

    def curves(self, method: str) -> np.ndarray:
        """Best cost so far after 1..budget runs, one row per seed (a search that ended before
        the budget keeps its final value)."""
        rows = []
        for trace in self.traces[method]:
            best = trace.best_so_far
            rows.append(np.concatenate([best, np.full(self.budget - len(best), best[-1])]))
        return np.array(rows) * self.scale

    def runs_to_within(self, method: str) -> list[int | None]:
        """Per seed: the first run whose best so far is within ``tolerance`` of the best
        known optimum (None: not within the budget)."""
        target = self.best_known * (1.0 + self.tolerance)
        out = []
        for trace in self.traces[method]:
            hit = np.nonzero(trace.best_so_far <= target)[0]
            out.append(int(hit[0]) + 1 if len(hit) else None)
        return out

    def summary(self) -> dict:
        methods = {}
        for method in self.methods:
            curves = self.curves(method)
            final = curves[:, -1]
            runs = self.runs_to_within(method)
            reached = sorted(r for r in runs if r is not None)
            methods[method] = {
                "final_median": float(np.median(final)), "final_min": float(final.min()),
                "final_max": float(final.max()),
                "runs_to_within": runs,
                "runs_to_within_median": (float(np.median([r if r is not None else math.inf
                                                           for r in runs]))
                                          if reached else None),
                "reached": f"{len(reached)}/{len(runs)}",
                "runs_median": float(np.median([len(t.costs) for t in self.traces[method]])),
                "wall_time_median_s": float(np.median([t.wall_time_s
                                                       for t in self.traces[method]])),
                "best": dict(zip(self.space_names, map(float, min(
                    self.traces[method], key=lambda t: t.costs.min()).x))),
            }
        return {"budget": self.budget, "seeds": list(self.seeds),
                "best_known": self.best_known * self.scale, "tolerance": self.tolerance,
                "methods": methods}


def compare(evaluate: Callable[[np.ndarray], float], space: SearchSpace,
            methods: Sequence[str], seeds: int, budget: int, starts: int = 8,
            given: Sequence[Sequence[float]] = (), max_evaluations: int | None = None,
            first_seed: int = 1, best_known: float | None = None, scale: float = 1.0,
            tolerance: float = 0.01, pool: RunPool | None = None) -> Comparison:
    """Each method from seeds ``first_seed`` .. ``first_seed + seeds - 1``, at most ``budget``
    runs each (searches run in parallel over the ``pool``; ``evaluate`` must then pickle)."""
    methods = tuple(check_method(m) for m in methods)
    if not methods:
        raise ParameterError("compare", "", "needs at least one method")
    if len(set(methods)) != len(methods):
        raise ParameterError("compare", ",".join(methods), "names a method twice")
    check_budget(budget, "budget")
    check_budget(seeds, "seeds")
    given = tuple(tuple(space.check(p)) for p in given)
    items = [(m, first_seed + k) for m in methods for k in range(seeds)]
    run = _Run(evaluate, space, budget, starts, given, max_evaluations)
    found = list(pool.map(run, items)) if pool else [run(item) for item in items]
    traces = {m: [t for t in found if t.method == m] for m in methods}
    lowest = min(float(t.costs.min()) for t in found)
    if best_known is not None:
        lowest = min(lowest, best_known)
    return Comparison(methods, tuple(range(first_seed, first_seed + seeds)), budget, traces,
                      lowest, tolerance, scale, space.names)
