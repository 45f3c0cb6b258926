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

"""Optimisers over a ``SearchSpace`` (chapter 4.4, section 5.2, and the thesis's closing remark,
section 7.2: the cost is non-convex, so explore global methods). One interface for every
method: ``evaluate`` maps a vector ``x`` (one value per dimension of the space) to a cost, and
is the only way a search touches a run, so the same search runs in process, through the ROS
graph, journaled or with progress.

* ``auto`` (the commands' default): independent searches, each a seeded scrambled Sobol
  sample of the unit cube (``AUTO_SAMPLE`` points) and Nelder-Mead in the unit cube from its
  best point, restarted from its own result while it improves (the given starts are the first
  search), one after the other until ``AUTO_AGREE`` of them are within 1 % of the best cost
  (or ``floor``, for optima near 0), up to ``max_evaluations`` (``AUTO_BUDGET``, the runs 8
  Nelder-Mead starts may spend) - and then it says so (``OptimiseResult.warning``); the best
  point is then polished in the gains. Every result reports its ``agreement`` ("3/4":
  searches within 1 % of the best). Over a pool the next searches run side by side, each
  whole in one worker, and a search's runs are fixed before it starts, so the result does not
  depend on the pool. Why this shape, measured on ``benchmarks/optimiser_suite.py``: see
  docs/optimisation.md.
* ``nelder-mead``: the thesis's local search, with fminsearch's coefficients (reflection 1,
  expansion 2, contraction 1/2, shrink 1/2 - scipy's defaults), its initial simplex (5 % of each
  non-zero value, 0.00025 for a zero one) and tolerances, bounded to the space, from every start;
  the best result is kept. Equal to the bit to the multi-start search the thesis study used.
* ``differential-evolution`` (scipy), ``cma`` (CMA-ES, the ``cma`` package, with restarts of a
  doubled population while budget remains) and ``tpe`` (Optuna's tree-structured Parzen
  estimator): global searches in the space's unit cube (``log0``: decades of each gain, with an
  exact zero), seeded by the given starts, then polished by the same bounded Nelder-Mead from the
  best point found. ``max_evaluations`` is then the budget of the whole search (global phase and
  polish); each method's default budget is ``BUDGETS[method]``.

Every method is reproducible: the same ``seed``, starts and costs give the same points in the
same order, so a journal of the costs replays an interrupted search exactly.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sma_nodes.core.sampling import latin_hypercube, sobol
from sma_nodes.core.space import SearchSpace
from sma_nodes.errors import ParameterError

METHODS = ("auto", "nelder-mead", "differential-evolution", "cma", "tpe")
DEFAULT_METHOD = "auto"
GLOBAL_METHODS = ("differential-evolution", "cma", "tpe")
# fminsearch's defaults: TolX = TolFun = 1e-4, MaxFunEvals = MaxIter = 200 * n
TOLERANCE = 1e-4
MAX_EVALUATIONS = 600  # nelder-mead: per start
AUTO_BUDGET = 8 * MAX_EVALUATIONS  # auto: the whole search, at most today's 8 starts' runs
# the global methods: runs of the whole search, polish included (docs/optimisation.md)
BUDGETS = {"auto": AUTO_BUDGET, "nelder-mead": MAX_EVALUATIONS,
           "differential-evolution": 1500, "cma": 1500, "tpe": 1500}
POLISH_SHARE = 0.4  # this share of a global method's budget goes to the polish
POLISHED = 3        # basins polished: the best point's and the best of two other regions
BASIN_APART = 0.2   # unit-cube distance between the points of different basins
DE_POPULATION = 10   # scipy's popsize: members per dimension
TPE_STARTUP = 20     # random trials before TPE models the cost
CMA_START_STEP = 0.1  # CMA-ES's step (unit cube) about a given start


class Pool(Protocol):
    """What the optimisers need of a pool of workers (``RunPool``, ``DaskPool``, ...):
    ``function`` over ``items``, the results in the items' order, and how many workers it
    has (``auto`` runs that many searches side by side)."""

    workers: int

    def map(self, function: Callable[[Any], Any], items: Iterable[Any]) -> Iterable[Any]: ...


@dataclass
class StartResult:
    """One search: a Nelder-Mead start, or a global method's global phase or polish."""

    start: np.ndarray
    x: np.ndarray
    cost: float
    evaluations: int
    converged: bool
    phase: str = "start"  # "start" (nelder-mead), "global" or "polish"


