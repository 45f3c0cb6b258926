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

"""The bench's imperfections: sensors, actuator, environment and faults (issue 27).

Four groups of the run schema (``Sensors``, ``Actuator``, ``Environment``, ``Faults``), every
field off by default; and :class:`Bench`, one run's imperfect bench around the wire, which both
the in-process run (``simulate``) and the plant node call sample by sample. The numerics are
the kernel's (``kernel.bench_sense``, ``kernel.bench_actuate``, ``kernel.bench_environment``,
``kernel.plant_advance``); the noise of sample k is the k-th draw of a generator seeded by
``noise_seed`` (one per sensor), drawn in blocks, so that a run in process, through the graph
and its bag see the same noise.

At sample k (time t_k): the environment as of t_k; the wire's true outputs (0 mm once the wire
is broken); the sensors (lag, delay, bias + offset + noise, quantum; then frozen or dropped
out: the last value held); the controller's command from the measured contraction; the
actuator (delay, DAC quantum, lag, slew; then stuck or open circuit); the wire advanced to
t_{k+1} with the current that flows.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from sma_nodes.core import kernel
from sma_nodes.core.params import Wire, _Validated
from sma_nodes.core.schema import build, dump, param, specs
from sma_nodes.errors import ParameterError

SCORES = ("wire", "measured")
FAULT_SENSORS = ("contraction", "temperature", "both")
NEVER = -1.0  # a fault time that is negative: the fault never happens
_TIME = {"low": -1.0, "high": 1e7, "unit": "s"}


@dataclass(frozen=True)
class Sensors(_Validated):
    """The contraction and temperature sensors (what the controller sees), the noise seed and
    what the costs are computed on."""

    noise: float = param(0.0, low=0.0, high=100.0, unit="mm", name="sensor_noise",
                         doc="contraction sensor: standard deviation of its Gaussian noise")
    quantum: float = param(0.0, low=0.0, high=100.0, unit="mm", name="sensor_quantum",
                           doc="contraction sensor: quantisation step (0: none)")
    bias: float = param(0.0, low=-100.0, high=100.0, unit="mm", name="sensor_bias",
                        doc="contraction sensor: constant bias")
    lag: float = param(0.0, low=0.0, high=1e4, unit="s", name="sensor_lag",
                       doc="contraction sensor: time constant of a first-order lag (0: none)")
    delay: int = param(0, low=0, high=100000, unit="samples", name="sensor_delay",
                       doc="contraction sensor: delay in whole samples")
    t_noise: float = param(0.0, low=0.0, high=1000.0, unit="°C", name="temperature_noise",
                           doc="temperature sensor: standard deviation of its Gaussian noise")
    t_quantum: float = param(0.0, low=0.0, high=1000.0, unit="°C",
                             name="temperature_quantum",
                             doc="temperature sensor: quantisation step (0: none)")
    t_bias: float = param(0.0, low=-1000.0, high=1000.0, unit="°C", name="temperature_bias",
                          doc="temperature sensor: constant bias")
    t_lag: float = param(0.0, low=0.0, high=1e4, unit="s", name="temperature_lag",
                         doc="temperature sensor: time constant of a first-order lag (0: none)")
    t_delay: int = param(0, low=0, high=100000, unit="samples", name="temperature_delay",
                         doc="temperature sensor: delay in whole samples")
    seed: int = param(0, low=0, high=4294967295, name="noise_seed",
                      doc="seed of the sensors' noise (the same run in process, through the "
                      "graph and from its bag)")
    score: str = param("wire", choices=SCORES, name="score",
                       doc="costs on the wire's true contraction (wire) or on what the "
                       "contraction sensor gives (measured)")


@dataclass(frozen=True)
class Actuator(_Validated):
    """The current driver between the controller's command and the wire."""

    delay: int = param(0, low=0, high=100000, unit="samples", name="current_delay",
                       doc="driver: delay of the command in whole samples")
    quantum: float = param(0.0, low=0.0, high=100.0, unit="A", name="current_quantum",
                           doc="driver: DAC quantisation step (0: none)")
    slew: float = param(0.0, low=0.0, high=1e6, unit="A/s", name="current_slew",
                        doc="driver: slew-rate limit (0: none)")
    lag: float = param(0.0, low=0.0, high=1e4, unit="s", name="current_lag",
                       doc="driver: time constant of a first-order lag (0: none)")


@dataclass(frozen=True)
class Environment(_Validated):
    """Steps of the surroundings at given times (a step each, not a drift)."""

    ambient_step: float = param(0.0, low=-100.0, high=100.0, unit="°C",
                                name="ambient_step",
                                doc="change of the ambient temperature (heat balance only; "
                                "the transformation temperatures stay)")
    ambient_at: float = param(0.0, low=0.0, high=1e7, unit="s", name="ambient_step_at",
                              doc="time of the ambient step")
    convection_factor: float = param(1.0, low=0.0, high=1000.0, low_open=True,
                                     name="convection_factor",
                                     doc="factor on the convection coefficient (a draught)")
    convection_at: float = param(0.0, low=0.0, high=1e7, unit="s", name="convection_step_at",
                                 doc="time of the convection step")


