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

"""What the commands do, below the CLI (which only parses and prints): one run (in process or
through the graph) with its CSV and bag sinks, a bag's evaluation, an optimisation with its
summary next to the thesis's row, the main job (optimise, verify through the graph with a bag,
evaluate the bag), a comparison of methods, the study, robust tuning and identification. Each
checks what it will write before any work, and returns plain data (JSON-able summaries, report
lines)."""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from sma_nodes.app.identify import IdentifyRun, run_identify
from sma_nodes.app.optimise import (
    OptimiseSettings,
    best_params,
    run_comparison,
    run_optimisation,
    tune_external,
)
from sma_nodes.app.reports import plot_comparison, plot_robust, write_report
from sma_nodes.app.robust import (
    Population,
    RobustResult,
    RobustSettings,
    load_population,
    robust_study,
)
from sma_nodes.app.study import run_study
from sma_nodes.bags.evaluate import evaluate_bag
from sma_nodes.bags.writer import BagWriter
from sma_nodes.core import RunConfig, Step, simulate
from sma_nodes.core import controllers as registry
from sma_nodes.core.controllers.pid import Gains
from sma_nodes.core.identify import Noise, parse_fit
from sma_nodes.core.optimise import check_budget, check_method, check_seed
from sma_nodes.core.thesis import thesis_row as _thesis_row
from sma_nodes.core.wirefile import WireFile, load_wire
from sma_nodes.engine.parallel import check_workers
from sma_nodes.engine.tracking import study_pool
from sma_nodes.errors import ParameterError, UsageError
from sma_nodes.files import (
    check_new_file,
    check_new_folder,
    new_folder,
    open_new_file,
    remove_if_empty,
)
from sma_nodes.ros.external import run_external
from sma_nodes.ros.runs import run_graph


class CsvSink:
    """Streams a run's samples to a CSV file: t (s), r (mm), y (mm), T (°C), i (A); a new
    file unless ``force``."""

    def __init__(self, path: Path, force: bool = False) -> None:
        self.path = path
        self.file = open_new_file(path, "--csv", force)
        self.file.write("t,r,y,T,i\n")

    def __call__(self, part) -> None:
        columns = np.column_stack([part.t, part.reference, part.contraction,
                                   part.temperature, part.current])
        np.savetxt(self.file, columns, delimiter=",", fmt="%.17g")

    def close(self) -> None:
        self.file.close()

    def discard(self) -> None:
        """The run failed: the file this run created goes (a replaced one is lost anyway)."""
        self.file.close()
        self.path.unlink(missing_ok=True)


def run_summary(config: RunConfig, result, backend: str) -> dict:
    return {**result.summary(), "backend": backend, "scheme": config.scheme.name,
            "reference": config.reference.describe(),
            "controller": {"name": config.controller_name, **config.controller.as_dict()}}


def run_job(config: RunConfig, backend: str = "inproc", bag: str | None = None,
            csv: str | None = None, executor: str = "events", timeout: float = 10.0,
            attach: str | None = None, force: bool = False, compose: bool = False,
            live: dict | None = None) -> dict:
    """One run, streamed to a CSV file and/or recorded to a bag; its summary (``compose``:
    through the graph on a composed rig). Both targets are checked before anything starts:
    an existing CSV file is replaced only with ``force``, a bag folder must be new (or
    empty)."""
    if csv:
        check_new_file(csv, "--csv", force)
    if bag:
        check_new_folder(bag, "--bag")
    sinks: list[Callable] = []
    sink = CsvSink(Path(csv), force) if csv else None
    if sink:
        sinks.append(sink)
    try:
        if backend == "graph":
            result = run_graph(config, bag=bag, executor=executor, timeout=timeout,
                               attach=attach, compose=compose, live=live)
            if sink:
                sink(result.trajectory)
        else:
            writer = None
            if bag:
                writer = BagWriter(bag, config)
                sinks.append(writer.write_chunk)
            try:
                result = simulate(config, sink=(lambda part: [s(part) for s in sinks])
                                  if sinks else None, response=True)
            finally:
                if writer:
                    writer.close()
    except BaseException:
        if sink:
            sink.discard()
        raise
    if sink:
        sink.close()
    summary = run_summary(config, result, backend)
    if bag:
        summary["bag"] = str(bag)
    return summary