@dataclass
class OptimiseResult:
    x: np.ndarray
    cost: float
    evaluations: int
    wall_time_s: float
    starts: list[StartResult] = field(default_factory=list)
    reused: int = 0  # evaluations answered from a journal
    method: str = "nelder-mead"
    # independent searches (auto's searches, Nelder-Mead's starts, a global method's
    # polishes) within AGREEMENT of the best cost, "k/n"
    agreement: str = ""
    warning: str | None = None  # auto: the budget ran out before the searches agreed


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ParameterError("method", method, f"must be one of {list(METHODS)}")
    return method


def check_budget(max_evaluations: int | None, what: str = "max_evaluations") -> int | None:
    if max_evaluations is not None and (isinstance(max_evaluations, bool)
                                        or int(max_evaluations) != max_evaluations
                                        or max_evaluations < 1):
        raise ParameterError(what, max_evaluations, "must be a whole number >= 1")
    return None if max_evaluations is None else int(max_evaluations)


def check_seed(seed: int | None, what: str = "seed") -> int | None:
    """A seed of numpy's generator: None (fresh entropy) or a whole number >= 0."""
    if seed is not None and (isinstance(seed, bool) or int(seed) != seed or seed < 0):
        raise ParameterError(what, seed, "must be a whole number >= 0")
    return None if seed is None else int(seed)


def default_budget(method: str) -> int:
    return BUDGETS[check_method(method)]


def starting_points(space: SearchSpace, starts: int, seed: int | None,
                    given: Sequence[Sequence[float]] = ()) -> list[np.ndarray]:
    """The given starts (checked against the space), then seeded random ones
    (``space.random_starts``) up to ``starts`` in all."""
    points = [space.check(p) for p in given]
    rng = np.random.default_rng(seed)
    return points + space.random_starts(max(0, starts - len(points)), rng)


def initial_points(space: SearchSpace, method: str, starts: int, seed: int | None,
                   given: Sequence[Sequence[float]] = ()) -> list[np.ndarray]:
    """The starts a method is given: for Nelder-Mead the given ones and seeded random ones up to
    ``starts``; a global method draws its own points in the unit cube (seeded by ``seed``) and
    is given only the user's points, which it evaluates first."""
    if check_method(method) == "nelder-mead":
        return starting_points(space, starts, seed, given)
    return [space.check(p) for p in given]  # auto and the global methods


def nelder_mead(evaluate: Callable[[np.ndarray], float], space: SearchSpace,
                start: Sequence[float], max_evaluations: int = MAX_EVALUATIONS,
                tolerance: float = TOLERANCE) -> StartResult:
    """One bounded Nelder-Mead search from ``start`` (fminsearch's simplex and coefficients)."""
    count = [0]

    def objective(x: np.ndarray) -> float:
        count[0] += 1
        return evaluate(space.clip(x))

    start = np.asarray(start, dtype=float)
    bounds = list(zip(space.low, space.high))
    from scipy import optimize  # deferred, as the methods' libraries below (0.7 s)

    result = optimize.minimize(objective, start, method="Nelder-Mead", bounds=bounds,
                               options={"xatol": tolerance, "fatol": tolerance,
                                        "maxfev": max_evaluations, "maxiter": max_evaluations})
    return StartResult(start, space.clip(result.x), float(result.fun), count[0],
                       bool(result.success))


