"""Controller-parameter optimisation (chapter 4.4, section 5.2): Nelder-Mead with fminsearch's
coefficients (reflection 1, expansion 2, contraction 1/2, shrink 1/2 - scipy's defaults) and
its initial simplex (5 % of each non-zero entry, 0.00025 for a zero one), bounded to the
search space, from several starting points; the best result is kept. ``evaluate`` is any
function x -> cost over the vectors of a ``SearchSpace`` (one entry per controller parameter),
so the same search runs for any controller, in process or through the ROS graph."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from sma_nodes.core.parallel import RunPool
from sma_nodes.core.space import SearchSpace
from sma_nodes.errors import ParameterError

METHODS = ("nelder-mead", "differential-evolution")
# fminsearch's defaults: TolX = TolFun = 1e-4, MaxFunEvals = MaxIter = 200 * n
TOLERANCE = 1e-4
MAX_EVALUATIONS = 600


@dataclass
class StartResult:
    start: np.ndarray
    x: np.ndarray
    cost: float
    evaluations: int
    converged: bool


@dataclass
class OptimiseResult:
    x: np.ndarray
    cost: float
    evaluations: int
    wall_time_s: float
    starts: list[StartResult] = field(default_factory=list)
    reused: int = 0  # evaluations answered from a journal


def starting_points(space: SearchSpace, starts: int, seed: int | None,
                    given: Sequence[Sequence[float]] = ()) -> list[np.ndarray]:
    """The given starts (checked against the space), then seeded random ones up to ``starts``
    in all (``SearchSpace.random_starts``: for PID exactly the points drawn before)."""
    points = [space.check(p) for p in given]
    rng = np.random.default_rng(seed)
    points += space.random_starts(max(0, starts - len(points)), rng)
    return points


def nelder_mead(evaluate: Callable[[np.ndarray], float], space: SearchSpace,
                start: Sequence[float], max_evaluations: int = MAX_EVALUATIONS,
                tolerance: float = TOLERANCE) -> StartResult:
    """One Nelder-Mead search from ``start``, bounded to the space."""
    count = [0]

    def objective(x: np.ndarray) -> float:
        count[0] += 1
        return evaluate(space.clip(x))

    start = np.asarray(start, dtype=float)
    result = optimize.minimize(objective, start, method="Nelder-Mead",
                               bounds=list(zip(space.low, space.high)),
                               options={"xatol": tolerance, "fatol": tolerance,
                                        "maxfev": max_evaluations, "maxiter": max_evaluations})
    return StartResult(start, space.clip(result.x), float(result.fun), count[0],
                       bool(result.success))


@dataclass(frozen=True)
class _Search:
    """One Nelder-Mead search as a picklable task for a worker process."""

    evaluate: Callable[[np.ndarray], float]
    space: SearchSpace
    max_evaluations: int

    def __call__(self, start: Sequence[float]) -> StartResult:
        return nelder_mead(self.evaluate, self.space, start, self.max_evaluations)


def optimise(evaluate: Callable[[np.ndarray], float], space: SearchSpace,
             starts: Sequence[np.ndarray], method: str = "nelder-mead",
             max_evaluations: int = MAX_EVALUATIONS, seed: int | None = None,
             on_start: Callable[[StartResult], None] | None = None,
             pool: RunPool | None = None) -> OptimiseResult:
    """Best of the searches from every start (or one global search for differential
    evolution, within [low, min(high, 2 x start_high)] per dimension). With a ``pool`` the
    starts run in parallel (``evaluate`` must then be picklable, e.g. a ``RunCost``); results
    are the same."""
    if method not in METHODS:
        raise ParameterError("method", method, f"must be one of {list(METHODS)}")
    if not starts:
        raise ParameterError("starts", 0, "needs at least one starting point")
    began = time.perf_counter()
    results: list[StartResult] = []
    if method == "nelder-mead":
        search = _Search(evaluate, space, max_evaluations)
        for result in (pool.map(search, starts) if pool else map(search, starts)):
            results.append(result)
            if on_start:
                on_start(result)
    else:
        count = [0]

        def objective(x: np.ndarray) -> float:
            count[0] += 1
            return evaluate(space.clip(x))

        bounds = [(d.low, min(d.high, 2 * d.starts_high)) for d in space.dimensions]
        found = optimize.differential_evolution(
            objective, bounds, seed=seed, maxiter=max(1, max_evaluations // 45), popsize=15,
            tol=TOLERANCE, polish=False, x0=np.asarray(starts[0]))
        results.append(StartResult(np.asarray(starts[0], dtype=float), space.clip(found.x),
                                   float(found.fun), count[0], bool(found.success)))
        if on_start:
            on_start(results[-1])
    best = min(results, key=lambda r: r.cost)
    return OptimiseResult(best.x, best.cost, sum(r.evaluations for r in results),
                          time.perf_counter() - began, results)
