"""The optimiser's own benchmark: every method, seeds 1-5, on configurations of every
controller (pid, sliding-mode, inverse-pid), cost (J1, J2, J3), frequencies 0.02-1 Hz, 1-5
cycles and step references; each result against the configuration's best-known optimum
(``optimiser_best_known.json``, established once by ``--establish``: see its ``how``).

    .venv/bin/python benchmarks/optimiser_suite.py                 # auto, seeds 1-5
    .venv/bin/python benchmarks/optimiser_suite.py --methods auto,nelder-mead,cma
    .venv/bin/python benchmarks/optimiser_suite.py --lean          # auto as through the graph
    .venv/bin/python benchmarks/optimiser_suite.py --establish     # the best-known table

A result passes when its e_n is within 1 % of the best known (1e-6 absolute where that is
~0). The report, per method: configurations where every seed passed, the worst excess over
the best known, the median runs of a search. Exit status 1 if the first method fails on any
configuration. Every search runs whole in one worker (``--workers``, default 1: the machine is
shared), with the same results whatever the number of workers.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sma_nodes.core import controllers
from sma_nodes.core.optimise import (
    AGREEMENT_FLOOR_E_N,
    METHODS,
    initial_points,
    optimise,
    polish,
)
from sma_nodes.core.reference import SquareWave, Step
from sma_nodes.core.simulate import RunConfig, RunCost, agreement_floor
from sma_nodes.engine.parallel import RunPool

HERE = Path(__file__).resolve().parent
BEST_KNOWN = HERE / "optimiser_best_known.json"
TOLERANCE = 0.01   # within 1 % of the best known ...
ABSOLUTE = AGREEMENT_FLOOR_E_N  # ... or within 1e-6 (e_n) where the best known is ~0
SEEDS = (1, 2, 3, 4, 5)


@dataclass(frozen=True)
class Case:
    """One configuration: a controller, a cost and a reference (square wave or step)."""

    controller: str
    cost: str
    frequency: float | None  # None: a step of ``duration`` seconds
    cycles: int = 2
    duration: float = 10.0

    @property
    def name(self) -> str:
        where = (f"step {self.duration:g} s" if self.frequency is None
                 else f"{self.frequency:g} Hz x{self.cycles}")
        return f"{self.controller} {self.cost} {where}"

    def config(self) -> RunConfig:
        reference = (Step(self.duration) if self.frequency is None
                     else SquareWave(self.frequency, self.cycles))
        return RunConfig(reference, controllers.default_params(self.controller))

    def objective(self) -> tuple[RunCost, float]:
        """The cost the optimisers minimise, and the factor that makes it e_n."""
        config = self.config()
        raw, normal = RunCost(config, self.cost), RunCost(config, self.cost, normalized=True)
        probe = np.array([d.starts_high for d in config.space().dimensions]) / 2
        return raw, normal(probe) / raw(probe)


# the 18 configurations of issue 26 (pid, J1/J2/J3 x 0.05/0.25/0.5 Hz x 2 and 3 cycles), then
# the rest of the range: frequencies 0.02-1 Hz, 1-5 cycles, steps, the other controllers
CASES = (
    [Case("pid", c, f, n) for c in ("j1", "j2", "j3") for f in (0.05, 0.25, 0.5)
     for n in (2, 3)]
    + [Case("pid", "j1", 0.02, 1), Case("pid", "j2", 0.125, 5), Case("pid", "j3", 1.0, 5),
       Case("pid", "j3", 0.08, 4), Case("pid", "j1", None, duration=10.0),
       Case("pid", "j1", None, duration=30.0)]
    + [Case("sliding-mode", "j1", 0.25, 2), Case("sliding-mode", "j2", 0.05, 1),
       Case("sliding-mode", "j3", 0.5, 3), Case("sliding-mode", "j3", 1.0, 2),
       Case("sliding-mode", "j1", None, duration=10.0)]
    + [Case("inverse-pid", "j1", 0.25, 2), Case("inverse-pid", "j2", 0.125, 2),
       Case("inverse-pid", "j3", 0.5, 2), Case("inverse-pid", "j1", 0.02, 1),
       Case("inverse-pid", "j1", None, duration=10.0)]
)


@dataclass(frozen=True)
class Search:
    """One (case, method, seed) search with the method's defaults (picklable)."""

    budget: int | None = None
    lean: bool = False  # auto's lean searches (core.optimise.optimise), as through the graph

    def __call__(self, item: tuple[int, str, int]) -> dict:
        index, method, seed = item
        case = CASES[index]
        raw, scale = case.objective()
        space = case.config().space()
        began = time.perf_counter()
        result = optimise(raw, space, initial_points(space, method, 8, seed), method=method,
                          max_evaluations=self.budget, seed=seed,
                          floor=agreement_floor(case.config(), case.cost),
                          lean=self.lean and method == "auto")
        return {"case": index, "method": method, "seed": seed, "e_n": result.cost * scale,
                "cost": result.cost, "x": result.x.tolist(), "runs": result.evaluations,
                "agreement": result.agreement, "warning": result.warning,
                "searches": [[s.phase, s.cost * scale, s.evaluations] for s in result.starts],
                "wall_s": time.perf_counter() - began}