def polish(evaluate: Callable[[np.ndarray], float], space: SearchSpace, x: np.ndarray,
           cost: float, max_evaluations: int) -> StartResult:
    """Nelder-Mead from ``x``, restarted from its own result (a fresh simplex) while that
    improves the cost by more than the tolerance and runs remain: one simplex collapses in the
    narrow valleys of these costs before it reaches the bottom."""
    start, spent, converged = np.asarray(x, dtype=float), 0, False
    known = {tuple(space.clip(x)): cost}  # each simplex starts at a point already run
    runs = [0]
    best = [cost, x]  # a simplex cut off by the budget can drop its best run (a reflection
    # evaluated just before the expansion that would have exceeded it): keep it here

    def once(point: np.ndarray) -> float:
        key = tuple(point)
        if key in known:
            return known.pop(key)
        runs[0] += 1
        value = evaluate(point)
        if value < best[0]:
            best[:] = [value, np.array(point)]
        return value

    while spent < max_evaluations:
        step = nelder_mead(once, space, x, max_evaluations - spent + 1)
        step.evaluations, runs[0] = runs[0], 0
        spent += step.evaluations
        if best[0] < step.cost:
            step.x, step.cost = best[1], best[0]
        improved = step.cost < cost - TOLERANCE * abs(cost)
        if step.cost < cost:
            x, cost = step.x, step.cost
        known = {tuple(space.clip(x)): cost}
        converged = step.converged
        if not improved:
            break
    return StartResult(start, x, cost, spent, converged, "polish")


@dataclass(frozen=True)
class _Search:
    """One Nelder-Mead search as a picklable task for a worker process."""

    evaluate: Callable[[np.ndarray], float]
    space: SearchSpace
    max_evaluations: int

    def __call__(self, start: np.ndarray) -> StartResult:
        return nelder_mead(self.evaluate, self.space, start, self.max_evaluations)


class _Spent(Exception):
    """The budget of a global search is used up."""


class _Budget:
    """The objective of a global phase: points in the unit cube, at most ``budget`` runs, the
    best point kept (a search cut off by its budget still returns its best)."""

    def __init__(self, evaluate: Callable[[np.ndarray], float], space: SearchSpace,
                 budget: int, pool: Pool | None = None) -> None:
        self.evaluate, self.space, self.budget, self.pool = evaluate, space, budget, pool
        self.count = 0
        self.best_x: np.ndarray | None = None
        self.best_cost = math.inf
        self.seen: list[tuple[float, np.ndarray, np.ndarray]] = []  # (cost, u, x) of each run

    @property
    def left(self) -> int:
        return self.budget - self.count

    def _record(self, x: np.ndarray, cost: float) -> float:
        self.count += 1
        cost = float(cost) if math.isfinite(cost) else math.inf
        self.seen.append((cost, self.space.to_unit(x), x))
        if cost < self.best_cost:
            self.best_x, self.best_cost = x, cost
        return cost

    def __call__(self, u: Sequence[float]) -> float:
        if self.count >= self.budget:
            raise _Spent
        x = self.space.from_unit(u)
        return self._record(x, self.evaluate(x))

    def basins(self, count: int, starts: Sequence[np.ndarray] = (),
               apart: float = BASIN_APART) -> list[tuple[float, np.ndarray]]:
        """(cost, x) of the best point, then of the next best ones at least ``apart`` from
        every point picked (in the unit cube): up to ``count`` distinct basins, best first;
        then each given start that is not one of those points: a start someone chose is always
        refined itself, even next to a picked point (the study's J2 0.08 Hz optimum is on a
        narrow ridge next to the thesis's gains, which a polish from a point 0.1 away misses)."""
        picked: list[tuple[float, np.ndarray, np.ndarray]] = []
        for cost, u, x in sorted(self.seen, key=lambda item: item[0]):
            if all(np.linalg.norm(u - p) >= apart for _, p, _ in picked):
                picked.append((cost, u, x))
                if len(picked) == count:
                    break
        for start in starts:
            u = self.space.to_unit(start)
            cost = next((c for c, v, _ in self.seen if np.allclose(v, u, rtol=0, atol=1e-9)),
                        None)
            if cost is not None and all(np.linalg.norm(u - p) > 1e-9 for _, p, _ in picked):
                picked.append((cost, u, start))
        return [(cost, x) for cost, _, x in picked]

    def many(self, units: Sequence[Sequence[float]]) -> list[float]:
        """Costs of several points (in the pool's workers when there is one), in order."""
        if self.pool is None:
            return [self(u) for u in units]
        if self.count + len(units) > self.budget:
            raise _Spent
        xs = [self.space.from_unit(u) for u in units]
        return [self._record(x, c) for x, c in zip(xs, self.pool.map(self.evaluate, xs))]


