"""Closed-loop runs in process: the reference, the PID controller and the wire, streamed in
chunks so that a run of any length needs bounded memory."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from sma_nodes.core import kernel
from sma_nodes.core.costs import CostAccumulator, Costs
from sma_nodes.core.model import Pid, Plant
from sma_nodes.core.params import CurrentLimits, FodSurface, Gains, Wire
from sma_nodes.core.reference import Reference, SquareWave
from sma_nodes.core.schedule import CHUNK_STEPS, Scheme


@dataclass(frozen=True)
class RunConfig:
    """Everything that determines a run."""

    reference: Reference
    gains: Gains
    scheme: Scheme = field(default_factory=Scheme)
    wire: Wire = field(default_factory=Wire)
    surface: FodSurface = field(default_factory=FodSurface)
    limits: CurrentLimits = field(default_factory=CurrentLimits)

    def describe(self) -> dict:
        """A JSON-able description (stored in bags as the run's configuration)."""
        from dataclasses import asdict

        return {"reference": self.reference.describe(), "gains": asdict(self.gains),
                "scheme": self.scheme.describe(), "wire": asdict(self.wire),
                "surface": asdict(self.surface), "limits": asdict(self.limits)}

    def with_gains(self, gains: Gains) -> RunConfig:
        from dataclasses import replace

        return replace(self, gains=gains)


TRAJECTORY_FIELDS = ("t_ns", "reference", "contraction", "temperature", "current")


@dataclass
class Trajectory:
    """Samples of a run: time (ns), reference, contraction (mm), temperature (°C), current (A).

    ``current[k]`` is the controller's output at sample k, held until sample k+1.
    """

    t_ns: np.ndarray
    reference: np.ndarray
    contraction: np.ndarray
    temperature: np.ndarray
    current: np.ndarray

    @property
    def t(self) -> np.ndarray:
        return self.t_ns * 1e-9

    def __len__(self) -> int:
        return len(self.t_ns)

    @staticmethod
    def concatenate(parts: list[Trajectory]) -> Trajectory:
        return Trajectory(*(np.concatenate([getattr(p, name) for p in parts])
                            for name in TRAJECTORY_FIELDS))


@dataclass
class RunResult:
    """Costs and timing of a run; the trajectory when it was asked for."""

    costs: Costs
    steps: int
    sim_time_s: float
    wall_time_s: float
    trajectory: Trajectory | None = None

    def summary(self) -> dict:
        return {**self.costs.as_dict(), "steps": self.steps, "sim_time_s": self.sim_time_s,
                "wall_time_s": self.wall_time_s}


ChunkSink = Callable[[Trajectory], None]
CACHED_STEPS = 1 << 18  # grids of runs up to this long are cached (optimisers repeat them)


@functools.lru_cache(maxsize=64)
def _cached_grid(scheme: Scheme, reference: Reference, chunk_steps: int) -> tuple | None:
    chunks = []
    for t_ns, rk4 in scheme.chunks(reference, chunk_steps):
        chunks.append((t_ns, rk4, reference.values(t_ns)))
        if len(chunks) * chunk_steps > CACHED_STEPS:
            return None
    for arrays in chunks:
        for array in arrays:
            array.flags.writeable = False
    return tuple(chunks)


def grid_chunks(scheme: Scheme, reference: Reference, chunk_steps: int) -> Iterator[tuple]:
    """(t_ns, rk4, r) chunks of a run; short runs come from a cache, long ones stream."""
    cached = _cached_grid(scheme, reference, chunk_steps)
    if cached is not None:
        yield from cached
        return
    for t_ns, rk4 in scheme.chunks(reference, chunk_steps):
        yield t_ns, rk4, reference.values(t_ns)


def simulate(config: RunConfig, keep_trajectory: bool = False, sink: ChunkSink | None = None,
             chunk_steps: int = CHUNK_STEPS) -> RunResult:
    """Run the closed loop over the whole reference; stream samples to ``sink`` in time order."""
    start = time.perf_counter()
    plant = Plant(config.wire, config.surface)
    pid = Pid(config.gains, config.limits)
    costs = CostAccumulator(config.reference)
    kept: list[Trajectory] = []
    steps = 0

    def emit(part: Trajectory) -> None:
        costs.feed(part.t_ns, part.reference, part.contraction)
        if keep_trajectory:
            kept.append(part)
        if sink is not None:
            sink(part)

    pending: Trajectory | None = None  # the last chunk: its final sample still needs a current
    for t_ns, rk4, r in grid_chunks(config.scheme, config.reference, chunk_steps):
        m = len(rk4)
        y = np.empty(m + 1)
        temperature = np.empty(m + 1)
        current = np.empty(m + 1)
        y[0] = plant.contraction
        temperature[0] = plant.temperature
        done = 0
        while done < m:
            pre = plant.preisach
            done += kernel.run_steps(t_ns[done:], r[done:], rk4[done:], pid.packed_gains,
                                     pid.packed_limits, plant.packed, pre.packed, plant.state,
                                     pid.state, pre.stairs, pre.meta, y[done:],
                                     temperature[done:], current[done:])
            if done < m:
                pre.grow()
        if pending is not None:  # its final sample is this chunk's first
            emit(Trajectory(*(getattr(pending, name)[:-1] for name in TRAJECTORY_FIELDS)))
        pending = Trajectory(t_ns, r, y, temperature, current)
        steps += m
    # the controller also answers the last sample, so every signal has N+1 samples
    last_t = int(pending.t_ns[-1])
    pending.current[-1] = pid.step(float(pending.reference[-1]), plant.contraction, last_t)
    emit(pending)
    return RunResult(costs=costs.result(), steps=steps, sim_time_s=last_t * 1e-9,
                     wall_time_s=time.perf_counter() - start,
                     trajectory=Trajectory.concatenate(kept) if keep_trajectory else None)


def run_cost(config: RunConfig, cost: str, normalized: bool = False) -> float:
    """The cost of one run (what the optimiser minimises)."""
    return simulate(config).costs.value(cost, normalized)


@dataclass(frozen=True)
class RunCost:
    """gains -> cost of a run of ``config`` with those gains: the in-process objective of the
    optimiser (a picklable callable, so that worker processes can evaluate it)."""

    config: RunConfig
    cost: str
    normalized: bool = False

    def __call__(self, gains: Gains) -> float:
        return run_cost(self.config.with_gains(gains), self.cost, self.normalized)

    def costs(self, gains: Gains) -> Costs:
        return simulate(self.config.with_gains(gains)).costs


def warm_up() -> None:
    """Compile every kernel into numba's cache (or load it): a short run, the plant's and the
    controller's single steps as the nodes take them, and a Preisach input.
    ``scripts/setup.sh`` calls this so that the first node or command on a fresh machine does
    not spend seconds compiling."""
    simulate(RunConfig(SquareWave(0.5, 1), Gains(1.0, 0.5, 0.1)))
    plant = Plant()
    for rk4 in (False, True):
        plant.step(0.5, 1e-3, rk4)
    Pid(Gains(1.0, 0.5, 0.1)).step(1.0, plant.contraction, 0)
    plant.preisach.update(60.0)