def passes(e_n: float, best: float) -> bool:
    return e_n <= best * (1.0 + TOLERANCE) or e_n <= best + ABSOLUTE


def excess(e_n: float, best: float) -> float:
    """Relative excess over the best known (0 where within the absolute tolerance)."""
    if e_n <= best + ABSOLUTE:
        return max(0.0, (e_n - best) / best) if best > ABSOLUTE else 0.0
    return (e_n - best) / best if best > 0 else math.inf


def load_best() -> dict:
    if not BEST_KNOWN.exists():
        return {}
    return {c["name"]: c for c in json.loads(BEST_KNOWN.read_text())["cases"]}


def run_suite(methods, seeds=SEEDS, workers: int = 1, cases=None, report=print,
              lean: bool = False) -> dict:
    best = load_best()
    indices = [k for k, c in enumerate(CASES) if cases is None or c.name in cases]
    missing = [CASES[k].name for k in indices if CASES[k].name not in best]
    if missing:
        raise SystemExit(f"no best-known optimum for {missing}: run --establish first")
    items = [(k, m, s) for m in methods for k in indices for s in seeds]
    began = time.perf_counter()
    with RunPool(workers) as pool:
        results = list(pool.map(Search(lean=lean), items))
    summary = {"methods": {}, "results": results, "wall_s": time.perf_counter() - began,
               "lean": lean}
    for method in methods:
        mine = [r for r in results if r["method"] == method]
        failed = sorted({CASES[r["case"]].name for r in mine
                         if not passes(r["e_n"], best[CASES[r["case"]].name]["e_n"])})
        worst = max(mine, key=lambda r: excess(r["e_n"], best[CASES[r["case"]].name]["e_n"]))
        summary["methods"][method] = {
            "within": len(indices) - len(failed), "configurations": len(indices),
            "worst_excess": excess(worst["e_n"], best[CASES[worst["case"]].name]["e_n"]),
            "worst": f"{CASES[worst['case']].name} seed {worst['seed']}",
            "median_runs": float(np.median([r["runs"] for r in mine])),
            "max_runs": int(max(r["runs"] for r in mine)),
            "warnings": sum(r["warning"] is not None for r in mine),
            "failed": failed}
    report(f"{'method':24s}{'within 1 %':>12s}{'worst excess':>14s}{'median runs':>13s}"
           f"{'max runs':>10s}  worst at")
    for method, m in summary["methods"].items():
        report(f"{method:24s}{m['within']:>6d}/{m['configurations']:<5d}"
               f"{100 * m['worst_excess']:>13.2f}%{m['median_runs']:>13.0f}{m['max_runs']:>10d}"
               f"  {m['worst']}")
    return summary


# ------------------------------------------------------------------------ the best known