def _differential_evolution(budget: _Budget, starts: list[np.ndarray],
                            seed: int | None, tol: float = 0.0) -> bool:
    """scipy's DE (best1bin, dithered mutation, immediate updating) in the unit cube; the
    starts replace the first members of its Latin-hypercube population. It stops when the
    spread of the population's costs is below ``tol`` of their mean (scipy's ``tol``), or
    ``TOLERANCE`` absolute."""
    n = budget.space.size
    members = DE_POPULATION * n
    from scipy import optimize  # deferred, as cma and optuna below: each method loads only
    # its own library (scipy.optimize, cma and optuna take 0.5-3 s each to import)

    init = latin_hypercube(members, n, seed)
    for k, start in enumerate(starts[:members]):
        init[k] = budget.space.to_unit(start)
    found = optimize.differential_evolution(
        budget, [(0.0, 1.0)] * n, rng=np.random.default_rng(seed), init=init,
        maxiter=budget.budget, tol=tol, atol=TOLERANCE, polish=False)
    return bool(found.success)


def _cma(budget: _Budget, starts: list[np.ndarray], seed: int | None) -> bool:
    """CMA-ES in the unit cube with bounds [0, 1]: first from the best given start with a
    local step (``CMA_START_STEP``), then from the cube's centre (step 0.3), restarted with a
    doubled population (IPOP) while the budget lasts; each run stops at a step of 1e-3 (the
    polish takes over from there). The local run is what finds the bottom of Table 6.3's
    0.125 Hz valley (Kp:Ki:Kd ~ 1.2:1:1, e_n falling slowly as the gains grow), which the runs
    from the centre never reach and a Nelder-Mead polish from the start stops short of."""
    import cma  # deferred: see _differential_evolution

    n = budget.space.size
    units = [budget.space.to_unit(s) for s in starts]
    costs = budget.many(units) if units else []  # evaluated, so that they can be polished
    runs = [(units[int(np.argmin(costs))], CMA_START_STEP, False)] if units else []
    rng = np.random.default_rng(seed)
    population = 4 + int(3 * math.log(n))
    converged = False
    while budget.left >= population:
        mean, step, grow = runs.pop(0) if runs else (np.full(n, 0.5), 0.3, True)
        options = {"bounds": [0.0, 1.0], "seed": int(rng.integers(1, 2**31 - 1)),
                   "popsize": population, "maxfevals": budget.left, "verbose": -9,
                   "tolx": 1e-3}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            strategy = cma.CMAEvolutionStrategy(mean, step, options)
            while not strategy.stop():
                points = strategy.ask()
                strategy.tell(points, budget.many(points))
        converged = converged or "maxfevals" not in strategy.stop()
        if grow:
            population *= 2
    return converged


def _tpe(budget: _Budget, starts: list[np.ndarray], seed: int | None) -> bool:
    """Optuna's TPE sampler (multivariate, seeded) over the unit cube, the starts as its first
    trials."""
    import optuna  # deferred: see _differential_evolution

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    names = [f"u{k}" for k in range(budget.space.size)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                             n_startup_trials=TPE_STARTUP)
    study = optuna.create_study(sampler=sampler)
    for start in starts:
        study.enqueue_trial(dict(zip(names, budget.space.to_unit(start))))

    def objective(trial) -> float:
        return budget([trial.suggest_float(name, 0.0, 1.0) for name in names])

    study.optimize(objective, n_trials=budget.left, catch=())
    return True


GLOBAL = {"differential-evolution": _differential_evolution, "cma": _cma, "tpe": _tpe}


# ------------------------------------------------------------------------------------ auto

