"""Gain optimisation (chapter 4.4, section 5.2): Nelder-Mead with fminsearch's coefficients
(reflection 1, expansion 2, contraction 1/2, shrink 1/2 - scipy's defaults) and its initial
simplex (5 % of each non-zero gain, 0.00025 for a zero one), gains bounded to >= 0, from several
starting points; the best result is kept. ``evaluate`` is any function gains -> cost, so the same
search runs in process or through the ROS graph."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from sma_nodes.core.parallel import RunPool
from sma_nodes.core.params import Gains
from sma_nodes.errors import ParameterError

METHODS = ("nelder-mead", "differential-evolution")
# fminsearch's defaults: TolX = TolFun = 1e-4, MaxFunEvals = MaxIter = 200 * n
TOLERANCE = 1e-4
MAX_EVALUATIONS = 600
RANDOM_START_HIGH = (20.0, 12.0, 12.0)  # random starts are uniform in [0, high] per gain


@dataclass
class StartResult:
    start: tuple[float, float, float]
    gains: Gains
    cost: float
    evaluations: int
    converged: bool


@dataclass
class OptimiseResult:
    gains: Gains
    cost: float
    evaluations: int
    wall_time_s: float
    starts: list[StartResult] = field(default_factory=list)
    reused: int = 0  # evaluations answered from a journal


def starting_points(starts: int, seed: int | None,
                    given: Sequence[Sequence[float]] = ()) -> list[tuple[float, float, float]]:
    """The given starts, then seeded uniform random ones up to ``starts`` in all."""
    points = [tuple(float(v) for v in p) for p in given]
    for point in points:
        Gains(*point)  # validates
    rng = np.random.default_rng(seed)
    while len(points) < starts:
        points.append(tuple(float(v) for v in rng.uniform(0.0, RANDOM_START_HIGH)))
    return points


def nelder_mead(evaluate: Callable[[Gains], float], start: Sequence[float],
                max_evaluations: int = MAX_EVALUATIONS,
                tolerance: float = TOLERANCE) -> StartResult:
    """One bounded Nelder-Mead search from ``start``."""
    count = [0]

    def objective(x: np.ndarray) -> float:
        count[0] += 1
        return evaluate(Gains(*np.maximum(x, 0.0)))

    result = optimize.minimize(objective, np.asarray(start, dtype=float), method="Nelder-Mead",
                               bounds=[(0.0, None)] * 3,
                               options={"xatol": tolerance, "fatol": tolerance,
                                        "maxfev": max_evaluations, "maxiter": max_evaluations})
    return StartResult(tuple(start), Gains(*np.maximum(result.x, 0.0)), float(result.fun),
                       count[0], bool(result.success))


@dataclass(frozen=True)
class _Search:
    """One Nelder-Mead search as a picklable task for a worker process."""

    evaluate: Callable[[Gains], float]
    max_evaluations: int

    def __call__(self, start: Sequence[float]) -> StartResult:
        return nelder_mead(self.evaluate, start, self.max_evaluations)


def optimise(evaluate: Callable[[Gains], float], starts: Sequence[Sequence[float]],
             method: str = "nelder-mead", max_evaluations: int = MAX_EVALUATIONS,
             seed: int | None = None,
             on_start: Callable[[StartResult], None] | None = None,
             pool: RunPool | None = None) -> OptimiseResult:
    """Best of the searches from every start (or one global search for differential
    evolution, within [0, 2 x RANDOM_START_HIGH]). With a ``pool`` the starts run in
    parallel (``evaluate`` must then be picklable, e.g. a ``RunCost``); results are the same."""
    if method not in METHODS:
        raise ParameterError("method", method, f"must be one of {list(METHODS)}")
    began = time.perf_counter()
    results: list[StartResult] = []
    if method == "nelder-mead":
        search = _Search(evaluate, max_evaluations)
        for result in (pool.map(search, starts) if pool else map(search, starts)):
            results.append(result)
            if on_start:
                on_start(result)
    else:
        count = [0]

        def objective(x: np.ndarray) -> float:
            count[0] += 1
            return evaluate(Gains(*x))

        found = optimize.differential_evolution(
            objective, [(0.0, 2 * h) for h in RANDOM_START_HIGH], seed=seed,
            maxiter=max(1, max_evaluations // 45), popsize=15, tol=TOLERANCE, polish=False,
            x0=np.asarray(starts[0]) if starts else None)
        results.append(StartResult(tuple(starts[0]) if starts else (0.0, 0.0, 0.0),
                                   Gains(*found.x), float(found.fun), count[0],
                                   bool(found.success)))
        if on_start:
            on_start(results[-1])
    best = min(results, key=lambda r: r.cost)
    return OptimiseResult(best.gains, best.cost, sum(r.evaluations for r in results),
                          time.perf_counter() - began, results)
