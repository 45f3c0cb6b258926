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

"""The thesis's study on this model: re-optimise every row of Tables 6.1-6.3, cross-evaluate
every optimal controller at every frequency of its cost (Figures 6.1, 6.15, 6.22), compute each
controller's bandwidth (Definition 4.1.1) and the cost landscape around an optimum (Fig. 6.3) -
for PID, and side by side for any registered controllers (``controllers=("pid",
"sliding-mode", "inverse-pid")``), as the thesis's future work asks (section 7.2).

Every PID row's searches start from the thesis's own gains plus seeded random points;
Nelder-Mead never ends worse than its best starting vertex, so each PID row's optimum is at
most the thesis's gains evaluated on this model (the bar), and the report also says where it
beats the printed value. Other controllers start from their default parameters plus seeded
random points of their search space. With a global ``method`` (``core.optimise.METHODS``)
each row is one search that evaluates that first point before its own, then polishes.
"""

from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np

from sma_nodes.core import controllers as registry
from sma_nodes.core.controllers import ControllerParams
from sma_nodes.core.controllers.pid import Gains
from sma_nodes.core.optimise import (
    AGREEMENT_FLOOR_E_N,
    StartResult,
    agreement,
    check_method,
    initial_points,
    optimise,
)
from sma_nodes.core.params import FodSurface, Wire
from sma_nodes.core.reference import SquareWave, Step
from sma_nodes.core.schedule import Scheme
from sma_nodes.core.simulate import RunConfig, RunCost, agreement_floor, run_cost, simulate
from sma_nodes.core.thesis import TABLES, at_most_printed
from sma_nodes.engine.parallel import RunPool

E_STAR = {"j1": 0.5, "j2": 0.05, "j3": 0.05}  # default e* of the bandwidth, per cost


@dataclass(frozen=True)
class Row:
    cost: str
    frequency: float | str  # "step" for the step row of Table 6.1
    thesis_gains: Gains
    thesis_printed_text: str  # as printed, e.g. "0.0002"

    @property
    def thesis_printed(self) -> float:
        return float(self.thesis_printed_text)

    def config(self, cycles: int, scheme: Scheme, params: ControllerParams | None = None,
               wire: Wire | None = None, surface: FodSurface | None = None) -> RunConfig:
        reference = (Step(50.0) if self.frequency == "step"
                     else SquareWave(float(self.frequency), cycles))
        return RunConfig(reference, params or self.thesis_gains, scheme, wire or Wire(),
                         surface or FodSurface())


@dataclass
class RowResult:
    row: Row
    params: ControllerParams  # the optimum of this row's controller
    normalized: float
    thesis_on_model: float  # the thesis's PID gains on this model
    evaluations: int
    starts: list[StartResult] = field(default_factory=list)
    response: dict | None = None  # the optimum's step-response metrics (core.response)

    @property
    def agreement(self) -> str:
        """Independent searches of the row within 1 % of its best cost (or 1e-6 of e_n),
        "k/n"."""
        best = min((s.cost for s in self.starts), default=0.0)
        unit = best / self.normalized if self.normalized > 0 and best > 0 else 0.0
        return agreement(self.starts, AGREEMENT_FLOOR_E_N * unit)

    @property
    def controller(self) -> str:
        return self.params.controller

    @property
    def gains(self) -> ControllerParams:
        return self.params

    @property
    def meets_bar(self) -> bool:
        """At most the thesis's PID gains on this model (guaranteed for PID only)."""
        return self.normalized <= self.thesis_on_model

    @property
    def beats_printed(self) -> bool:
        return at_most_printed(self.normalized, self.row.thesis_printed_text)