AUTO_SAMPLE = 32        # Sobol points of each search's global phase (unit cube)
AUTO_STEP = 0.1         # edge of the local search's first simplex (unit cube)
AUTO_SEARCH_RUNS = 600  # at most this many runs per search (sample and local search)
AUTO_AGREE = 3          # enough: this many searches within AUTO_STOP of the best cost
AGREEMENT = 0.01        # "within 1 % of the best cost" ...
# ... or within 1e-6 of e_n where the optimum is ~0 (J3 at 0.08 Hz: 1e-21 and 1e-9 agree);
# callers give it in their cost's units (``floor``)
AGREEMENT_FLOOR_E_N = 1e-6
AUTO_STOP = AGREEMENT   # auto stops when AUTO_AGREE searches are this close (relative) ...
AUTO_STOP_FLOOR = 0.1   # ... or this share of ``floor`` close (absolute: 1e-7 of e_n)
AUTO_GLOBAL_EVERY = 3   # every third search of auto is differential evolution (``_Global``)
AUTO_DE_TOL = 0.01      # ... which stops once its population's costs are within 1 % of their
# mean: collapsed into one basin (the optimiser suite: the same 164/170, 6.6 % fewer runs; at
# 3 %, 163/170)
# costs from here up are penalties of infeasible runs (core.response.penalised, --require):
# searches that end there never agree, however close their penalties are
INFEASIBLE = 1e9
AUTO_XTOL = 1e-4        # local search: simplex size (unit cube) ...
AUTO_FTOL = 1e-6        # ... and spread of its costs (relative) at convergence
AUTO_POLISH = 600       # at most this many runs polish the best search's point (``polish``)
# ``lean`` auto, where a run is expensive (through the graph, on hardware): searches of at
# most 100 runs and a polish of 50 (the optimiser suite: 158/170 within 1 % in a median of
# 450 runs, against 164/170 in 1,803; Optuna's TPE in the same shape: docs/optimisation.md)
AUTO_LEAN_RUNS = 100
AUTO_LEAN_POLISH = 50


def agreement(results: Sequence[StartResult], floor: float = 0.0) -> str:
    """``k/n``: of a search's independent searches (auto's searches; else Nelder-Mead's starts
    or a global method's polishes), how many are within ``AGREEMENT`` of the best cost (or
    within ``floor`` of it, an absolute tolerance in the cost's units)."""
    phases = {r.phase for r in results}
    chosen = [r.cost for r in results
              if (r.phase == "search" if "search" in phases else r.phase != "global")]
    return f"{agreement_count(chosen, floor=floor)}/{len(chosen)}"


def agreement_count(costs: Sequence[float], tolerance: float = AGREEMENT,
                    floor: float = 0.0) -> int:
    """How many of ``costs`` are within ``tolerance`` (relative) or ``floor`` (absolute) of
    the lowest one; an infeasible run's penalty (>= ``INFEASIBLE``) agrees with nothing."""
    finite = [c for c in costs if math.isfinite(c) and c < INFEASIBLE]
    if not finite:
        return 0
    best = min(finite)
    return sum(c <= best + max(tolerance * abs(best), floor) + 1e-300 for c in finite)


class _Counted:
    """The objective of one auto search, in the unit cube: counts runs, stops at ``runs``
    (``_Spent``) and keeps the best point."""

    def __init__(self, evaluate: Callable[[np.ndarray], float], space: SearchSpace,
                 runs: int) -> None:
        self.evaluate, self.space, self.runs = evaluate, space, runs
        self.count = 0
        self.best_u: np.ndarray | None = None
        self.best_cost = math.inf

    def __call__(self, u: np.ndarray) -> float:
        if self.count >= self.runs:
            raise _Spent
        self.count += 1
        cost = float(self.evaluate(self.space.from_unit(u)))
        cost = cost if math.isfinite(cost) else math.inf
        if cost < self.best_cost:
            self.best_u, self.best_cost = np.array(u, dtype=float), cost
        return cost