@dataclass(frozen=True)
class Faults(_Validated):
    """Faults from given times on (negative: never)."""

    sensor: str = param("contraction", choices=FAULT_SENSORS, name="fault_sensor",
                        doc="the sensor(s) that freeze, jump and drop out")
    freeze_at: float = param(NEVER, name="fault_freeze_at", **_TIME,
                             doc="the sensor frozen (its last value held) from then")
    offset_at: float = param(NEVER, name="fault_offset_at", **_TIME,
                             doc="the sensor's offset jumps by fault_offset then")
    offset: float = param(0.0, low=-100.0, high=100.0, unit="mm or °C", name="fault_offset",
                          doc="the sensor's offset jump, in its unit")
    dropout_at: float = param(NEVER, name="fault_dropout_at", **_TIME,
                              doc="the sensor drops out (its last value held) then, "
                              "for fault_dropout_for")
    dropout_for: float = param(0.0, low=0.0, high=1e7, unit="s", name="fault_dropout_for",
                               doc="length of the dropout")
    break_at: float = param(NEVER, name="fault_break_at", **_TIME,
                            doc="the wire breaks (no contraction; it still heats) then")
    stuck_at: float = param(NEVER, name="fault_stuck_at", **_TIME,
                            doc="the driver sticks at the current flowing then")
    open_at: float = param(NEVER, name="fault_open_at", **_TIME,
                           doc="the heater's circuit opens (no current flows) then")


GROUPS = {"sensors": Sensors, "actuator": Actuator, "environment": Environment,
          "faults": Faults}


def bench_specs() -> tuple:
    """The bench's run parameters, in the order the plant declares them."""
    return tuple(spec for cls in GROUPS.values() for spec in specs(cls))


_DEFAULTS = {cls: cls() for cls in GROUPS.values()}


def is_default(instance) -> bool:
    return instance == _DEFAULTS[type(instance)]


def _ns(seconds: float) -> float:
    """A fault time in ns (float: exact for any time of a run); negative: never (inf)."""
    return math.inf if seconds < 0.0 else float(round(seconds * 1e9))


@dataclass(frozen=True)
class BenchSetup:
    """The four groups of one run (``RunConfig.bench``)."""

    sensors: Sensors = Sensors()
    actuator: Actuator = Actuator()
    environment: Environment = Environment()
    faults: Faults = Faults()

    @functools.cached_property
    def enabled(self) -> bool:
        """Whether anything differs from a perfect bench (the seed and the score aside);
        worked out once (``simulate`` asks at every run)."""
        plain = replace(_DEFAULTS[Sensors], seed=self.sensors.seed, score=self.sensors.score)
        return not (self.sensors == plain and is_default(self.actuator)
                    and is_default(self.environment) and is_default(self.faults))

    @property
    def noisy(self) -> bool:
        """Whether a sensor has noise (so that ``noise_seed`` changes the run)."""
        return self.sensors.noise > 0.0 or self.sensors.t_noise > 0.0

    def values(self) -> dict:
        """Flat parameter values by schema name (``current_delay``, ``noise_seed``)."""
        return {key: value for name in GROUPS for key, value in dump(getattr(self, name)).items()}

    def with_values(self, **values) -> BenchSetup:
        """This bench with parameters changed by their schema names (checked: a bad value is
        ParameterError naming it)."""
        merged = self.values()
        unknown = sorted(set(values) - set(merged))
        if unknown:
            raise ParameterError(unknown[0], values[unknown[0]], "is not a bench parameter")
        merged.update(values)
        return BenchSetup(**{name: build(cls, merged) for name, cls in GROUPS.items()})

    def describe(self) -> dict:
        """The groups that differ from their defaults (a perfect bench: {})."""
        return {name: asdict(getattr(self, name)) for name in GROUPS
                if not is_default(getattr(self, name))}

    @staticmethod
    def from_dict(data: dict | None) -> BenchSetup:
        data = data or {}
        return BenchSetup(**{name: cls(**(data.get(name) or {}))
                             for name, cls in GROUPS.items()})

    def packed(self, wire: Wire) -> np.ndarray:
        """Constants for ``kernel.bench_*`` (see ``kernel.BP_*``)."""
        s, a, e, f = self.sensors, self.actuator, self.environment, self.faults
        bp = np.zeros(kernel.BP_SIZE)
        for base, values in ((kernel.BP_SENSOR_Y, (s.noise, s.quantum, s.bias, s.lag, s.delay)),
                             (kernel.BP_SENSOR_T, (s.t_noise, s.t_quantum, s.t_bias, s.t_lag,
                                                   s.t_delay))):
            bp[base:base + kernel.SENSOR_FIELDS] = values
        bp[kernel.BP_A_DELAY] = a.delay
        bp[kernel.BP_A_QUANTUM] = a.quantum
        bp[kernel.BP_A_SLEW] = a.slew
        bp[kernel.BP_A_LAG] = a.lag
        packed_wire = wire.packed()
        bp[kernel.BP_T_REF] = packed_wire[kernel.W_TAMB]
        bp[kernel.BP_AMBIENT] = packed_wire[kernel.W_TAMB] + e.ambient_step
        bp[kernel.BP_AMBIENT_AT] = _ns(e.ambient_at) if e.ambient_step != 0.0 else math.inf
        bp[kernel.BP_HA] = packed_wire[kernel.W_HA] * e.convection_factor
        bp[kernel.BP_HA_AT] = (_ns(e.convection_at) if e.convection_factor != 1.0
                               else math.inf)
        bp[kernel.BP_FREEZE_AT] = _ns(f.freeze_at)
        bp[kernel.BP_OFFSET_AT] = _ns(f.offset_at)
        bp[kernel.BP_OFFSET] = f.offset
        bp[kernel.BP_DROPOUT_AT] = _ns(f.dropout_at)
        bp[kernel.BP_DROPOUT_END] = (math.inf if f.dropout_at < 0.0
                                     else _ns(f.dropout_at + f.dropout_for))
        bp[kernel.BP_BREAK_AT] = _ns(f.break_at)
        bp[kernel.BP_STUCK_AT] = _ns(f.stuck_at)
        bp[kernel.BP_OPEN_AT] = _ns(f.open_at)
        bp[kernel.BP_FAULT_Y] = f.sensor != "temperature"
        bp[kernel.BP_FAULT_T] = f.sensor != "contraction"
        offset = kernel.BS_RINGS
        for slot, delay in ((kernel.BP_RING_Y, s.delay), (kernel.BP_RING_T, s.t_delay),
                            (kernel.BP_RING_C, a.delay)):
            bp[slot] = offset
            offset += delay + 1
        bp[kernel.BP_STATE_SIZE] = offset
        return bp