@dataclass
class StudyResult:
    rows: list[RowResult]  # every controller's rows, in the order of ``controllers``
    frequencies: dict[str, list[float]]
    cross: dict[str, dict[str, np.ndarray]]  # controller -> cost -> e_n[row, frequency]
    bandwidth: dict[str, dict[str, list[float | None]]]  # controller -> cost -> per row
    e_star: dict[str, float]
    landscape: dict
    wall_time_s: float
    runs: int
    controllers: tuple[str, ...] = ("pid",)
    method: str = "nelder-mead"

    def rows_of(self, controller: str, cost: str | None = None) -> list[RowResult]:
        return [r for r in self.rows if r.controller == controller
                and (cost is None or r.row.cost == cost)]

    def comparison(self, cost: str) -> dict[str, dict]:
        """Per controller: e_n of its optimum at each frequency of ``cost`` (each frequency
        optimised for itself) and the bandwidth of the system through optimisation, i.e.
        Definition 4.1.1 on those optima (the highest frequency whose optimum has
        e_n < e*), and the best bandwidth of one fixed optimum (from the cross-evaluation)."""
        result = {}
        for name in self.controllers:
            rows = {r.row.frequency: r for r in self.rows_of(name, cost)}
            errors = [rows[f].normalized for f in self.frequencies[cost]]
            fixed = [w for w in self.bandwidth[name][cost] if w is not None]
            result[name] = {"e_n": errors,
                            "bandwidth": bandwidth(self.frequencies[cost], errors,
                                                   self.e_star[cost]),
                            "fixed_bandwidth": max(fixed) if fixed else None}
        return result


def table_rows() -> list[Row]:
    return [Row(cost, frequency, Gains(kp, ki, kd), printed)
            for cost, table in TABLES.items() for frequency, kp, ki, kd, printed in table]


@dataclass(frozen=True)
class _Task:
    """One search of one row (picklable, for the worker processes): a Nelder-Mead start, or a
    global method's whole search."""

    cycles: int
    scheme: Scheme
    method: str
    max_evaluations: int | None
    wire: Wire
    surface: FodSurface

    def __call__(self, item: tuple[Row, ControllerParams, list, int]) -> list[StartResult]:
        row, params, starts, seed = item
        config = row.config(self.cycles, self.scheme, params, self.wire, self.surface)
        return optimise(RunCost(config, row.cost), params.space(), starts, self.method,
                        self.max_evaluations, seed,
                        floor=agreement_floor(config, row.cost)).starts


@dataclass(frozen=True)
class _Evaluate:
    """e_n of a controller at a frequency (picklable)."""

    cycles: int
    scheme: Scheme
    wire: Wire
    surface: FodSurface

    def __call__(self, item: tuple[str, ControllerParams, float | str]) -> float:
        cost, params, frequency = item
        row = Row(cost, frequency, Gains(), "nan")
        return run_cost(row.config(self.cycles, self.scheme, params, self.wire, self.surface),
                        cost, True)


def bandwidth(frequencies: list[float], errors: np.ndarray, e_star: float) -> float | None:
    """Definition 4.1.1: the highest tested frequency at which e_n < e* (None if none)."""
    below = [f for f, e in zip(frequencies, errors) if e < e_star]
    return max(below) if below else None


