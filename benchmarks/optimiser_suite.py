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


def score(results: list[dict], methods, indices, best: dict, report=print) -> dict:
    """Per method against the best-known table: configurations where every seed passed, the
    worst excess, the runs; printed as the suite's table."""
    table = {}
    for method in methods:
        mine = [r for r in results if r["method"] == method]
        failed = sorted({CASES[r["case"]].name for r in mine
                         if not passes(r["e_n"], best[CASES[r["case"]].name]["e_n"])})
        def known(r: dict) -> float:
            return best[CASES[r["case"]].name]["e_n"]

        # the excess only where the best known is above the absolute tolerance (of an
        # optimum of ~0, 1e-33 against 1e-9 is no excess worth a ratio): there the worst e_n
        relative = [r for r in mine if known(r) > ABSOLUTE] or mine
        near_zero = [r["e_n"] for r in mine if known(r) <= ABSOLUTE]
        worst = max(relative, key=lambda r: excess(r["e_n"], known(r)))
        table[method] = {
            "within": len(indices) - len(failed), "configurations": len(indices),
            "searches_within": sum(passes(r["e_n"], known(r)) for r in mine),
            "searches": len(mine),
            "worst_excess": excess(worst["e_n"], known(worst)),
            "worst": f"{CASES[worst['case']].name} seed {worst['seed']}",
            "worst_e_n_near_zero": max(near_zero) if near_zero else None,
            "median_runs": float(np.median([r["runs"] for r in mine])),
            "max_runs": int(max(r["runs"] for r in mine)),
            "warnings": sum(r["warning"] is not None for r in mine),
            "failed": failed}
    report(f"{'method':24s}{'configs':>9s}{'searches':>10s}{'worst excess':>14s}"
           f"{'e_n at ~0':>11s}{'median runs':>13s}{'max runs':>10s}  worst at")
    for method, m in table.items():
        zero = m["worst_e_n_near_zero"]
        report(f"{method:24s}{m['within']:>4d}/{m['configurations']:<4d}"
               f"{m['searches_within']:>5d}/{m['searches']:<4d}{100 * m['worst_excess']:>13.2f}%"
               f"{(f'{zero:.1g}' if zero is not None else '-'):>11s}"
               f"{m['median_runs']:>13.0f}{m['max_runs']:>10d}  {m['worst']}")
    return table


def run_suite(methods, seeds=SEEDS, workers: int = 1, cases=None, report=print,
              lean: bool = False, budget: int | None = None) -> dict:
    best = load_best()
    indices = [k for k, c in enumerate(CASES) if cases is None or c.name in cases]
    missing = [CASES[k].name for k in indices if CASES[k].name not in best]
    if missing:
        raise SystemExit(f"no best-known optimum for {missing}: run --establish first")
    items = [(k, m, s) for m in methods for k in indices for s in seeds]
    began = time.perf_counter()
    with RunPool(workers) as pool:
        results = list(pool.map(Search(budget, lean=lean), items))
    summary = {"methods": {}, "results": results, "wall_s": time.perf_counter() - began,
               "lean": lean, "budget": budget}
    summary["methods"] = score(results, methods, indices, best, report)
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
    x, cost = _polished(raw, space, np.array(top["x"]), top["cost"])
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


TIGHTENED = " Tightened by the suite's own searches ("


