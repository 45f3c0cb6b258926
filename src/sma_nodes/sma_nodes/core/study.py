"""The thesis's study on this model: re-optimise every row of Tables 6.1-6.3, cross-evaluate
every optimal controller at every frequency of its cost (Figures 6.1, 6.15, 6.22), compute each
controller's bandwidth (Definition 4.1.1) and the cost landscape around an optimum (Fig. 6.3).

Every row's searches start from the thesis's own gains plus seeded random points; Nelder-Mead
never ends worse than its best starting vertex, so each row's optimum is at most the thesis's
gains evaluated on this model (the bar), and the report also says where it beats the printed
value.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from sma_nodes.core.optimise import MAX_EVALUATIONS, StartResult, nelder_mead, starting_points
from sma_nodes.core.parallel import RunPool
from sma_nodes.core.params import Gains
from sma_nodes.core.reference import SquareWave, Step
from sma_nodes.core.schedule import Scheme
from sma_nodes.core.simulate import RunConfig, RunCost, simulate
from sma_nodes.core.thesis import TABLES, at_most_printed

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

    def config(self, cycles: int, scheme: Scheme, gains: Gains | None = None) -> RunConfig:
        reference = (Step(50.0) if self.frequency == "step"
                     else SquareWave(float(self.frequency), cycles))
        return RunConfig(reference, gains or self.thesis_gains, scheme)


@dataclass
class RowResult:
    row: Row
    gains: Gains
    normalized: float
    thesis_on_model: float
    evaluations: int
    starts: list[StartResult] = field(default_factory=list)

    @property
    def meets_bar(self) -> bool:
        return self.normalized <= self.thesis_on_model

    @property
    def beats_printed(self) -> bool:
        return at_most_printed(self.normalized, self.row.thesis_printed_text)


@dataclass
class StudyResult:
    rows: list[RowResult]
    frequencies: dict[str, list[float]]
    cross: dict[str, np.ndarray]  # cost -> e_n[controller row, frequency]
    bandwidth: dict[str, list[float | None]]
    e_star: dict[str, float]
    landscape: dict
    wall_time_s: float
    runs: int


def table_rows() -> list[Row]:
    return [Row(cost, frequency, Gains(kp, ki, kd), printed)
            for cost, table in TABLES.items() for frequency, kp, ki, kd, printed in table]


@dataclass(frozen=True)
class _Task:
    """One start of one row (picklable, for the worker processes)."""

    cycles: int
    scheme: Scheme
    max_evaluations: int

    def __call__(self, item: tuple[Row, tuple]) -> StartResult:
        row, start = item
        return nelder_mead(RunCost(row.config(self.cycles, self.scheme), row.cost), start,
                           self.max_evaluations)


@dataclass(frozen=True)
class _Evaluate:
    """e_n of a controller at a frequency (picklable)."""

    cycles: int
    scheme: Scheme

    def __call__(self, item: tuple[str, Gains, float | str]) -> float:
        cost, gains, frequency = item
        row = Row(cost, frequency, gains, "nan")
        return simulate(row.config(self.cycles, self.scheme)).costs.value(cost, True)


def bandwidth(frequencies: list[float], errors: np.ndarray, e_star: float) -> float | None:
    """Definition 4.1.1: the highest tested frequency at which e_n < e* (None if none)."""
    below = [f for f, e in zip(frequencies, errors) if e < e_star]
    return max(below) if below else None


def run_study(starts: int = 8, seed: int = 1, cycles: int = 5, scheme: Scheme | None = None,
              max_evaluations: int = MAX_EVALUATIONS, workers: int | None = None,
              e_star: dict[str, float] | None = None, landscape_points: int = 25,
              costs: tuple[str, ...] = ("j1", "j2", "j3"),
              progress=None) -> StudyResult:
    began = time.perf_counter()
    scheme = scheme or Scheme()
    e_star = {**E_STAR, **(e_star or {})}
    rows = [r for r in table_rows() if r.cost in costs]
    tasks = []
    for index, row in enumerate(rows):
        given = [(row.thesis_gains.kp, row.thesis_gains.ki, row.thesis_gains.kd)]
        for start in starting_points(starts, seed + index, given):
            tasks.append((row, start))
    with RunPool(workers) as pool:
        found: dict[Row, list[StartResult]] = {row: [] for row in rows}
        for (row, _), result in zip(tasks, pool.map(_Task(cycles, scheme, max_evaluations),
                                                      tasks)):
            found[row].append(result)
            if progress:
                progress(row, result)
        evaluate = _Evaluate(cycles, scheme)
        on_model = list(pool.map(evaluate, [(r.cost, r.thesis_gains, r.frequency)
                                            for r in rows]))
        results = []
        for row, thesis_value in zip(rows, on_model):
            best = min(found[row], key=lambda s: s.cost)
            results.append(RowResult(row, best.gains, evaluate((row.cost, best.gains,
                                                                row.frequency)),
                                     thesis_value, sum(s.evaluations for s in found[row]),
                                     found[row]))
        frequencies = {cost: [float(r.frequency) for r in rows
                              if r.cost == cost and r.frequency != "step"] for cost in costs}
        cross, widths = {}, {}
        for cost in costs:
            controllers = [r for r in results if r.row.cost == cost]
            items = [(cost, c.gains, f) for c in controllers for f in frequencies[cost]]
            matrix = np.array(list(pool.map(evaluate, items))).reshape(
                len(controllers), len(frequencies[cost]))
            cross[cost] = matrix
            widths[cost] = [bandwidth(frequencies[cost], line, e_star[cost]) for line in matrix]
        landscape = cost_landscape(next(r for r in results if r.row.cost == costs[0]
                                        and r.row.frequency == max(frequencies[costs[0]])),
                                   cycles, scheme, pool, landscape_points)
    runs = (sum(r.evaluations for r in results) + 2 * len(results)
            + sum(m.size for m in cross.values()) + landscape_points ** 2)
    return StudyResult(results, frequencies, cross, widths, e_star, landscape,
                       time.perf_counter() - began, runs)


@dataclass(frozen=True)
class _Landscape:
    row: Row
    cycles: int
    scheme: Scheme

    def __call__(self, gains: Gains) -> float:
        return simulate(self.row.config(self.cycles, self.scheme, gains)).costs.value(
            self.row.cost, True)


def cost_landscape(result: RowResult, cycles: int, scheme: Scheme, pool: RunPool,
                   points: int) -> dict:
    """e_n over a Kp x Ki grid through the optimum, at its Kd (as Fig. 6.3 at fixed Kd)."""
    g = result.gains
    kp = np.linspace(0.0, max(2.0, 3.0 * g.kp), points)
    ki = np.linspace(0.0, max(1.0, 3.0 * g.ki), points)
    grid = [Gains(p, i, g.kd) for i in ki for p in kp]
    values = np.array(list(pool.map(_Landscape(result.row, cycles, scheme), grid)))
    return {"row": result.row, "kp": kp, "ki": ki, "kd": g.kd,
            "values": values.reshape(points, points), "optimum": g}