def run_study(starts: int = 8, seed: int = 1, cycles: int = 5, scheme: Scheme | None = None,
              max_evaluations: int | None = None, workers: int | None = None,
              e_star: dict[str, float] | None = None, landscape_points: int = 25,
              costs: tuple[str, ...] = ("j1", "j2", "j3"),
              controllers: tuple[str, ...] = ("pid",), wire: Wire | None = None,
              surface: FodSurface | None = None, progress=None, pool=None,
              method: str = "nelder-mead") -> StudyResult:
    """The study for every controller in ``controllers`` (registry names), every row optimised
    by ``method`` from the row's first point (and, for Nelder-Mead, seeded random starts,
    ``starts`` in all; seed ``seed + row index``). ``max_evaluations``: per Nelder-Mead start,
    or a global method's whole search (default: ``core.optimise.BUDGETS``). On ``pool`` (any
    pool: ``RunPool``, ``DaskPool``, ``TrackedPool``) when given, else on a local pool of
    ``workers`` processes."""
    check_method(method)
    began = time.perf_counter()
    scheme = scheme or Scheme()
    wire, surface = wire or Wire(), surface or FodSurface()
    e_star = {**E_STAR, **(e_star or {})}
    specs = [registry.get(name) for name in controllers]
    rows = [r for r in table_rows() if r.cost in costs]
    tasks = []
    for spec in specs:
        space = spec.space()
        for index, row in enumerate(rows):
            first = row.thesis_gains if spec.name == "pid" else spec.params()
            points = initial_points(space, method, starts, seed + index, [first.vector()])
            if method == "nelder-mead":  # one task per start, as the starts run in parallel
                tasks += [(row, first, [start], seed + index) for start in points]
            else:
                tasks.append((row, first, points, seed + index))
    with nullcontext(pool) if pool is not None else RunPool(workers) as pool:
        found: dict[tuple[str, Row], list[StartResult]] = {
            (spec.name, row): [] for spec in specs for row in rows}
        task = _Task(cycles, scheme, method, max_evaluations, wire, surface)
        for (row, params, _, _), searches in zip(tasks, pool.map(task, tasks)):
            for result in searches:
                found[(params.controller, row)].append(result)
                if progress:
                    progress(row, result)
        evaluate = _Evaluate(cycles, scheme, wire, surface)
        on_model = dict(zip(rows, pool.map(evaluate, [(r.cost, r.thesis_gains, r.frequency)
                                                      for r in rows])))
        results = []
        for spec in specs:
            for row in rows:
                searches = found[(spec.name, row)]
                best = min(searches, key=lambda s: s.cost)
                params = spec.params.from_vector(best.x)
                optimum = simulate(row.config(cycles, scheme, params, wire, surface),
                                   response=True)
                results.append(RowResult(row, params, optimum.costs.value(row.cost, True),
                                         on_model[row], sum(s.evaluations for s in searches),
                                         searches, optimum.response))
        frequencies = {cost: [float(r.frequency) for r in rows
                              if r.cost == cost and r.frequency != "step"] for cost in costs}
        cross: dict[str, dict[str, np.ndarray]] = {}
        widths: dict[str, dict[str, list]] = {}
        for spec in specs:
            cross[spec.name], widths[spec.name] = {}, {}
            for cost in costs:
                optima = [r for r in results if r.controller == spec.name and r.row.cost == cost]
                items = [(cost, c.params, f) for c in optima for f in frequencies[cost]]
                matrix = np.array(list(pool.map(evaluate, items))).reshape(
                    len(optima), len(frequencies[cost]))
                cross[spec.name][cost] = matrix
                widths[spec.name][cost] = [bandwidth(frequencies[cost], line, e_star[cost])
                                           for line in matrix]
        first = specs[0].name
        landscape = cost_landscape(next(r for r in results if r.controller == first
                                        and r.row.cost == costs[0]
                                        and r.row.frequency == max(frequencies[costs[0]])),
                                   cycles, scheme, pool, landscape_points, wire, surface)
    runs = (sum(r.evaluations for r in results) + len(results) + len(rows)
            + sum(m.size for c in cross.values() for m in c.values()) + landscape_points ** 2)
    return StudyResult(results, frequencies, cross, widths, e_star, landscape,
                       time.perf_counter() - began, runs, tuple(controllers), method)


@dataclass(frozen=True)
class _Landscape:
    row: Row
    cycles: int
    scheme: Scheme
    wire: Wire
    surface: FodSurface

    def __call__(self, params: ControllerParams) -> float:
        return run_cost(self.row.config(self.cycles, self.scheme, params, self.wire,
                                        self.surface), self.row.cost, True)


def cost_landscape(result: RowResult, cycles: int, scheme: Scheme, pool: RunPool,
                   points: int, wire: Wire | None = None,
                   surface: FodSurface | None = None) -> dict:
    """e_n over a grid of the controller's first two parameters through the optimum, the
    others at the optimum (for PID: Kp x Ki at its Kd, as Fig. 6.3 at fixed Kd)."""
    optimum = result.params
    names = optimum.names()
    x = optimum.vector()
    space = optimum.space()
    axes = []
    for i in (0, 1):
        d = space.dimensions[i]
        axes.append(np.linspace(d.low, min(d.high, max(2.0 if i == 0 else 1.0, 3.0 * x[i])),
                                points))
    grid = []
    for b in axes[1]:
        for a in axes[0]:
            y = x.copy()
            y[0], y[1] = a, b
            grid.append(type(optimum).from_vector(y))
    values = np.array(list(pool.map(_Landscape(result.row, cycles, scheme, wire or Wire(),
                                               surface or FodSurface()), grid)))
    return {"row": result.row, "names": names[:2], "x": axes[0], "y": axes[1],
            "fixed": {n: float(v) for n, v in zip(names[2:], x[2:])},
            "values": values.reshape(points, points), "optimum": optimum}