class NoiseStream:
    """Standard normal draws of one sensor: draw k is the k-th of ``default_rng([seed,
    channel])``, drawn in blocks (a block boundary changes no value)."""

    BLOCK = 4096

    def __init__(self, seed: int, channel: int) -> None:
        self.rng = np.random.default_rng([int(seed), int(channel)])
        self.block = np.empty(0)
        self.index = 0

    def next(self) -> float:
        if self.index == len(self.block):
            self.block = self.rng.standard_normal(self.BLOCK)
            self.index = 0
        value = self.block[self.index]
        self.index += 1
        return float(value)


class Bench:
    """One run's bench: call ``sense`` at every sample, then ``actuate`` with the controller's
    command, then ``advance`` (not after the last sample). The in-process run and the plant
    node call these, in this order, with the same values."""

    def __init__(self, setup: BenchSetup, wire: Wire) -> None:
        self.setup = setup
        self.packed = setup.packed(wire)
        self.state = np.zeros(int(self.packed[kernel.BP_STATE_SIZE]))
        self.state[kernel.BS_STUCK] = math.nan
        seed = setup.sensors.seed
        self.noise_y = NoiseStream(seed, 0) if setup.sensors.noise > 0.0 else None
        self.noise_t = NoiseStream(seed, 1) if setup.sensors.t_noise > 0.0 else None
        self.last_t: int | None = None
        self.true_contraction = self.true_temperature = 0.0
        self.contraction = self.temperature = 0.0
        self.current = 0.0

    def sense(self, t_ns: int, plant) -> float:
        """Sample k at ``t_ns``: the environment changes due, the wire's true outputs
        (``true_contraction``, ``true_temperature``) and what the sensors give
        (``contraction``, returned, and ``temperature``)."""
        dt = 0.0 if self.last_t is None else (int(t_ns) - self.last_t) * kernel.NS
        self.last_t = int(t_ns)
        kernel.bench_environment(self.packed, float(t_ns), plant.packed)
        n_y = self.noise_y.next() if self.noise_y is not None else 0.0
        n_t = self.noise_t.next() if self.noise_t is not None else 0.0
        state = self.state
        self.contraction = kernel.bench_sense(self.packed, state, float(t_ns), dt,
                                              plant.contraction, plant.temperature, n_y, n_t)
        self.temperature = float(state[kernel.BS_OUT_T])
        self.true_contraction = float(state[kernel.BS_TRUE_Y])
        self.true_temperature = float(state[kernel.BS_TRUE_T])
        return self.contraction

    def actuate(self, command: float, dt: float) -> float:
        """The current that flows over the step of ``dt`` seconds after the sample last
        sensed, for the controller's ``command``."""
        if not math.isfinite(command) or command < 0.0:
            raise ParameterError("current", command, "must be finite and >= 0 A")
        self.current = kernel.bench_actuate(self.packed, self.state, float(self.last_t),
                                            float(dt), float(command))
        return self.current

    def advance(self, plant, current: float, dt: float, rk4: bool) -> float:
        """The wire advanced by ``dt`` with ``current`` (its Preisach input stays relative
        to the nominal ambient when the ambient changes)."""
        return plant.step(current, dt, rk4, self.packed[kernel.BP_T_REF])
