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

"""Closed-loop runs in process: the reference, a controller and the wire, streamed in chunks so
that a run of any length needs bounded memory; and ``RunConfig``, everything a run is made of."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from sma_nodes.core import controllers, kernel
from sma_nodes.core.bench import GROUPS, Bench, BenchSetup, bench_specs
from sma_nodes.core.controllers import ControllerParams
from sma_nodes.core.controllers.pid import Gains
from sma_nodes.core.costs import RESPONSE_COSTS, THESIS_COSTS, CostAccumulator, Costs
from sma_nodes.core.model import Controller, Plant
from sma_nodes.core.optimise import AGREEMENT_FLOOR_E_N
from sma_nodes.core.params import CurrentLimits, FodSurface, Wire
from sma_nodes.core.reference import (
    Reference,
    SquareWave,
    reference_from_dict,
    reference_from_values,
    reference_specs,
)
from sma_nodes.core.response import ResponseAccumulator, penalised
from sma_nodes.core.schedule import CHUNK_STEPS, Scheme
from sma_nodes.core.schema import Spec, build, dump, specs
from sma_nodes.core.space import SearchSpace
from sma_nodes.errors import ParameterError

CONTROLLER = Spec("controller", str, "pid", description="controller plug-in (sma-rig "
                  "controllers lists them)", read_only=True)


@dataclass(frozen=True)
class RunConfig:
    """Everything that determines a run (frozen and picklable: worker processes evaluate it).

    ``controller`` is the parameter dataclass of a registered controller (``Gains`` for
    ``pid``); its type names the plug-in.
    """

    reference: Reference
    controller: ControllerParams = field(default_factory=Gains)
    scheme: Scheme = field(default_factory=Scheme)
    wire: Wire = field(default_factory=Wire)
    surface: FodSurface = field(default_factory=FodSurface)
    limits: CurrentLimits = field(default_factory=CurrentLimits)
    bench: BenchSetup = field(default_factory=BenchSetup)  # the bench's imperfections

    def __post_init__(self) -> None:
        if not isinstance(self.controller, ControllerParams):
            raise ParameterError("controller", self.controller,
                                 "must be a registered controller's parameters")
        controllers.spec_of(self.controller)
        self.scheme.check_steps(self.reference)

    @property
    def controller_name(self) -> str:
        return self.controller.controller

    @property
    def gains(self) -> ControllerParams:
        """The controller's parameters (the name from when only PID existed)."""
        return self.controller

    def space(self) -> SearchSpace:
        """The search space of this run's controller (the optimiser's vectors ``x``)."""
        return self.controller.space()

    def with_controller(self, params: ControllerParams) -> RunConfig:
        return replace(self, controller=params)

    with_gains = with_controller

    def with_vector(self, x) -> RunConfig:
        """This run with the controller's parameters from the optimiser's vector ``x``
        (``x[i]`` is the i-th field of the controller's parameter dataclass)."""
        return replace(self, controller=type(self.controller).from_vector(x))

    def with_values(self, **values) -> RunConfig:
        """This run with parameters changed by their schema names (``frequency``,
        ``wire.convection``, ``kp``; ``controller`` switches plug-in)."""
        merged = self.values()
        if "controller" in values and values["controller"] != self.controller_name:
            merged = {k: v for k, v in merged.items()
                      if k not in self.controller.names()}
        return RunConfig.from_values({**merged, **values})

    def values(self) -> dict:
        """Flat parameter values by schema name (what the ROS parameters hold)."""
        data = {s.name: s.default for s in reference_specs()}
        data.update(reference=self.reference.kind, **dump(self.reference))
        data.update(dump(self.scheme))
        data.update(dump(self.limits))
        data.update(dump(self.wire, "wire."))
        data.update(dump(self.surface, "surface."))
        for name in GROUPS:
            data.update(dump(getattr(self.bench, name)))
        data["controller"] = self.controller_name
        data.update(dump(self.controller))
        return data

    @staticmethod
    def from_values(values: dict) -> RunConfig:
        """Inverse of ``values()``: missing parameters take their defaults; unknown names and
        bad values raise ParameterError."""
        name = CONTROLLER.check(values.get("controller", CONTROLLER.default))
        known = {s.name for s in run_specs(name)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ParameterError(unknown[0], values[unknown[0]],
                                 f"is not a parameter of a {name} run")
        params = controllers.get(name).params
        return RunConfig(reference_from_values(values), build(params, values),
                         build(Scheme, values), build(Wire, values, "wire."),
                         build(FodSurface, values, "surface."), build(CurrentLimits, values),
                         bench_from_values(values))

    def describe(self) -> dict:
        """A JSON-able description (stored in bags and journals as the run's configuration);
        ``from_dict`` reads it back. ``bench``: the groups of the bench that are not perfect
        (none for a perfect bench: its record is the one of before the bench)."""
        record = {"reference": self.reference.describe(),
                  "controller": {"name": self.controller_name, **self.controller.as_dict()},
                  "scheme": self.scheme.describe(), "wire": asdict(self.wire),
                  "surface": asdict(self.surface), "limits": asdict(self.limits)}
        bench = self.bench.describe()
        if bench:
            record["bench"] = bench
        return record

    @staticmethod
    def from_dict(data: dict) -> RunConfig:
        """Inverse of ``describe()`` (a record without ``controller`` but with ``gains`` is a
        PID run recorded before the plug-ins)."""
        if not isinstance(data, dict) or "reference" not in data:
            raise ParameterError("run configuration", data, "must be a describe() record")
        controller = dict(data.get("controller") or {"name": "pid", **(data.get("gains") or {})})
        params = controllers.get(controller.pop("name", "pid")).params
        scheme = dict(data.get("scheme") or {})
        return RunConfig(reference_from_dict(data["reference"]), params(**controller),
                         Scheme(**scheme), Wire(**(data.get("wire") or {})),
                         FodSurface(**(data.get("surface") or {})),
                         CurrentLimits(**(data.get("limits") or {})),
                         BenchSetup.from_dict(data.get("bench")))


def run_specs(controller: str = "pid") -> tuple[Spec, ...]:
    """Every run parameter of a run of ``controller``, in the order the nodes declare them:
    reference, scheme, limits, wire, surface, bench, controller and its parameters."""
    return (*reference_specs(), *specs(Scheme), *specs(CurrentLimits), *specs(Wire, "wire."),
            *specs(FodSurface, "surface."), *bench_specs(), CONTROLLER,
            *controllers.get(controller).params.specs())


def bench_from_values(values: dict) -> BenchSetup:
    """The bench's groups from flat parameter values (missing ones: a perfect bench)."""
    return BenchSetup(**{name: build(cls, values) for name, cls in GROUPS.items()})


TRAJECTORY_FIELDS = ("t_ns", "reference", "contraction", "temperature", "current")
WIRE_FIELDS = ("wire_contraction", "wire_temperature", "wire_current")


@dataclass
class Trajectory:
    """Samples of a run: time (ns), reference, contraction (mm), temperature (°C), current (A)
    - what the controller sees and commands - and the wire's true contraction, temperature and
    the current that flows (``wire_*``; None: the same as the former, a perfect bench).

    ``current[k]`` is the controller's output at sample k, held until sample k+1.
    """

    t_ns: np.ndarray
    reference: np.ndarray
    contraction: np.ndarray
    temperature: np.ndarray
    current: np.ndarray
    wire_contraction: np.ndarray | None = None
    wire_temperature: np.ndarray | None = None
    wire_current: np.ndarray | None = None

    def wire(self, name: str) -> np.ndarray:
        """The wire's true ``contraction``, ``temperature`` or ``current``."""
        value = getattr(self, "wire_" + name)
        return getattr(self, name) if value is None else value

    def scored(self, score: str = "wire") -> np.ndarray:
        """The contraction the costs are computed on (``Sensors.score``)."""
        return self.contraction if score == "measured" else self.wire("contraction")

    @property
    def t(self) -> np.ndarray:
        return self.t_ns * 1e-9

    def __len__(self) -> int:
        return len(self.t_ns)

    @staticmethod
    def concatenate(parts: list[Trajectory]) -> Trajectory:
        wire = [None if parts[0].wire_current is None
                else np.concatenate([getattr(p, name) for p in parts]) for name in WIRE_FIELDS]
        return Trajectory(*(np.concatenate([getattr(p, name) for p in parts])
                            for name in TRAJECTORY_FIELDS), *wire)


@dataclass
class RunResult:
    """Costs and timing of a run; the trajectory when it was asked for."""

    costs: Costs
    steps: int
    sim_time_s: float
    wall_time_s: float
    trajectory: Trajectory | None = None
    response: dict | None = None  # step-response metrics (core.response), when asked for

    def summary(self) -> dict:
        return {**self.costs.as_dict(), "steps": self.steps, "sim_time_s": self.sim_time_s,
                "wall_time_s": self.wall_time_s,
                **({"response": self.response} if self.response is not None else {})}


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
             chunk_steps: int = CHUNK_STEPS, response: bool = False) -> RunResult:
    """Run the closed loop over the whole reference; stream samples to ``sink`` in time order;
    with ``response``, the step-response metrics too (off for the optimiser's J1-J3 runs: they
    cost a quarter to a half of a run, benchmarks/README.md)."""
    if config.bench.enabled:
        return _simulate_bench(config, keep_trajectory, sink, chunk_steps, response)
    start = time.perf_counter()
    plant = Plant(config.wire, config.surface)
    controller = Controller(config.controller, config.limits, config.wire, config.surface)
    step = kernel.first_class(controller.spec.step)
    costs = CostAccumulator(config.reference)
    responses = ResponseAccumulator() if response else None
    kept: list[Trajectory] = []
    steps = 0

    def emit(part: Trajectory) -> None:
        costs.feed(part.t_ns, part.reference, part.contraction)
        if responses is not None:
            responses.feed(part.t_ns, part.reference, part.contraction)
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
            done += kernel.run_steps(step, controller.packed, controller.state,
                                     controller.packed_limits, t_ns[done:], r[done:],
                                     rk4[done:], plant.packed, pre.packed, plant.state,
                                     pre.stairs, pre.meta, y[done:], temperature[done:],
                                     current[done:])
            if done < m:
                pre.grow()
        if pending is not None:  # its final sample is this chunk's first
            emit(Trajectory(*(getattr(pending, name)[:-1] for name in TRAJECTORY_FIELDS)))
        pending = Trajectory(t_ns, r, y, temperature, current)
        steps += m
    # the controller also answers the last sample, so every signal has N+1 samples
    last_t = int(pending.t_ns[-1])
    pending.current[-1] = controller.step(float(pending.reference[-1]), plant.contraction,
                                          last_t)
    emit(pending)
    response_record = responses.result() if responses is not None else None
    totals = costs.result()
    return RunResult(costs=totals.with_response(response_record) if response_record else totals,
                     steps=steps, sim_time_s=last_t * 1e-9,
                     wall_time_s=time.perf_counter() - start,
                     trajectory=Trajectory.concatenate(kept) if keep_trajectory else None,
                     response=response_record)