def evaluate_job(bag: str, **options) -> dict:
    """``sma-rig evaluate``: the costs of any rig's bag and what was inferred (``options``:
    those of ``bag.evaluate_bag``)."""
    began = time.perf_counter()
    evaluation = evaluate_bag(bag, **options)
    wall = time.perf_counter() - began
    recorded = evaluation.config or {}
    return {**evaluation.costs.as_dict(), "samples": evaluation.samples,
            "steps": evaluation.samples - 1, "sim_time_s": evaluation.sim_time_s,
            "wall_time_s": wall, "bag": str(bag), "reference": evaluation.reference,
            "controller": recorded.get("controller")
            or ({"name": "pid", **recorded["gains"]} if recorded.get("gains") else None),
            "run_record": evaluation.config, "inferred": evaluation.inferred,
            "response": evaluation.response}


def thesis_row(cost: str, config: RunConfig) -> tuple | None:
    """The thesis's PID row for this run's cost and reference, if any."""
    return _thesis_row(cost, "step" if isinstance(config.reference, Step)
                       else config.reference.frequency)


def optimise_job(config: RunConfig, settings: OptimiseSettings,
                 report: Callable[[str], None] = lambda text: None) -> tuple[dict, RunConfig]:
    """Optimise ``config``'s controller; the summary (with the thesis's PID row where there
    is one) and the optimal run's configuration."""
    result = run_optimisation(config, settings, report)
    best = config.with_controller(best_params(config, result.x))
    final_run = simulate(best, response=True)
    final = final_run.costs
    summary = {"controller": config.controller_name, **best.controller.as_dict(),
               "cost": result.cost, "normalized": final.value(settings.cost, True),
               "evaluations": result.evaluations, "wall_time_s": result.wall_time_s,
               "reused_from_journal": result.reused, "cost_function": settings.cost,
               "method": settings.method, "reference": config.reference.describe(),
               "backend": settings.backend, "agreement": result.agreement,
               "lean": settings.method == "auto" and settings.lean_search,
               "warning": result.warning}
    if settings.requirements:  # how the optimum meets each: value, met, active
        summary["cost"] = final.value(settings.cost)  # its own, not the infeasible's penalty
        summary["requirements"] = [r.report(final_run.response) for r in settings.requirements]
        if not all(r["met"] for r in summary["requirements"]):
            summary["warning"] = "; ".join(filter(None, (
                summary["warning"], "no run met every requirement: the result is the least "
                "infeasible one")))
    if summary["warning"]:  # one line: the budget ran out before the searches agreed
        print(f"warning: {summary['warning']}", file=sys.stderr, flush=True)
    row = thesis_row(settings.cost, config)
    if row:
        summary["thesis"] = {"controller": "pid", "kp": row[0], "ki": row[1], "kd": row[2],
                             "normalized": row[3],
                             "normalized_on_this_model": simulate(config.with_controller(
                                 Gains(*row[:3]))).costs.value(settings.cost, True)}
    return summary, best


def main_job(config: RunConfig, settings: OptimiseSettings, bag_dir: str, executor: str,
             timeout: float, attach: str | None, compose: bool,
             say: Callable[[str], None]) -> tuple[list[str], bool]:
    """Optimise one frequency in process, verify the optimum through the ROS graph with the
    run recorded to ``bag_dir``, evaluate that bag offline; report lines next to the thesis's
    row, and whether the graph run equals the in-process run (to 1e-12)."""
    name = settings.cost
    say(f"1. optimising {name.upper()} of {config.controller_name} for "
        f"{config.reference.describe()} ({settings.method}"
        + (f", {settings.starts} starts" if settings.method == "nelder-mead" else "")
        + f", seed {settings.seed}, in process)")
    summary, best = optimise_job(config, settings)
    local = simulate(best, response=True)
    bag = new_folder(bag_dir, time.strftime(f"main_{name}_%Y%m%d_%H%M%S"))  # its own
    say(f"2. verifying through the ROS graph (3 node processes), recording {bag}")
    graph = run_graph(best, bag=bag, executor=executor, timeout=timeout, attach=attach,
                      compose=compose)
    say(f"3. evaluating {bag} offline")
    offline = evaluate_bag(bag)
    names = best.controller.names()
    lines = [f"{'':28s}" + "".join(f"{n:>10s}" for n in names) + f"{'e_n':>12s}"]
    width = 10 * len(names)
    lines.append(f"{'optimum, in process':28s}"
                 + "".join(f"{v:10.4f}" for v in best.controller.vector())
                 + f"{local.costs.value(name, True):12.6f}")
    lines.append(f"{'optimum, through the graph':28s}{'':{width}s}"
                 f"{graph.costs.value(name, True):12.6f}")
    lines.append(f"{'optimum, from the bag':28s}{'':{width}s}"
                 f"{offline.costs.value(name, True):12.6f}")
    row = thesis_row(name, config)
    if row:
        lines.append(f"{'thesis PID row (printed)':28s}{row[0]:10.4f}{row[1]:10.4f}"
                     f"{row[2]:10.4f}{row[3]:12.6f}")
        lines.append(f"{'thesis PID gains, this model':28s}{'':30s}"
                     f"{summary['thesis']['normalized_on_this_model']:12.6f}")
    agree = abs(graph.costs.value(name) - local.costs.value(name)) <= 1e-12 * max(
        1.0, abs(local.costs.value(name)))
    lines.append(f"graph run {'equals' if agree else 'DIFFERS FROM'} the in-process run; "
                 f"{graph.steps} steps through the graph at {graph.steps / graph.wall_time_s:.0f}"
                 f" steps/s; optimisation {summary['evaluations']} runs in "
                 f"{summary['wall_time_s']:.1f} s ({settings.method}, agreement "
                 f"{summary['agreement']})")
    return lines, agree