def simplex_search(f: Callable[[np.ndarray], float], u0: np.ndarray, step: float,
                   xatol: float = AUTO_XTOL, ftol: float = AUTO_FTOL
                   ) -> tuple[np.ndarray, float, bool]:
    """Nelder-Mead (reflection 1, expansion 2, contraction 1/2, shrink 1/2: scipy's steps and
    order) in the unit cube, points clipped to it, where scipy's bounded Nelder-Mead works in
    the gains. Returns (best vertex, its cost, converged); a budget stop (``_Spent``)
    propagates to the caller, which keeps the best run."""
    n = len(u0)
    sim = [np.clip(np.asarray(u0, dtype=float), 0.0, 1.0)]
    for i in range(n):
        v = sim[0].copy()
        v[i] = v[i] + step if v[i] + step <= 1.0 else v[i] - step
        sim.append(v)
    fsim = [f(v) for v in sim]
    while True:
        order = np.argsort(fsim, kind="stable")
        sim, fsim = [sim[k] for k in order], [fsim[k] for k in order]
        size = max(float(np.max(np.abs(v - sim[0]))) for v in sim[1:])
        spread = max(abs(c - fsim[0]) for c in fsim[1:])
        if size <= xatol and spread <= ftol * abs(fsim[0]) + 1e-300:
            return sim[0], fsim[0], True
        if size <= 1e-12:  # collapsed: at a zero optimum the relative spread never gets there
            return sim[0], fsim[0], True
        xbar = np.mean(sim[:-1], axis=0)
        xr = np.clip(2.0 * xbar - sim[-1], 0.0, 1.0)
        fxr = f(xr)
        if fxr < fsim[0]:
            xe = np.clip(3.0 * xbar - 2.0 * sim[-1], 0.0, 1.0)
            fxe = f(xe)
            sim[-1], fsim[-1] = (xe, fxe) if fxe < fxr else (xr, fxr)
        elif fxr < fsim[-2]:
            sim[-1], fsim[-1] = xr, fxr
        else:
            if fxr < fsim[-1]:
                xc = np.clip(1.5 * xbar - 0.5 * sim[-1], 0.0, 1.0)
                fxc = f(xc)
                accept = fxc <= fxr
            else:
                xc = np.clip(0.5 * xbar + 0.5 * sim[-1], 0.0, 1.0)
                fxc = f(xc)
                accept = fxc < fsim[-1]
            if accept:
                sim[-1], fsim[-1] = xc, fxc
            else:
                for j in range(1, n + 1):
                    sim[j] = sim[0] + 0.5 * (sim[j] - sim[0])
                    fsim[j] = f(sim[j])


@dataclass(frozen=True)
class _Global:
    """An independent search of ``auto`` by another method: differential evolution over the
    unit cube (``_differential_evolution``, seeded, at most ``runs``, unpolished; it stops
    early once its population has collapsed, ``AUTO_DE_TOL``). Its basins
    are not Nelder-Mead's, so when Nelder-Mead searches agree on a basin that is not the best,
    it is the search that disagrees (PID J2 0.125 Hz x 5, inverse-PID J3 0.5 Hz x 2)."""

    seed: int

    def search(self, evaluate: Callable[[np.ndarray], float], space: SearchSpace,
               runs: int) -> StartResult:
        budget = _Budget(evaluate, space, runs)
        try:
            converged = _differential_evolution(budget, [], self.seed, AUTO_DE_TOL)
        except _Spent:
            converged = False
        x = budget.best_x if budget.best_x is not None else space.from_unit(
            np.full(space.size, 0.5))
        return StartResult(x, x, budget.best_cost, budget.count, converged, "search")


@dataclass(frozen=True)
class _AutoSearch:
    """One independent search of ``auto`` (a picklable task): a global phase - a scrambled
    Sobol sample of the unit cube (seeded), or the given starts - then Nelder-Mead in the
    unit cube (``log0``: decades of each gain, and exact zeros) from its best point, restarted
    with a fresh simplex from its own result while that improves."""

    evaluate: Callable[[np.ndarray], float]
    space: SearchSpace
    sample: int = AUTO_SAMPLE
    step: float = AUTO_STEP

    def __call__(self, item: tuple[Any, int]) -> StartResult:
        seed, runs = item  # a SeedSequence, the given starts (a tuple of vectors), or _Global
        if isinstance(seed, _Global):
            return seed.search(self.evaluate, self.space, runs)
        f = _Counted(self.evaluate, self.space, runs)
        if isinstance(seed, np.random.SeedSequence):
            units = list(sobol(self.sample, self.space.size, seed))
        else:
            units = [self.space.to_unit(s) for s in seed]
        converged, origin = False, None
        try:
            for u in units:
                f(u)
            origin = f.best_u
            cost, step = f.best_cost, self.step
            while True:
                _, found, converged = simplex_search(f, f.best_u, step)
                if not found < cost - TOLERANCE * abs(cost):
                    break
                cost, step = found, 0.5 * step
        except _Spent:
            pass
        if f.best_u is None:  # not even one run
            u = np.full(self.space.size, 0.5)
            return StartResult(self.space.from_unit(u), self.space.from_unit(u), math.inf,
                               f.count, False, "search")
        return StartResult(self.space.from_unit(origin if origin is not None else f.best_u),
                           self.space.from_unit(f.best_u), f.best_cost, f.count, converged,
                           "search")


