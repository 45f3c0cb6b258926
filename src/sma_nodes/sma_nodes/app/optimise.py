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

"""The controller optimiser with its two backends, one interface: ``inproc`` (runs in this
process or its worker pool) and ``graph`` (every evaluation a lockstep rig run through ROS,
recorded to a bag, its cost read back from the bag: ``GraphCost``). Any registered controller:
the search space is the controller's parameters (``RunConfig.space()``), the vectors ``x`` map
to them with ``RunConfig.with_vector``. Used by ``sma-rig optimise``, ``sma-rig main``, the
``optimiser`` node and the study's callers."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from sma_nodes.app.compare import Comparison, compare
from sma_nodes.bags.evaluate import evaluate_bag
from sma_nodes.core import ControllerParams, RunConfig
from sma_nodes.core.optimise import (
    OptimiseResult,
    check_budget,
    check_method,
    check_seed,
    initial_points,
    optimise,
)
from sma_nodes.core.response import Requirement, cost_text, penalised
from sma_nodes.core.simulate import RunCost, agreement_floor
from sma_nodes.core.space import SearchSpace
from sma_nodes.engine.cluster import (
    check_cluster as check_cluster,  # for the CLI (no engine import)
)
from sma_nodes.engine.cluster import make_pool
from sma_nodes.engine.journal import JournalCost
from sma_nodes.engine.parallel import RunPool, check_workers
from sma_nodes.errors import ParameterError
from sma_nodes.files import new_folder, remove_if_empty

BACKENDS = ("inproc", "graph")


@dataclass(frozen=True)
class OptimiseSettings:
    cost: str = "j1"
    starts: int = 8
    seed: int | None = 1
    given: list[Sequence[float]] = field(default_factory=list)  # start vectors
    method: str = "nelder-mead"  # the commands' and the node's default is DEFAULT_METHOD
    max_evaluations: int | None = None  # nelder-mead: per start; else the whole search
    backend: str = "inproc"
    journal: str | None = None
    bag_dir: str = "bags"
    workers: int | None = None
    cluster: str | None = None  # a Dask cluster (engine.cluster) instead of the local pool
    executor: str = "events"
    timeout: float = 10.0
    rig_namespace: str | None = None  # graph: attach to running nodes instead of starting them
    space: SearchSpace | None = None  # None: the controller's declared space (config.space())
    compose: bool = False  # graph: the rig's nodes in this process (compose.ComposedRig)
    requirements: tuple[Requirement, ...] = ()  # --require: bounds on the step response
    lean: bool | None = None  # auto's short searches (None: where runs go through the graph)

    @property
    def lean_search(self) -> bool:
        """``auto`` with short searches (``core.optimise.AUTO_LEAN_RUNS``): asked for, or by
        default where every run goes through the ROS graph (the graph backend, a foreign
        controller), a run there costs seconds where in process it costs a millisecond."""
        return self.backend == "graph" if self.lean is None else bool(self.lean)

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ParameterError("backend", self.backend, f"must be one of {list(BACKENDS)}")
        check_method(self.method)
        check_budget(self.max_evaluations)
        check_seed(self.seed)
        if (isinstance(self.starts, bool) or not isinstance(self.starts, int)
                or self.starts < 1):
            raise ParameterError("starts", self.starts, "must be a whole number >= 1")
        check_workers(self.workers)
        if Path(self.bag_dir).exists() and not Path(self.bag_dir).is_dir():
            raise ParameterError("bag_dir", str(self.bag_dir), "exists and is not a folder")

    @classmethod
    def from_options(cls, space: SearchSpace, start: Sequence = (), /,
                     **options: object) -> OptimiseSettings:
        """The one way settings are made from option values (the CLI's arguments, the
        optimiser node's parameters), by field name; other names are ignored. ``start``: the
        given starting points as ``SearchSpace.points`` takes them."""
        names = {f.name for f in fields(cls)} - {"given", "space", "requirements"}
        return cls(given=space.points(start or (), "--start"), space=space,
                   requirements=tuple(Requirement.parse(text)
                                      for text in options.get("require") or ()),
                   **{name: value for name, value in options.items() if name in names})


def best_params(config: RunConfig, x) -> ControllerParams:
    """The controller parameters of an optimiser's vector ``x`` for ``config``'s controller."""
    return config.with_vector(x).controller


def params_text(params: ControllerParams, digits: int = 5) -> str:
    return " ".join(f"{name}={value:.{digits}g}" for name, value in params.as_dict().items())


class Progress:
    """Evaluations, best cost and parameters so far, reported as the optimisation runs."""

    def __init__(self, config: RunConfig, report: Callable[[str], None], every: int = 50,
                 on_update: Callable[[dict], None] | None = None) -> None:
        self.config = config
        self.report = report
        self.every = every
        self.on_update = on_update
        self.evaluations = 0
        self.reused = 0
        self.best: tuple[float, np.ndarray] | None = None

    def __call__(self, x: np.ndarray, cost: float, reused: bool = False) -> None:
        self.evaluations += 1
        self.reused += reused
        if self.best is None or cost < self.best[0]:
            self.best = (cost, np.array(x, dtype=float))
        best, at = self.best
        params = best_params(self.config, at)
        if self.on_update:
            self.on_update({"evaluations": self.evaluations, "reused": self.reused,
                            "best_cost": best, "controller": params.controller,
                            **params.as_dict(), "last_cost": cost})
        if self.evaluations % self.every == 0:
            self.report(f"  {self.evaluations} evaluations ({self.reused} from the journal), "
                        f"best {cost_text(best)} at {params_text(params)}")


class _Counted:
    """An objective that tells ``progress`` about every evaluation."""

    def __init__(self, evaluate, progress: Progress) -> None:
        self.evaluate, self.progress = evaluate, progress

    def __call__(self, x: np.ndarray) -> float:
        cost = self.evaluate(x)
        self.progress(x, cost)
        return cost


class GraphCost:
    """x -> cost of a run through the ROS graph, recorded to a bag and read back from it: the
    optimiser's graph backend (same interface as the in-process ``RunCost``), built on the
    rig's public API (``Rig.run``)."""

    def __init__(self, rig, cost: str, bag_dir: str | Path, requirements: tuple = ()) -> None:
        self.rig = rig
        self.cost = cost
        self.bag_dir = Path(bag_dir)
        self.requirements = requirements
        self.count = 0

    def __call__(self, x) -> float:

        self.count += 1
        bag = self.bag_dir / f"evaluation_{self.count:05d}"  # refused if it exists: never
        # overwritten or removed (each optimisation has a folder of its own)
        params = x if isinstance(x, ControllerParams) else best_params(self.rig.config, x)
        self.rig.run(params, bag=bag)
        evaluation = evaluate_bag(bag)
        return penalised(evaluation.costs.value(self.cost), evaluation.response,
                         self.requirements)


def run_optimisation(config: RunConfig, settings: OptimiseSettings,
                     report: Callable[[str], None] = lambda text: None,
                     on_update: Callable[[dict], None] | None = None) -> OptimiseResult:
    """Multi-start optimisation of ``config``'s controller on the chosen backend, with an
    optional journal. In process without a journal the starts run in parallel (progress is
    then reported per start). ``best_params(config, result.x)`` is the optimum."""
    space = settings.space or config.space()
    starts = initial_points(space, settings.method, settings.starts, settings.seed,
                            settings.given)
    progress = Progress(config, report, on_update=on_update)

    def on_start(result) -> None:
        what = (f"start {tuple(round(float(v), 4) for v in result.start)}"
                if result.phase == "start" else f"{settings.method} {result.phase}")
        report(f"  {what}: {cost_text(result.cost)} after {result.evaluations} runs "
               f"({params_text(best_params(config, result.x))})")

    with ExitStack() as stack:
        pool = journal = None
        if settings.journal:  # a journal of another optimisation is refused before any start

            header = {"cost": settings.cost, "controller": config.controller_name,
                      "parameters": list(space.names), "config": config.describe(),
                      "starts": [list(map(float, s)) for s in starts],
                      "method": settings.method, "max_evaluations": settings.max_evaluations,
                      "seed": settings.seed,
                      "space": [[d.name, d.low, d.high, d.scale] for d in space.dimensions]}
            if settings.requirements:  # (absent without: older journals stay resumable)
                header["requirements"] = [str(r) for r in settings.requirements]
            journal = JournalCost(None, settings.journal, header, on_evaluation=progress)
            stack.callback(journal.close)
        if settings.backend == "graph":
            # deferred: the graph backend loads rclpy and Fast DDS (~0.8 s); the in-process
            # optimisation and every command that only builds settings must not
            from sma_nodes.ros.runs import make_rig

            attach = settings.rig_namespace is not None
            rig = stack.enter_context(make_rig(config, settings.compose,
                                               executor=settings.executor,
                                               timeout=settings.timeout,
                                               namespace=settings.rig_namespace,
                                               spawn=not attach))
            # a folder of this optimisation's own, even if another starts in the same second
            folder = new_folder(settings.bag_dir, time.strftime("optimise_%Y%m%d_%H%M%S"))
            stack.callback(remove_if_empty, folder)
            evaluate = GraphCost(rig, settings.cost, folder, settings.requirements)
        else:
            evaluate = RunCost(config, settings.cost, requirements=settings.requirements)
            if not settings.journal and on_update is None:
                pool = stack.enter_context(make_pool(settings.cluster, settings.workers))
        if journal is not None:
            journal.evaluate = evaluate
            evaluate = journal
        elif pool is None:
            evaluate = _Counted(evaluate, progress)
        result = optimise(evaluate, space, starts, method=settings.method,
                          max_evaluations=settings.max_evaluations, seed=settings.seed,
                          on_start=on_start, pool=pool,
                          floor=agreement_floor(config, settings.cost),
                          lean=settings.lean_search)
    result.reused = progress.reused
    return result


def tune_external(config: RunConfig, settings: OptimiseSettings, space: SearchSpace,
                  spawn: bool = True, report: Callable[[str], None] = lambda text: None
                  ) -> tuple[OptimiseResult, dict]:
    """Tune the double parameters of a foreign controller (``space``: their names and bounds)
    running under ``settings.rig_namespace``: every evaluation sets them through the node's
    parameter services, runs the lockstep rig, records the run and scores its bag. The same
    optimiser, starts (``settings.given``, then seeded random ones) and seed as for a
    registered controller. Returns the result and, of its best run: e_n, the controller's
    report, the bag folder."""
    from sma_nodes.ros.external import ExternalCost, ExternalRig  # deferred: see GraphCost

    starts = initial_points(space, settings.method, settings.starts, settings.seed,
                            settings.given)
    folder = Path(settings.bag_dir) / time.strftime("optimise_%Y%m%d_%H%M%S")
    with ExternalRig(config, settings.rig_namespace, executor=settings.executor,
                     timeout=settings.timeout, spawn=spawn) as rig:
        rig.check_tunable(space)
        evaluate = ExternalCost(rig, space, settings.cost, folder, report)

        def on_start(result) -> None:
            report(f"  start {np.round(result.start, 4).tolist()}: {cost_text(result.cost)} after "
                   f"{result.evaluations} runs at {np.round(result.x, 6).tolist()}")

        result = optimise(evaluate, space, starts, method=settings.method,
                          max_evaluations=settings.max_evaluations, seed=settings.seed,
                          on_start=on_start, floor=agreement_floor(config, settings.cost),
                          lean=settings.lean_search)
    _cost, _parameters, costs, controller = evaluate.best
    return result, {"normalized": costs.value(settings.cost, True), "controller": controller,
                    "bags": str(folder)}


def search_space(config: RunConfig, bounds: Sequence[str] = ()) -> SearchSpace:
    """``config``'s search space (its controller's, ``config.space()``) narrowed by
    ``NAME=LOW:HIGH`` specifications (``--bounds``)."""
    space = config.space()
    for spec in bounds:
        name, _, rest = spec.partition("=")
        low, _, high = rest.partition(":")
        try:
            low_value, high_value = float(low), float(high)
        except ValueError:
            raise ParameterError("bounds", spec, "takes NAME=LOW:HIGH, e.g. kp=0:50") from None
        try:
            space = space.with_bounds(name.strip(), low_value, high_value)
        except ParameterError as error:
            raise ParameterError("bounds", spec, str(error)) from None
    return space


def run_comparison(config: RunConfig, settings: OptimiseSettings, methods: Sequence[str],
                   seeds: int, budget: int) -> Comparison:
    """Every method on ``settings``' problem (in process), ``seeds`` seeds from
    ``settings.seed``, at most ``budget`` runs each; the searches run in parallel over the
    cores. Costs are reported as normalized errors e_n."""
    space = settings.space or config.space()
    evaluate = RunCost(config, settings.cost)
    probe = np.array([d.starts_high for d in space.dimensions]) / 2
    scale = RunCost(config, settings.cost, normalized=True)(probe) / evaluate(probe)
    with RunPool(settings.workers) as pool:
        return compare(evaluate, space, methods, seeds, budget,
                       starts=settings.starts, given=settings.given,
                       max_evaluations=settings.max_evaluations,
                       first_seed=1 if settings.seed is None else settings.seed, scale=scale,
                       pool=pool)