def tighten(files, workers: int = 1, report=print) -> dict:
    """The best-known table made stricter by searches already run (the suite's results in
    ``files``, every method and seed): where one of them found a lower cost than the table's,
    it is polished (``core.optimise.polish``, 2,000 runs) and becomes the entry. The table
    must never be beaten by a search we have run: a best known that is not the best makes
    the suite pass where the optimiser does not."""
    table = json.loads(BEST_KNOWN.read_text())
    names = [c.name for c in CASES]
    found: dict[int, list[dict]] = {}
    for file in files:
        for r in json.loads(Path(file).read_text())["results"]:
            found.setdefault(r["case"], []).append({**r, "source": Path(file).name})
    items = []
    for k, entry in enumerate(table["cases"]):
        index = names.index(entry["name"])
        # lower by more than rounding (1e-9 relative): a result at the same optimum is no
        # better, and its entry keeps who found it first
        lower = [r for r in found.get(index, [])
                 if r["cost"] < entry["raw_cost"] - 1e-9 * abs(entry["raw_cost"])]
        if lower:
            items.append((k, index, min(lower, key=lambda r: r["cost"])))
    with RunPool(workers) as pool:
        polished = list(pool.map(_polish_found, [(index, top) for _, index, top in items]))
    for (k, _, top), (x, cost, scale) in zip(items, polished):
        entry = table["cases"][k]
        if not cost < entry["raw_cost"]:  # its point, run again, is not lower after all
            continue
        report(f"  {entry['name']:32s} e_n {entry['e_n']:.8g} -> {cost * scale:.8g} "
               f"({top['method']} {top['seed']}, {top['source']})")
        entry.update({"e_n": float(cost * scale), "raw_cost": float(cost),
                      "x": [float(v) for v in x],
                      "found_by": [f"{top['method']} {top['seed']} ({top['source']})"],
                      "polish_gain": float(top["cost"] - cost)})
    how, _, before = table["how"].partition(TIGHTENED)
    sources = sorted({Path(f).name for f in files}
                     | set(filter(None, before.split(")")[0].split(", "))))
    table["how"] = (how + TIGHTENED + ", ".join(sources) + "): where one found a lower cost, "
                    "it was polished the same way and replaced the entry.")
    return table


def _polish_found(item) -> tuple[list[float], float, float]:
    """A recorded search's point, run again (its cost as today's model gives it, not as the
    file says) and polished: (point, raw cost, the factor that makes it e_n)."""
    index, top = item
    case = CASES[index]
    raw, scale = case.objective()
    x = np.array(top["x"])
    x, cost = _polished(raw, case.config().space(), x, raw(x))
    return x.tolist(), cost, scale


def _polished(raw, space, x: np.ndarray, cost: float) -> tuple[np.ndarray, float]:
    """``x`` (of cost ``cost``) polished by restarted Nelder-Mead (2,000 runs), or ``x``
    itself where the polish found nothing lower."""
    polished = polish(raw, space, x, cost, 2000)
    return (polished.x, polished.cost) if polished.cost < cost else (x, cost)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="auto",
                        help=f"comma-separated, of {', '.join(METHODS)}")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 1..N")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--case", action="append", help="only this case (its name; repeatable)")
    parser.add_argument("--establish", action="store_true",
                        help="search the best-known optimum of every case; write the table")
    parser.add_argument("--tighten", nargs="+", metavar="RESULTS",
                        help="make the best-known table stricter with these results (JSON "
                        "of earlier suite runs); rewrite it")
    parser.add_argument("--lean", action="store_true",
                        help="auto's lean searches (the default through the graph)")
    parser.add_argument("--budget", type=int,
                        help="runs of each search (default: each method's own)")
    parser.add_argument("--score", metavar="RESULTS",
                        help="no search: the table of these results (JSON of an earlier run) "
                        "against today's best-known table")
    parser.add_argument("--out", help="write the results as JSON here")
    args = parser.parse_args(argv)
    if args.establish:
        table = establish(args.workers, cases=args.case)
        target = Path(args.out) if args.out else BEST_KNOWN
        target.write_text(json.dumps(table, indent=1) + "\n")
        print(f"best-known table: {target} ({table['wall_s']:.0f} s)")
        return 0
    if args.tighten:
        table = tighten(args.tighten, args.workers)
        BEST_KNOWN.write_text(json.dumps(table, indent=1) + "\n")
        print(f"best-known table: {BEST_KNOWN}")
        return 0
    if args.score:
        results = json.loads(Path(args.score).read_text())["results"]
        methods = list(dict.fromkeys(r["method"] for r in results))
        indices = sorted({r["case"] for r in results})
        table = score(results, methods, indices, load_best())
        return 0 if not table[methods[0]]["failed"] else 1
    methods = [m.strip() for m in args.methods.split(",")]
    summary = run_suite(methods, tuple(range(1, args.seeds + 1)), args.workers, args.case,
                        lean=args.lean, budget=args.budget)
    print(f"{len(summary['results'])} searches in {summary['wall_s']:.0f} s")
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    return 0 if not summary["methods"][methods[0]]["failed"] else 1


if __name__ == "__main__":
    sys.exit(main())