def _is_global(n: int) -> bool:
    """Whether ``auto``'s search number ``n`` is differential evolution (``_Global``)."""
    return n % AUTO_GLOBAL_EVERY == AUTO_GLOBAL_EVERY - 1


def _search_item(n: int, given: list, seed: int | None) -> Any:
    """What ``auto``'s search number ``n`` is: every ``AUTO_GLOBAL_EVERY``-th one differential
    evolution (seeded by spawn key 1000 + n), the others Nelder-Mead searches - the given
    starts first, then Sobol samples seeded by spawn keys 0, 1, 2, ... in their order."""
    if _is_global(n):
        state = np.random.SeedSequence(seed, spawn_key=(1000 + n,)).generate_state(1)[0]
        return _Global(int(state % 2**31))
    local = n - n // AUTO_GLOBAL_EVERY  # Nelder-Mead searches before this one
    if local < len(given):
        return given[local]
    return np.random.SeedSequence(seed, spawn_key=(local - len(given),))


def _auto(evaluate: Callable[[np.ndarray], float], space: SearchSpace,
          starts: Sequence[np.ndarray], budget_runs: int, seed: int | None,
          done: Callable[[StartResult], None], pool: Pool | None,
          floor: float = 0.0, lean: bool = False) -> str | None:
    """``auto``: independent searches (``_AutoSearch``; the given starts are the first, then
    seeded ones), one after the other, until ``AUTO_AGREE`` of them are within ``AGREEMENT``
    (or ``floor``) of the best cost, or the budget is spent; returns a warning when the budget
    ran out first. Then the best point is polished in the gains.

    Each search has the same share of runs and is the same whenever it runs, so over a
    ``pool`` the next searches run side by side ahead of the verdict (the first
    ``AUTO_AGREE`` together, then as many as the pool has workers), and those after the one
    that reached agreement are dropped: the result does not depend on the pool. Stopping at
    the first agreeing search, not at the end of a round of four, saved 16 % of the
    optimiser suite's runs with the same results (docs)."""
    task = _AutoSearch(evaluate, space)
    costs: list[float] = []
    best: StartResult | None = None
    spent = 0
    polish_runs = AUTO_LEAN_POLISH if lean else AUTO_POLISH
    rounds = budget_runs - min(polish_runs, budget_runs // 8)  # the rest: the final polish
    # below one search's sample: one search of them all
    share = min(AUTO_LEAN_RUNS if lean else AUTO_SEARCH_RUNS, rounds)
    given = [tuple(map(tuple, starts))] if len(starts) else []
    ahead = max(1, int(pool.workers)) if pool is not None else 1
    # over a pool, the first AUTO_AGREE searches (always needed, when the budget pays for
    # them) start together, differential evolution (the longest) first, so that two workers
    # finish them in its time (the Nelder-Mead searches on the other); counted in their order
    first = AUTO_AGREE if ahead > 1 and rounds >= AUTO_AGREE * share else 0
    order = sorted(range(first), key=lambda n: not _is_global(n))
    index = 0  # searches launched
    agreed = False
    while not agreed:
        together = index == 0 and first  # the first batch
        numbers = (order + list(range(first, ahead)) if together
                   else list(range(index, index + ahead)))
        batch = [_search_item(n, given, seed) for n in numbers]
        index += len(batch)
        mapped = (pool.map(task, [(item, share) for item in batch]) if pool and ahead > 1
                  else map(task, [(item, share) for item in batch]))
        if together:  # counted in the searches' order (so reported only when the longest
            # of them, differential evolution, is done)
            mapped = [result for _, result in sorted(zip(numbers, mapped), key=lambda p: p[0])]
        for result in mapped:
            if costs and spent + share > rounds:
                break  # the budget cannot pay for this search: it is dropped
            spent += result.evaluations
            costs.append(result.cost)
            best = result if best is None or result.cost < best.cost else best
            done(result)
            agreed = agreement_count(costs, AUTO_STOP, AUTO_STOP_FLOOR * floor) >= AUTO_AGREE
            if agreed:
                break
        if not agreed and spent + share > rounds:
            break
    warning = None
    if not agreed:
        warning = (f"auto: only {agreement_count(costs, floor=floor)}/{len(costs)} searches "
                   f"within {AGREEMENT:.0%} of the best cost when the budget ({budget_runs} "
                   "runs) ran out")
    runs = min(polish_runs, budget_runs - spent)
    if best is not None and runs > space.size + 1 and math.isfinite(best.cost):
        # the bottom of the best basin, in the gains themselves (fminsearch's simplex, 5 % of
        # each value): the unit cube's simplex stops short in the long valleys at low
        # frequencies (J1 0.05 Hz: +0.4-0.9 % before this polish)
        done(polish(evaluate, space, best.x, best.cost, runs))
    return warning


def optimise(evaluate: Callable[[np.ndarray], float], space: SearchSpace,
             starts: Sequence[np.ndarray], method: str = "nelder-mead",
             max_evaluations: int | None = None, seed: int | None = None,
             on_start: Callable[[StartResult], None] | None = None,
             pool: Pool | None = None, floor: float = 0.0,
             lean: bool = False) -> OptimiseResult:
    """The best point of ``space`` for ``evaluate``.

    ``nelder-mead``: a search from every start, ``max_evaluations`` each (fminsearch's 600 by
    default); with a ``pool`` the starts run in parallel (``evaluate`` must then be picklable,
    e.g. a ``RunCost`` adapter) with the same results. Global methods: one search of
    ``max_evaluations`` runs in all (``BUDGETS[method]`` by default), seeded by ``seed`` and the
    ``starts``, then polished; a pool evaluates CMA-ES's generations in parallel.
    ``floor``: costs this close (absolute, the cost's units) agree, whatever 1 % of them is
    (``AGREEMENT_FLOOR_E_N``; ``core.simulate.agreement_floor`` gives it for a run's cost).
    ``lean`` (``auto`` only): runs are expensive, so shorter searches (``AUTO_LEAN_RUNS``) and
    polish (``AUTO_LEAN_POLISH``), the same agreement; the graph backend and a foreign
    controller's tuning use it.
    """
    check_method(method)
    budget_runs = check_budget(max_evaluations) or default_budget(method)
    starts = [space.check(s) for s in starts]
    began = time.perf_counter()
    results: list[StartResult] = []

    def done(result: StartResult) -> None:
        results.append(result)
        if on_start:
            on_start(result)

    warning = None
    if method == "auto":
        warning = _auto(evaluate, space, starts, budget_runs, seed, done, pool, floor, lean)
    elif method == "nelder-mead":
        if not starts:
            raise ParameterError("starts", 0, "nelder-mead needs at least one start")
        search = _Search(evaluate, space, budget_runs)
        for result in (pool.map(search, starts) if pool else map(search, starts)):
            done(result)
    else:
        polish_runs = max(1, min(MAX_EVALUATIONS, int(POLISH_SHARE * budget_runs)))
        budget = _Budget(evaluate, space, max(1, budget_runs - polish_runs),
                         pool if method == "cma" else None)
        try:
            converged = GLOBAL[method](budget, starts, seed)
        except _Spent:
            converged = False
        origin = starts[0] if starts else space.from_unit(np.full(space.size, 0.5))
        done(StartResult(origin, budget.best_x, budget.best_cost, budget.count, converged,
                         "global"))
        basins = budget.basins(POLISHED, starts)
        for k, (cost, x) in enumerate(basins):
            spent = sum(r.evaluations for r in results)
            done(polish(evaluate, space, x, cost, (budget_runs - spent) // (len(basins) - k)))
    best = min(results, key=lambda r: r.cost)
    return OptimiseResult(best.x, best.cost, sum(r.evaluations for r in results),
                          time.perf_counter() - began, results, method=method,
                          agreement=agreement(results, floor), warning=warning)