def external_run_job(config: RunConfig, namespace: str, spawn: bool = True,
                     bag: str | None = None, csv: str | None = None, executor: str = "events",
                     timeout: float = 10.0, force: bool = False,
                     live: dict | None = None) -> dict:
    """One run of a foreign controller node under ``namespace`` (``sma_nodes.ros.external``):
    the summary of every run, with the controller's name, latency and contract check."""
    if csv:
        check_new_file(csv, "--csv", force)  # before any node starts
    result = run_external(config, namespace, bag=bag, executor=executor, timeout=timeout,
                          spawn=spawn, live=live)
    if csv:
        sink = CsvSink(Path(csv), force)
        sink(result.trajectory)
        sink.close()
    summary = {**result.summary(), "backend": "graph", "scheme": config.scheme.name,
               "reference": config.reference.describe()}
    if bag:
        summary["bag"] = str(bag)
    return summary


def tune_job(config: RunConfig, settings: OptimiseSettings, space, spawn: bool = True,
             report: Callable[[str], None] = lambda text: None) -> dict:
    """Tune a foreign controller's double parameters (``space``) through the graph; the
    summary: best parameters, cost, every start's result, the controller."""
    result, best = tune_external(config, settings, space, spawn, report)
    return {"parameters": dict(zip(space.names, result.x.tolist())), "cost": result.cost,
            "normalized": best["normalized"], "evaluations": result.evaluations,
            "wall_time_s": result.wall_time_s, "cost_function": settings.cost,
            "method": settings.method, "reference": config.reference.describe(),
            "backend": "graph", "controller": best["controller"],
            "agreement": result.agreement, "warning": result.warning,
            "lean": settings.method == "auto" and settings.lean_search,
            "starts": [{"start": r.start.tolist(), "x": r.x.tolist(), "cost": r.cost,
                        "evaluations": r.evaluations, "converged": r.converged}
                       for r in result.starts],
            "bags": best["bags"]}


@contextlib.contextmanager
def new_run_folder(root: str | Path, pattern: str) -> Iterator[Path]:
    """A new folder ``root/<pattern with the time>`` for one run; removed again if the run
    fails before writing anything into it."""
    made_root = not Path(root).exists()
    folder = new_folder(root, time.strftime(pattern))
    try:
        yield folder
    except BaseException:
        remove_if_empty(folder)
        if made_root:  # nor the bags/ folder it made for it
            remove_if_empty(root)
        raise


def compare_job(config: RunConfig, settings: OptimiseSettings, methods: Sequence[str],
                seeds: int, budget: int, plot: str | None, force: bool = False,
                say: Callable[[str], None] = lambda text: None) -> dict:
    """``optimise --compare``: every method on one problem, ``seeds`` seeds, at most ``budget``
    runs each; e_n against runs plotted to ``plot`` (default ``compare_<cost>.png``)."""
    if settings.backend != "inproc" or settings.journal:
        raise UsageError("--compare runs in process: drop --backend graph and --journal")
    methods = tuple(check_method(m) for m in methods)
    if len(set(methods)) != len(methods):  # before the first progress line
        raise ParameterError("compare", ",".join(methods), "names a method twice")
    check_budget(seeds, "seeds")
    check_budget(budget, "budget")
    path = Path(plot or f"compare_{settings.cost}.png")
    if path.exists() and not force:
        raise UsageError(f"--plot {path} exists: choose another file or add --force")
    say(f"comparing {', '.join(methods)} on {settings.cost.upper()} ({config.controller_name}): "
        f"{seeds} seeds x at most {budget} runs each")
    comparison = run_comparison(config, settings, methods, seeds, budget)
    reference = config.reference
    plot_comparison(comparison, path, title=f"{settings.cost.upper()}, " + (
        f"{reference.frequency:g} Hz, {reference.cycles} cycles"
        if hasattr(reference, "cycles") else "step"))
    return {**comparison.summary(), "cost_function": settings.cost,
            "controller": config.controller_name, "plot": str(path),
            "reference": reference.describe()}


