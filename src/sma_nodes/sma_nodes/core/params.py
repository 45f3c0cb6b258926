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

"""Physical parameter sets, with the thesis's values as defaults, declared in the run schema.

Every dataclass validates itself on construction (ranges from ``schema.param``, cross-field
checks in ``validate``) and raises :class:`ParameterError` naming the field and the bad value,
so that an invalid model can never be simulated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sma_nodes.core.schema import check_fields, param
from sma_nodes.errors import ParameterError


def check_finite(owner: str, name: str, value: float) -> float:
    """Return ``value`` as a float, or raise if it is not a finite real number."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{owner}.{name}", value, "must be a real number") from None
    if not math.isfinite(number):
        raise ParameterError(f"{owner}.{name}", value, "must be finite")
    return number


def check_range(owner: str, name: str, value: float, low: float | None = None,
                high: float | None = None, low_open: bool = False) -> float:
    """Check ``low <= value <= high`` (``low < value`` when ``low_open``)."""
    number = check_finite(owner, name, value)
    if low is not None and (number <= low if low_open else number < low):
        raise ParameterError(f"{owner}.{name}", value,
                             f"must be {'>' if low_open else '>='} {low:g}")
    if high is not None and number > high:
        raise ParameterError(f"{owner}.{name}", value, f"must be <= {high:g}")
    return number


class _Validated:
    """Mixin: check every field declared in the run schema (type and range, see
    ``schema.param``); subclasses add their cross-field checks in ``validate``."""

    def __post_init__(self) -> None:
        check_fields(self)
        self.validate()

    def validate(self) -> None:
        """Cross-field checks of the subclass."""


@dataclass(frozen=True)
class FodSurface(_Validated):
    """The fitted first-order-descending surface of eq. 5.4 (Table 5.1)."""

    x2: float = param(0.0483, low=0.0, high=10.0, low_open=True, unit="1/°C",
                      doc="x2 of eq. 5.4 (alpha slope)")
    x3: float = param(-47.2120, low=-1000.0, high=1000.0, unit="°C",
                      doc="x3 of eq. 5.4 (alpha offset)")
    x4: float = param(0.1041, low=0.0, high=10.0, low_open=True, unit="1/°C",
                      doc="x4 of eq. 5.4 (beta slope)")
    x5: float = param(-23.7060, low=-1000.0, high=1000.0, unit="°C",
                      doc="x5 of eq. 5.4 (beta offset)")
    u_max: float = param(174.1, low=-1000.0, high=1000.0, unit="°C above ambient",
                         doc="input of positive saturation")
    u_min: float = param(0.0, low=-1000.0, high=1000.0, unit="°C above ambient",
                         doc="input of negative saturation")
    y_sat: float = param(12.54, low=-1000.0, high=1000.0, unit="mm",
                         doc="output at positive saturation, y(u_max, u_max)")
    y_base: float = param(0.0, low=-1000.0, high=1000.0, unit="mm",
                          doc="output at negative saturation, y(u_max, u_min)")

    def validate(self) -> None:
        name = type(self).__name__
        if self.u_max <= self.u_min:
            raise ParameterError(f"{name}.u_max", self.u_max,
                                 f"must be > u_min = {self.u_min:g}")
        if self.y_sat <= self.y_base:
            raise ParameterError(f"{name}.y_sat", self.y_sat,
                                 f"must be > y_base = {self.y_base:g}")

    @property
    def c1(self) -> float:
        """The scale printed under eq. 5.4 (its two [1+e^{-x4(u_min+x5)}] factors cancel)."""
        e_min = math.exp(-self.x4 * (self.u_min + self.x5))
        e_max = math.exp(-self.x4 * (self.u_max + self.x5))
        return ((self.y_sat - self.y_base) * (1.0 + math.exp(-self.x2 * (self.u_max + self.x3)))
                * (1.0 + e_max) / (e_min - e_max))

    def surface(self, alpha: float | np.ndarray, beta: float | np.ndarray) -> np.ndarray:
        """F(alpha, beta): output after rising from negative saturation to alpha, then falling
        to beta (vectorised reference implementation of eq. 5.4, used by tests and plots)."""
        alpha = np.asarray(alpha, dtype=float)
        beta = np.asarray(beta, dtype=float)
        e_beta = np.exp(-self.x4 * (beta + self.x5))
        e_min = math.exp(-self.x4 * (self.u_min + self.x5))
        return (self.c1 * (e_min - e_beta)
                / ((1.0 + np.exp(-self.x2 * (alpha + self.x3))) * (1.0 + e_beta)) + self.y_base)

    def packed(self) -> np.ndarray:
        """Constants for the compiled kernel (see ``kernel.FOD_*`` indices)."""
        return np.array([self.x2, self.x3, self.x4, self.x5, self.u_min, self.u_max,
                         self.y_base, self.y_sat, self.c1,
                         math.exp(-self.x4 * (self.u_min + self.x5))])