# seeds (none of the suite's 1-5) and budget (None: the method's default) of each method's
# searches; coarser than "large" for lack of time on a 2-core machine shared with two other
# jobs (load average 6-10 while it ran): one worker, about 10 CPU-minutes
ESTABLISH = {"nelder-mead": (range(11, 12), None), "auto": (range(11, 13), None),
             "differential-evolution": (range(11, 12), 2000), "cma": (range(11, 12), 2000),
             "tpe": (range(11, 12), 200)}


def establish(workers: int = 1, report=print, cases=None) -> dict:
    """The best-known optimum of every case: every method (``ESTABLISH``: seeds and budgets),
    the best of all then polished by restarted Nelder-Mead (``core.optimise.polish``)."""
    indices = [k for k, c in enumerate(CASES) if cases is None or c.name in cases]
    items = [(k, m, s, b) for m, (seeds, b) in ESTABLISH.items() for k in indices
             for s in seeds]
    began = time.perf_counter()
    with RunPool(workers) as pool:
        found = list(pool.map(_establish_one, items))
        best = list(pool.map(_polish_best, [(k, [f for f in found if f["case"] == k])
                                            for k in indices]))
    for entry in best:
        report(f"  {entry['name']:32s} e_n {entry['e_n']:.8g} at "
               f"{[round(v, 5) for v in entry['x']]} ({entry['found_by']})")
    return {"how": (
        "For every case: "
        + "; ".join(f"{m} seeds {s.start}-{s.stop - 1}, budget "
                    f"{b if b else 'default'}" for m, (s, b) in ESTABLISH.items())
        + "; the lowest cost of all, polished by core.optimise.polish (restarted bounded "
        "Nelder-Mead, 2,000 runs). 'found_by' names the searches within 1e-9 of the "
        "best before the polish."),
        "wall_s": time.perf_counter() - began, "cases": best}


def _establish_one(item) -> dict:
    index, method, seed, budget = item
    result = Search(budget)((index, method, seed))
    return result


def _polish_best(item) -> dict:
    index, found = item
    case = CASES[index]
    raw, scale = case.objective()
    space = case.config().space()
    top = min(found, key=lambda f: f["cost"])
    polished = polish(raw, space, np.array(top["x"]), top["cost"], 2000)
    x, cost = (polished.x, polished.cost) if polished.cost < top["cost"] else (
        np.array(top["x"]), top["cost"])
    by = sorted({f"{f['method']} {f['seed']}" for f in found
                 if f["cost"] <= top["cost"] * (1 + 1e-9)})
    per_method = {m: min(f["cost"] for f in found if f["method"] == m) * scale
                  for m in ESTABLISH}
    return {"name": case.name, "controller": case.controller, "cost": case.cost,
            "frequency": case.frequency, "cycles": case.cycles if case.frequency else None,
            "duration": case.duration if case.frequency is None else None,
            "e_n": float(cost * scale), "raw_cost": float(cost), "x": [float(v) for v in x],
            "parameters": list(space.names), "found_by": by[:6],
            "best_per_method": per_method, "polish_gain": float(top["cost"] - cost)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="auto",
                        help=f"comma-separated, of {', '.join(METHODS)}")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 1..N")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--case", action="append", help="only this case (its name; repeatable)")
    parser.add_argument("--establish", action="store_true",
                        help="search the best-known optimum of every case; write the table")
    parser.add_argument("--lean", action="store_true",
                        help="auto's lean searches (the default through the graph)")
    parser.add_argument("--out", help="write the results as JSON here")
    args = parser.parse_args(argv)
    if args.establish:
        table = establish(args.workers, cases=args.case)
        target = Path(args.out) if args.out else BEST_KNOWN
        target.write_text(json.dumps(table, indent=1) + "\n")
        print(f"best-known table: {target} ({table['wall_s']:.0f} s)")
        return 0
    methods = [m.strip() for m in args.methods.split(",")]
    summary = run_suite(methods, tuple(range(1, args.seeds + 1)), args.workers, args.case,
                        lean=args.lean)
    print(f"{len(summary['results'])} searches in {summary['wall_s']:.0f} s")
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    return 0 if not summary["methods"][methods[0]]["failed"] else 1


if __name__ == "__main__":
    sys.exit(main())