def robust_job(config: RunConfig, settings: RobustSettings, population: str | None = None,
               cluster: str | None = None, workers: int | None = None,
               journal: str | None = None, plot: str | None = None,
               progress: bool = True) -> tuple[dict, RobustResult]:
    """A robust optimisation over a band of frequencies and a sampled wire population
    (``population``: its file or ``nominal``, default the thesis's tolerances; on a noisy
    bench each wire has its own noise seed), journaled and plotted."""
    if plot and Path(plot).exists():
        raise UsageError(f"--plot {plot} exists: not overwritten (choose another path)")
    if plot and not Path(plot).parent.is_dir():
        raise UsageError(f"--plot {plot}: the folder {Path(plot).parent} does not exist")
    if config.reference.kind != "square":
        raise UsageError("--frequencies/--population need a square wave, not a step")
    wires = load_population(population) if population else Population()
    wires.check(config.bench)  # before any work: a population of one run is refused
    # the journal is of one problem; more (or other) starts reuse the searches it holds
    problem = {k: v for k, v in asdict(settings).items() if k not in ("starts", "given",
                                                                      "compare")}
    header = {"settings": problem, "config": config.describe(),
              "population": wires.describe(config.bench)}
    with study_pool(cluster, workers, journal, header, progress=progress) as pool:
        result = robust_study(config, settings, wires, pool)
        reused = pool.reused
    summary = {**result.summary(), "reused_from_journal": reused}
    if plot:
        summary["plot"] = str(plot_robust(result, plot))
    return summary, result


def study_job(out: str, force: bool = False, starts: int = 8, seed: int = 1, cycles: int = 5,
              e_star: float | None = None, controllers: Sequence[str] = ("pid",),
              wire_file: str | None = None, method: str = "nelder-mead",
              max_evaluations: int | None = None, cluster: str | None = None,
              workers: int | None = None, journal: str | None = None,
              progress: bool = True) -> dict:
    """``sma-rig study``: Tables 6.1-6.3 re-optimised for each controller, cross-evaluated,
    bandwidths, and the report written to ``out`` (new or empty unless ``force``)."""
    check_workers(workers)
    check_method(method)
    check_budget(max_evaluations)
    check_seed(seed)
    for name, value in (("starts", starts), ("cycles", cycles)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ParameterError(name, value, "must be a whole number >= 1")
    if e_star is not None and not (math.isfinite(e_star) and e_star > 0):
        raise ParameterError("e_star", e_star, "must be > 0 (a cost level)")
    if not force:
        check_new_folder(out, "--out")
    if not controllers or len(set(controllers)) != len(controllers):
        raise UsageError(f"--controllers {','.join(controllers)!r}: a comma-separated list of "
                         "distinct controllers")
    for name in controllers:
        registry.get(name)
    model = load_wire(wire_file) if wire_file else None
    header = {"study": {"starts": starts, "seed": seed, "cycles": cycles,
                        "controllers": list(controllers), "wire": wire_file}}
    with study_pool(cluster, workers, journal, header, progress=progress) as pool:
        study = run_study(starts=starts, seed=seed, cycles=cycles,
                          e_star=dict.fromkeys(("j1", "j2", "j3"), e_star) if e_star else None,
                          controllers=tuple(controllers), pool=pool, method=method,
                          max_evaluations=max_evaluations,
                          wire=model.wire if model else None,
                          surface=model.surface if model else None)
    report = write_report(study, Path(out), cycles=cycles)
    pid = study.rows_of("pid")
    return {"report": str(report), "method": study.method, "wall_time_s": study.wall_time_s,
            "runs": study.runs, "rows": len(study.rows), "controllers": list(controllers),
            "pid_rows": len(pid), "meets_bar": all(r.meets_bar for r in pid),
            "beats_printed": sum(r.beats_printed for r in pid),
            "bandwidth": {cost: {n: c["bandwidth"] for n, c in study.comparison(cost).items()}
                          for cost in study.frequencies}}


def identify_job(bags: Sequence[str], fit: str | None, wire: str | None = None,
                 noise: Noise | None = None, **options) -> tuple[dict, IdentifyRun]:
    """``sma-rig identify``: the fit of ``bags`` (``options``: those of ``run_identify``) and
    its summary; the wire file and plots are written only if the fit converged."""
    done = run_identify(bags, parse_fit(fit), base=load_wire(wire) if wire else WireFile(),
                        noise=noise, **options)
    return {**done.result.summary(), "bags": [str(b) for b in bags],
            "out": str(done.wire_path) if done.wire_path else None,
            "report": [str(p) for p in done.report]}, done
