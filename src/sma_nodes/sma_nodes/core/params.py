"""Physical and numerical parameter sets, with the thesis's values as defaults.

Every dataclass validates itself on construction and raises :class:`ParameterError` naming the
field and the bad value, so that an invalid model can never be simulated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from sma_nodes.errors import ParameterError

LN100 = math.log(100.0)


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
    """Mixin: check every field is finite; subclasses add their own range checks."""

    def __post_init__(self) -> None:
        for item in fields(self):  # type: ignore[arg-type]
            value = getattr(self, item.name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                object.__setattr__(self, item.name,
                                   check_finite(type(self).__name__, item.name, value))
        self.validate()

    def validate(self) -> None:  # pragma: no cover - overridden
        """Range checks of the subclass."""


@dataclass(frozen=True)
class FodSurface(_Validated):
    """The fitted first-order-descending surface of eq. 5.4 (Table 5.1)."""

    x2: float = 0.0483
    x3: float = -47.2120
    x4: float = 0.1041
    x5: float = -23.7060
    u_max: float = 174.1
    u_min: float = 0.0
    y_sat: float = 12.54  # y(u_max, u_max): output at positive saturation, mm
    y_base: float = 0.0  # y(u_max, u_min): output at negative saturation, mm

    def validate(self) -> None:
        name = type(self).__name__
        check_range(name, "x2", self.x2, 0.0, low_open=True)
        check_range(name, "x4", self.x4, 0.0, low_open=True)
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

    length: float = 0.380  # m
    diameter: float = 0.3048e-3  # m (12 mil)
    density: float = 6500.0  # kg/m^3
    convection: float = 75.0  # h, W/m^2 °C
    heat_capacity: float = 460.0  # c_0, J/kg °C
    r_austenite: float = 4.5  # Ω
    r_martensite: float = 5.0  # Ω
    a_s: float = 53.0  # °C
    a_f: float = 80.0
    m_s: float = 47.0
    m_f: float = 19.0
    latent_heat: float = 0.0618  # H, as in the thesis code (Appendix B.1)
    t_ambient: float = 25.0  # °C
    y_max: float = 12.54  # maximum contraction, mm (eq. 5.5)

    def validate(self) -> None:
        name = type(self).__name__
        for positive in ("length", "diameter", "density", "convection", "heat_capacity",
                         "r_austenite", "r_martensite", "y_max"):
            check_range(name, positive, getattr(self, positive), 0.0, low_open=True)
        check_range(name, "latent_heat", self.latent_heat, 0.0)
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
class Gains(_Validated):
    """PID gains (eq. 4.1); non-negative as in the thesis."""

    kp: float
    ki: float
    kd: float

    def validate(self) -> None:
        for name in ("kp", "ki", "kd"):
            check_range("Gains", name, getattr(self, name), 0.0)

    def packed(self) -> np.ndarray:
        return np.array([self.kp, self.ki, self.kd])


@dataclass(frozen=True)
class CurrentLimits(_Validated):
    """Saturation of the controller output, A (Table 5.2: 1 A; no active cooling: 0 A)."""

    low: float = 0.0
    high: float = 1.0

    def validate(self) -> None:
        check_range("CurrentLimits", "low", self.low, 0.0)
        if self.high <= self.low:
            raise ParameterError("CurrentLimits.high", self.high,
                                 f"must be > low = {self.low:g}")

    def packed(self) -> np.ndarray:
        return np.array([self.low, self.high])