def _simulate_bench(config: RunConfig, keep_trajectory: bool, sink: ChunkSink | None,
                    chunk_steps: int, response: bool) -> RunResult:
    """``simulate`` on an imperfect bench (``core.bench``): sample by sample, the very calls
    the plant and controller nodes make (``Bench.sense``, the controller's step,
    ``Bench.actuate``, ``Bench.advance``), so that a run through the graph is the same run."""
    start = time.perf_counter()
    plant = Plant(config.wire, config.surface)
    controller = Controller(config.controller, config.limits, config.wire, config.surface)
    bench = Bench(config.bench, config.wire)
    score = config.bench.sensors.score
    costs = CostAccumulator(config.reference)
    responses = ResponseAccumulator() if response else None
    kept: list[Trajectory] = []
    low, high = config.limits.low, config.limits.high

    def emit(part: Trajectory) -> None:
        scored = part.scored(score)
        costs.feed(part.t_ns, part.reference, scored)
        if responses is not None:
            responses.feed(part.t_ns, part.reference, scored)
        if keep_trajectory:
            kept.append(part)
        if sink is not None:
            sink(part)

    previous = None  # a chunk's samples, emitted after the next (the final sample joins the last)
    steps = 0
    for t_ns, rk4, r in grid_chunks(config.scheme, config.reference, chunk_steps):
        m = len(rk4)
        times = t_ns.tolist()
        signals = np.empty((6, m))  # contraction, temperature, current; the wire's same
        for j in range(m):
            t = times[j]
            y = bench.sense(t, plant)
            command = min(max(controller.step(float(r[j]), y, t), low), high)
            dt = (times[j + 1] - t) * kernel.NS
            current = bench.actuate(command, dt)
            signals[:, j] = (y, bench.temperature, command, bench.true_contraction,
                             bench.true_temperature, current)
            bench.advance(plant, current, dt, bool(rk4[j]))
        part = Trajectory(t_ns[:m], r[:m], *signals)
        if previous is not None:
            emit(previous)
        previous = part
        last = (times[m], float(r[m]), times[m] - times[m - 1])
        steps += m
    # the final sample: the controller answers it too (N+1 samples of every signal)
    t, r_last, dt_last = last
    y = bench.sense(t, plant)
    command = min(max(controller.step(r_last, y, t), low), high)
    current = bench.actuate(command, dt_last * kernel.NS)
    final = Trajectory(np.array([t], dtype=np.int64), np.array([r_last]), np.array([y]),
                       np.array([bench.temperature]), np.array([command]),
                       np.array([bench.true_contraction]), np.array([bench.true_temperature]),
                       np.array([current]))
    emit(Trajectory.concatenate([previous, final]))
    response_record = responses.result() if responses is not None else None
    totals = costs.result()
    return RunResult(costs=totals.with_response(response_record) if response_record else totals,
                     steps=steps, sim_time_s=t * 1e-9, wall_time_s=time.perf_counter() - start,
                     trajectory=Trajectory.concatenate(kept) if keep_trajectory else None,
                     response=response_record)


