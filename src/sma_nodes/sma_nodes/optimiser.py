"""The gain optimiser with its two backends, one interface: ``inproc`` (runs in this process or
its worker pool) and ``graph`` (every evaluation a lockstep rig run through ROS, recorded to a
bag, its cost read back from the bag). Used by ``sma-rig optimise``, ``sma-rig main`` and the
``optimiser`` node."""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from sma_nodes.core import Gains, RunConfig
from sma_nodes.core.optimise import (
    MAX_EVALUATIONS,
    METHODS,
    OptimiseResult,
    optimise,
    starting_points,
)
from sma_nodes.core.parallel import RunPool
from sma_nodes.core.simulate import RunCost
from sma_nodes.errors import ParameterError

BACKENDS = ("inproc", "graph")


@dataclass(frozen=True)
class OptimiseSettings:
    cost: str = "j1"
    starts: int = 8
    seed: int | None = 1
    given: list[tuple[float, float, float]] = field(default_factory=list)
    method: str = "nelder-mead"
    max_evaluations: int = MAX_EVALUATIONS
    backend: str = "inproc"
    journal: str | None = None
    bag_dir: str = "bags"
    workers: int | None = None
    executor: str = "events"
    timeout: float = 10.0
    rig_namespace: str | None = None  # graph: attach to running nodes instead of starting them

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ParameterError("backend", self.backend, f"must be one of {list(BACKENDS)}")
        if self.method not in METHODS:
            raise ParameterError("method", self.method, f"must be one of {list(METHODS)}")
        if self.starts < 1 or self.max_evaluations < 1:
            raise ParameterError("starts", self.starts, "starts and max_evaluations must be >= 1")


class Progress:
    """Evaluations, best cost and gains so far, reported as the optimisation runs."""

    def __init__(self, report: Callable[[str], None], every: int = 50,
                 on_update: Callable[[dict], None] | None = None) -> None:
        self.report = report
        self.every = every
        self.on_update = on_update
        self.evaluations = 0
        self.reused = 0
        self.best: tuple[float, Gains] | None = None

    def __call__(self, gains: Gains, cost: float, reused: bool = False) -> None:
        self.evaluations += 1
        self.reused += reused
        if self.best is None or cost < self.best[0]:
            self.best = (cost, gains)
        best, g = self.best
        if self.on_update:
            self.on_update({"evaluations": self.evaluations, "reused": self.reused,
                            "best_cost": best, "kp": g.kp, "ki": g.ki, "kd": g.kd,
                            "last_cost": cost})
        if self.evaluations % self.every == 0:
            self.report(f"  {self.evaluations} evaluations ({self.reused} from the journal), "
                        f"best {best:.6g} at kp={g.kp:.5g} ki={g.ki:.5g} kd={g.kd:.5g}")


class _Counted:
    """An objective that tells ``progress`` about every evaluation."""

    def __init__(self, evaluate, progress: Progress) -> None:
        self.evaluate, self.progress = evaluate, progress

    def __call__(self, gains: Gains) -> float:
        cost = self.evaluate(gains)
        self.progress(gains, cost)
        return cost


def run_optimisation(config: RunConfig, settings: OptimiseSettings,
                     report: Callable[[str], None] = lambda text: None,
                     on_update: Callable[[dict], None] | None = None) -> OptimiseResult:
    """Multi-start optimisation on the chosen backend, with an optional journal. In process
    without a journal the starts run in parallel (progress is then reported per start)."""
    starts = starting_points(settings.starts, settings.seed, settings.given)
    progress = Progress(report, on_update=on_update)

    def on_start(result) -> None:
        g = result.gains
        report(f"  start {tuple(round(v, 4) for v in result.start)}: {result.cost:.6g} after "
               f"{result.evaluations} runs (kp={g.kp:.5g}, ki={g.ki:.5g}, kd={g.kd:.5g})")

    with ExitStack() as stack:
        pool = None
        if settings.backend == "graph":
            from sma_nodes.rig import GraphCost, Rig

            attach = settings.rig_namespace is not None
            rig = stack.enter_context(Rig(config, executor=settings.executor,
                                          timeout=settings.timeout,
                                          namespace=settings.rig_namespace, spawn=not attach))
            folder = Path(settings.bag_dir) / time.strftime("optimise_%Y%m%d_%H%M%S")
            evaluate = GraphCost(rig, settings.cost, folder)
        else:
            evaluate = RunCost(config, settings.cost)
            if not settings.journal and on_update is None:
                pool = stack.enter_context(RunPool(settings.workers))
        if settings.journal:
            from sma_nodes.journal import JournalCost

            header = {"cost": settings.cost, "config": config.describe(), "starts": starts,
                      "method": settings.method, "max_evaluations": settings.max_evaluations}
            journal = JournalCost(evaluate, settings.journal, header, on_evaluation=progress)
            stack.callback(journal.close)
            evaluate = journal
        elif pool is None:
            evaluate = _Counted(evaluate, progress)
        result = optimise(evaluate, starts, method=settings.method,
                          max_evaluations=settings.max_evaluations, seed=settings.seed,
                          on_start=on_start, pool=pool)
    result.reused = progress.reused
    return result
