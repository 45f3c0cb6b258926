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

"""Object wrappers over the kernel's state arrays: the Preisach simulator, the wire (plant) and
any controller. Nodes and tests use these; the fast run loop uses the same arrays."""

from __future__ import annotations

import math

import numpy as np

from sma_nodes.core import controllers, kernel
from sma_nodes.core.controllers import ControllerParams
from sma_nodes.core.controllers.pid import Gains
from sma_nodes.core.params import CurrentLimits, FodSurface, Wire
from sma_nodes.errors import ParameterError

MAX_CORNERS = 1 << 22  # a staircase this long means a pathological input; refuse to grow on


class Preisach:
    """Preisach hysteresis on the FOD surface, kept as the reduced memory sequence."""

    def __init__(self, surface: FodSurface | None = None, capacity: int = 64) -> None:
        self.surface = surface or FodSurface()
        self.packed = self.surface.packed()
        self.stairs = np.empty((capacity, kernel.STAIR_COLUMNS))
        self.meta = np.zeros(1, dtype=np.int64)
        self.output = 0.0
        self.reset()

    def reset(self) -> float:
        """Back to negative saturation (full martensite)."""
        self.output = kernel.preisach_reset(self.packed, self.stairs, self.meta)
        return self.output

    def grow(self) -> None:
        """Double the staircase capacity (the kernel asks for it by stopping early)."""
        size = 2 * len(self.stairs)
        if size > MAX_CORNERS:
            raise ParameterError("Preisach.capacity", size, "the reduced memory sequence "
                                 f"would exceed {MAX_CORNERS} corners")
        grown = np.empty((size, kernel.STAIR_COLUMNS))
        grown[: len(self.stairs)] = self.stairs
        self.stairs = grown

    def ensure_room(self) -> None:
        if self.meta[0] + 2 > len(self.stairs):
            self.grow()

    def update(self, u: float) -> float:
        """Feed one input value (°C above ambient); return the output (mm)."""
        u = float(u)
        if math.isnan(u):
            raise ParameterError("Preisach input", u, "must not be NaN")
        self.ensure_room()
        self.output = kernel.preisach_update(u, self.packed, self.stairs, self.meta)
        return self.output

    def corners(self) -> list[tuple[float, float]]:
        """The staircase (alpha_k, beta_k) of Appendix B.2."""
        n = int(self.meta[0])
        return list(zip(self.stairs[:n, kernel.ALPHA].tolist(),
                        self.stairs[:n, kernel.BETA].tolist()))

    def memory(self) -> list[float]:
        """The reduced memory sequence without the saturation corner: the alternating input
        extrema that still affect the output, ending with the current input (Table 2.1)."""
        corners = self.corners()
        sequence: list[float] = []
        for previous, corner in zip(corners, corners[1:]):
            value = corner[0] if corner[0] != previous[0] else corner[1]
            if not sequence or sequence[-1] != value:
                sequence.append(value)
        return sequence


class Plant:
    """The SMA wire under constant load: current in, temperature and contraction out."""

    def __init__(self, wire: Wire | None = None, surface: FodSurface | None = None) -> None:
        self.wire = wire or Wire()
        self.packed = self.wire.packed()
        self.preisach = Preisach(surface)
        self.state = np.zeros(2)
        self.reset()

    def reset(self) -> None:
        """Ambient temperature, full martensite, no contraction."""
        self.state[0] = self.wire.t_ambient
        self.state[1] = self.preisach.reset()

    @property
    def temperature(self) -> float:
        return float(self.state[0])

    @property
    def contraction(self) -> float:
        return float(self.state[1])

    def step(self, current: float, dt: float, rk4: bool = False,
             t_ref: float | None = None) -> float:
        """Hold ``current`` (A) for ``dt`` (s); return the new contraction (mm). ``t_ref``: the
        temperature the Preisach input is taken from, if not the ambient (``core.bench``)."""
        if not math.isfinite(current) or current < 0.0:
            raise ParameterError("current", current, "must be finite and >= 0 A")
        if not math.isfinite(dt) or dt <= 0.0:
            raise ParameterError("dt", dt, "must be finite and > 0 s")
        self.preisach.ensure_room()
        p = self.preisach
        if t_ref is None:
            return kernel.plant_step(float(current), float(dt), bool(rk4), self.packed,
                                     p.packed, self.state, p.stairs, p.meta)
        return kernel.plant_advance(float(current), float(dt), bool(rk4), self.packed,
                                    float(t_ref), p.packed, self.state, p.stairs, p.meta)


class Controller:
    """Any registered controller at the step grid: its parameters packed for its compiled step
    function, its state, the current limits. Nodes and tests use this; ``simulate`` passes the
    same arrays to the kernel's run loop."""

    def __init__(self, params: ControllerParams, limits: CurrentLimits | None = None,
                 wire: Wire | None = None, surface: FodSurface | None = None) -> None:
        self.spec = controllers.spec_of(params)
        self.compiled_step = kernel.compiled(self.spec.step)  # this controller's only
        self.wire = wire or Wire()
        self.surface = surface or FodSurface()
        self.limits = limits or CurrentLimits()
        self.params = params
        self.state = np.zeros(self.spec.state_size)
        self.reset()

    @property
    def params(self) -> ControllerParams:
        return self._params

    @params.setter
    def params(self, params: ControllerParams) -> None:
        """New parameters take effect at the next sample; the state is kept."""
        if params.controller != self.spec.name:
            raise ParameterError("controller", params.controller,
                                 f"this controller is {self.spec.name!r}")
        self._params = params
        self.packed = np.ascontiguousarray(self.spec.pack(params, self.wire, self.surface),
                                           dtype=float)

    @property
    def limits(self) -> CurrentLimits:
        return self._limits

    @limits.setter
    def limits(self, limits: CurrentLimits) -> None:
        self._limits = limits
        self.packed_limits = limits.packed()

    def reset(self) -> None:
        self.spec.init(self.packed, self.state)
        self._last_t = None

    def step(self, reference: float, contraction: float, t_ns: int) -> float:
        """One sample at time ``t_ns`` (integer ns); return the current (A)."""
        for name, value in (("reference", reference), ("contraction", contraction)):
            if not math.isfinite(value):
                raise ParameterError(name, value, "must be finite")
        if self._last_t is not None and t_ns <= self._last_t:
            raise ParameterError("t_ns", t_ns, f"must be after the previous sample "
                                 f"{int(self._last_t)} ns")
        self._last_t = t_ns
        return self.compiled_step(self.packed, self.state, float(reference),
                                  float(contraction), float(t_ns), self.packed_limits)

    _last_t: int | None = None


class Pid(Controller):
    """The PID controller of eq. 4.1 (``controllers.pid``), with ``gains`` for its parameters."""

    def __init__(self, gains: Gains, limits: CurrentLimits | None = None) -> None:
        super().__init__(gains, limits)

    @property
    def gains(self) -> Gains:
        return self.params

    @gains.setter
    def gains(self, gains: Gains) -> None:
        self.params = gains