def run_cost(config: RunConfig, cost: str, normalized: bool = False) -> float:
    """The cost of one run (what the optimiser minimises)."""
    return simulate(config, response=cost in RESPONSE_COSTS).costs.value(cost, normalized)


def cost_unit(config: RunConfig, cost: str) -> float | None:
    """The raw cost (j1, j2, j3) whose normalized error e_n is 1: that of a contraction that
    stays 0 (eq. 6.2-6.8 normalise by exactly that), on the run's own sample grid; None for
    the step-response costs. Depends on the reference and the step only."""
    if cost not in THESIS_COSTS:
        return None
    zero = CostAccumulator(config.reference)
    for t_ns, _, r in grid_chunks(config.scheme, config.reference, CHUNK_STEPS):
        start = 0 if zero.samples == 0 else 1  # a later chunk's first sample ends the last
        zero.feed(t_ns[start:], r[start:], np.zeros(len(t_ns) - start))
    value = zero.result().value(cost)
    return value if value and value > 0 else None


def agreement_floor(config: RunConfig, cost: str) -> float:
    """``AGREEMENT_FLOOR_E_N`` in the raw units of ``cost`` for runs of ``config``: searches
    whose costs are this close agree however small the optimum (0 for the response costs)."""
    unit = cost_unit(config, cost)
    return AGREEMENT_FLOOR_E_N * unit if unit else 0.0


