"""What the commands do, below the CLI (which only parses and prints): one run (in process or
through the graph) with its CSV and bag sinks, a bag's evaluation, an optimisation with its
summary next to the thesis's row, and the main job (optimise, verify through the graph with a
bag, evaluate the bag). Each returns plain data (JSON-able summaries, report lines)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sma_nodes.app.optimise import OptimiseSettings, best_params, run_optimisation
from sma_nodes.core import RunConfig, Step, simulate
from sma_nodes.core.controllers.pid import Gains
from sma_nodes.core.thesis import thesis_row as _thesis_row
from sma_nodes.files import check_new_file, check_new_folder, new_folder, open_new_file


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
            attach: str | None = None, force: bool = False, compose: bool = False) -> dict:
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
            from sma_nodes.ros.runs import run_graph

            result = run_graph(config, bag=bag, executor=executor, timeout=timeout,
                               attach=attach, compose=compose)
            if sink:
                sink(result.trajectory)
        else:
            writer = None
            if bag:
                from sma_nodes.bags.writer import BagWriter

                writer = BagWriter(bag, config)
                sinks.append(writer.write_chunk)
            try:
                result = simulate(config, sink=(lambda part: [s(part) for s in sinks])
                                  if sinks else None)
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
    from sma_nodes.bags.evaluate import evaluate_bag

    began = time.perf_counter()
    evaluation = evaluate_bag(bag, **options)
    wall = time.perf_counter() - began
    recorded = evaluation.config or {}
    return {**evaluation.costs.as_dict(), "samples": evaluation.samples,
            "steps": evaluation.samples - 1, "sim_time_s": evaluation.sim_time_s,
            "wall_time_s": wall, "bag": str(bag), "reference": evaluation.reference,
            "controller": recorded.get("controller")
            or ({"name": "pid", **recorded["gains"]} if recorded.get("gains") else None),
            "run_record": evaluation.config, "inferred": evaluation.inferred}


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
    final = simulate(best).costs
    summary = {"controller": config.controller_name, **best.controller.as_dict(),
               "cost": result.cost, "normalized": final.value(settings.cost, True),
               "evaluations": result.evaluations, "wall_time_s": result.wall_time_s,
               "reused_from_journal": result.reused, "cost_function": settings.cost,
               "method": settings.method, "reference": config.reference.describe(),
               "backend": settings.backend}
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
    from sma_nodes.bags.evaluate import evaluate_bag
    from sma_nodes.ros.runs import run_graph

    name = settings.cost
    say(f"1. optimising {name.upper()} of {config.controller_name} for "
        f"{config.reference.describe()} ({settings.starts} starts, seed {settings.seed}, "
        "in process)")
    summary, best = optimise_job(config, settings)
    local = simulate(best)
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
                 f"{summary['wall_time_s']:.1f} s")
    return lines, agree


def external_run_job(config: RunConfig, namespace: str, spawn: bool = True,
                     bag: str | None = None, csv: str | None = None, executor: str = "events",
                     timeout: float = 10.0) -> dict:
    """One run of a foreign controller node under ``namespace`` (``sma_nodes.ros.external``):
    the summary of every run, with the controller's name, latency and contract check."""
    from sma_nodes.ros.external import run_external

    result = run_external(config, namespace, bag=bag, executor=executor, timeout=timeout,
                          spawn=spawn)
    if csv:
        sink = CsvSink(Path(csv))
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
    from sma_nodes.app.optimise import tune_external

    result, best = tune_external(config, settings, space, spawn, report)
    return {"parameters": dict(zip(space.names, result.x.tolist())), "cost": result.cost,
            "normalized": best["normalized"], "evaluations": result.evaluations,
            "wall_time_s": result.wall_time_s, "cost_function": settings.cost,
            "method": settings.method, "reference": config.reference.describe(),
            "backend": "graph", "controller": best["controller"],
            "starts": [{"start": r.start.tolist(), "x": r.x.tolist(), "cost": r.cost,
                        "evaluations": r.evaluations, "converged": r.converged}
                       for r in result.starts],
            "bags": best["bags"]}