@dataclass(frozen=True)
class Wire(_Validated):
    """The NiTi wire and its heating model (eq. 5.2-5.8, Tables 5.2 and 5.3). SI units, °C."""

    length: float = param(0.380, low=1e-3, high=10.0, unit="m", doc="wire length")
    diameter: float = param(0.3048e-3, low=1e-6, high=1e-2, unit="m",
                            doc="wire diameter (12 mil)")
    density: float = param(6500.0, low=1.0, high=1e5, unit="kg/m^3", doc="density")
    convection: float = param(75.0, low=1e-3, high=1e4, unit="W/m^2 °C",
                              doc="convection coefficient h")
    heat_capacity: float = param(460.0, low=1.0, high=1e5, unit="J/kg °C",
                                 doc="specific heat c_0")
    r_austenite: float = param(4.5, low=1e-3, high=1e3, unit="ohm", doc="resistance R_a")
    r_martensite: float = param(5.0, low=1e-3, high=1e3, unit="ohm", doc="resistance R_m")
    a_s: float = param(53.0, low=-100.0, high=500.0, unit="°C", doc="austenite start A_s")
    a_f: float = param(80.0, low=-100.0, high=500.0, unit="°C", doc="austenite finish A_f")
    m_s: float = param(47.0, low=-100.0, high=500.0, unit="°C", doc="martensite start M_s")
    m_f: float = param(19.0, low=-100.0, high=500.0, unit="°C", doc="martensite finish M_f")
    latent_heat: float = param(0.0618, low=0.0, high=1e6, unit="",
                               doc="H of eq. 5.7-5.8 (thesis code, Appendix B.1)")
    t_ambient: float = param(25.0, low=-50.0, high=100.0, unit="°C",
                             doc="ambient temperature")
    y_max: float = param(12.54, low=1e-3, high=1e3, unit="mm",
                         doc="maximum contraction (eq. 5.5)")

    def validate(self) -> None:
        name = type(self).__name__
        if self.a_f <= self.a_s:
            raise ParameterError(f"{name}.a_f", self.a_f, f"must be > a_s = {self.a_s:g}")
        if self.m_s <= self.m_f:
            raise ParameterError(f"{name}.m_s", self.m_s, f"must be > m_f = {self.m_f:g}")

    @property
    def volume(self) -> float:
        return math.pi * (self.diameter / 2.0) ** 2 * self.length

    @property
    def area(self) -> float:
        return math.pi * self.diameter * self.length

    @property
    def h_a(self) -> float:
        """Convective conductance h·A, W/°C."""
        return self.convection * self.area

    @property
    def rho_c0_v(self) -> float:
        """Heat capacity of the whole wire outside the transformation windows, J/°C."""
        return self.density * self.heat_capacity * self.volume

    @property
    def time_constant(self) -> float:
        """Cooling time constant ρ c_0 V / (h A), s (eq. 6.4)."""
        return self.rho_c0_v / self.h_a

    def packed(self) -> np.ndarray:
        """Constants for the compiled kernel (see ``kernel.WIRE_*`` indices)."""
        return np.array([self.h_a, self.density * self.volume, self.heat_capacity,
                         self.latent_heat, self.a_s, self.a_f, self.m_s, self.m_f,
                         self.t_ambient, self.r_austenite, self.r_martensite, self.y_max])


@dataclass(frozen=True)
class CurrentLimits(_Validated):
    """Saturation of the controller output, A (Table 5.2: 1 A; no active cooling: 0 A)."""

    low: float = param(0.0, low=0.0, high=100.0, unit="A", name="current_min",
                       doc="lower current limit (no active cooling: 0)")
    high: float = param(1.0, low=0.0, high=100.0, unit="A", name="current_max",
                        doc="upper current limit (Table 5.2: 1 A)")

    def validate(self) -> None:
        if self.high <= self.low:
            raise ParameterError("CurrentLimits.high", self.high,
                                 f"must be > low = {self.low:g}")

    def packed(self) -> np.ndarray:
        return np.array([self.low, self.high])