@dataclass(frozen=True)
class RunCost:
    """x -> cost of a run of ``config`` with the controller's parameters from the vector ``x``:
    the in-process objective of the optimiser (a picklable callable, so that worker processes
    can evaluate it). A parameter dataclass is accepted in place of ``x``."""

    config: RunConfig
    cost: str
    normalized: bool = False
    requirements: tuple = ()  # core.response.Requirement: a run that breaks one is penalised

    def run_config(self, x) -> RunConfig:
        if isinstance(x, ControllerParams):
            return self.config.with_controller(x)
        return self.config.with_vector(x)

    def __call__(self, x) -> float:
        if not self.requirements:
            return run_cost(self.run_config(x), self.cost, self.normalized)
        run = simulate(self.run_config(x), response=True)
        return penalised(run.costs.value(self.cost, self.normalized), run.response,
                         self.requirements)

    def costs(self, x) -> Costs:
        return simulate(self.run_config(x), response=self.cost in RESPONSE_COSTS).costs


def warm_up() -> None:
    """Compile every kernel into numba's cache (or load it): a short run of every registered
    controller, the plant's and the controllers' single steps as the nodes take them, and a
    Preisach input. ``scripts/setup.sh`` calls this so that the first node or command on a
    fresh machine does not spend seconds compiling."""
    for name in controllers.names():
        params = controllers.default_params(name)
        simulate(RunConfig(SquareWave(0.5, 1), params))
        Controller(params).step(1.0, 0.5, 0)
    plant = Plant()
    for rk4 in (False, True):
        plant.step(0.5, 1e-3, rk4)
    plant.preisach.update(60.0)
