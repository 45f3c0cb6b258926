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

"""The optimiser's search space: one dimension per tunable controller parameter, each with its
bounds, the scale it is searched on and the range of its random starting points.

This is the contract between the run schema (which declares every controller parameter once,
with its range) and the optimisers (which see only vectors ``x`` and this space). Gains span
decades and the best ones are often exactly zero (the 0.25 Hz J1 optimum has Ki = Kd = 0), so
a linear box in (0, high) makes the region of small gains a sliver of the volume; ``log0``
searches log10 of the value over [floor, high] and maps the lowest ``zero_fraction`` of the unit
interval to exactly 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from sma_nodes.errors import ParameterError

SCALES = ("linear", "log", "log0")


@dataclass(frozen=True)
class Dimension:
    """One searched parameter.

    ``low``/``high`` bound the value; ``start_high`` bounds the seeded random starts (uniform
    in [low, start_high], as the thesis-era multi-start did); ``floor`` is the smallest
    non-zero magnitude of a ``log``/``log0`` scale; ``zero_fraction`` is the share of the unit
    interval that ``log0`` maps to exactly 0.
    """

    name: str
    low: float
    high: float
    scale: str = "log0"
    start_high: float | None = None
    floor: float = 1e-4
    zero_fraction: float = 0.1

    def __post_init__(self) -> None:
        if self.scale not in SCALES:
            raise ParameterError(f"{self.name}.scale", self.scale, f"must be one of {SCALES}")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ParameterError(f"{self.name}.high", self.high,
                                 f"must be finite and > low = {self.low:g}")
        if self.scale != "linear" and not 0.0 < self.floor < self.high:
            raise ParameterError(f"{self.name}.floor", self.floor,
                                 f"must be in (0, high = {self.high:g})")
        if self.scale == "log" and self.low <= 0.0:
            raise ParameterError(f"{self.name}.low", self.low, "a log scale needs low > 0")

    @property
    def starts_high(self) -> float:
        return self.high if self.start_high is None else self.start_high

    def from_unit(self, u: float) -> float:
        """The value at position ``u`` in [0, 1] of this dimension's scale."""
        u = min(max(float(u), 0.0), 1.0)
        if self.scale == "linear":
            return self.low + u * (self.high - self.low)
        low = max(self.low, self.floor)
        if self.scale == "log0":
            if u < self.zero_fraction:
                return max(self.low, 0.0)
            u = (u - self.zero_fraction) / (1.0 - self.zero_fraction)
        return float(10.0 ** (math.log10(low) + u * (math.log10(self.high) - math.log10(low))))

    def to_unit(self, x: float) -> float:
        """Inverse of ``from_unit`` (0 maps to the middle of log0's zero band)."""
        x = min(max(float(x), self.low), self.high)
        if self.scale == "linear":
            return (x - self.low) / (self.high - self.low)
        low = max(self.low, self.floor)
        if self.scale == "log0" and x < low:
            return 0.5 * self.zero_fraction
        u = ((math.log10(max(x, low)) - math.log10(low))
             / (math.log10(self.high) - math.log10(low)))
        if self.scale == "log0":
            u = self.zero_fraction + u * (1.0 - self.zero_fraction)
        return u


@dataclass(frozen=True)
class SearchSpace:
    """The dimensions of a search, in the order of the vectors ``x`` the optimisers pass."""

    dimensions: tuple[Dimension, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.dimensions)

    @property
    def size(self) -> int:
        return len(self.dimensions)

    @property
    def low(self) -> np.ndarray:
        return np.array([d.low for d in self.dimensions])

    @property
    def high(self) -> np.ndarray:
        return np.array([d.high for d in self.dimensions])

    def clip(self, x: Sequence[float]) -> np.ndarray:
        return np.clip(np.asarray(x, dtype=float), self.low, self.high)

    def from_unit(self, u: Sequence[float]) -> np.ndarray:
        return np.array([d.from_unit(v) for d, v in zip(self.dimensions, u)])

    def to_unit(self, x: Sequence[float]) -> np.ndarray:
        return np.array([d.to_unit(v) for d, v in zip(self.dimensions, x)])

    def random_starts(self, count: int, rng: np.random.Generator) -> list[np.ndarray]:
        """``count`` seeded starts, uniform in [low, start_high] per dimension (for PID this
        draws exactly the points the optimiser drew before the space existed)."""
        high = [d.starts_high for d in self.dimensions]
        low = [d.low for d in self.dimensions]
        return [np.asarray(rng.uniform(low, high), dtype=float) for _ in range(count)]

    def check(self, x: Sequence[float], what: str = "start") -> np.ndarray:
        """``x`` as a vector inside the bounds, or ParameterError naming the entry."""
        values = np.asarray(x, dtype=float)
        if values.shape != (self.size,):
            raise ParameterError(what, [float(v) for v in np.atleast_1d(values)],
                                 f"needs {self.size} values ({', '.join(self.names)})")
        for d, v in zip(self.dimensions, values):
            if not (math.isfinite(v) and d.low <= v <= d.high):
                raise ParameterError(f"{what} {d.name}", float(v),
                                     f"must be in [{d.low:g}, {d.high:g}]")
        return values

    def points(self, given: Sequence, what: str = "--start") -> list[np.ndarray]:
        """Given starting points, each checked by ``check``: ``X1,X2,...`` texts, one point
        each (the CLI's ``--start``), or numbers, whole points one after another in one flat
        list (the optimiser node's ``start`` parameter; ``[0.0]`` or ``[]`` for none)."""
        names = ",".join(n.upper() for n in self.names)
        if any(isinstance(item, str) for item in given):
            found = []
            for text in given:
                try:
                    point = [float(v) for v in str(text).split(",")]
                except ValueError:
                    point = []
                if len(point) != self.size:
                    raise ParameterError(what, text, f"takes {names}")
                found.append(self.check(point, what))
            return found
        flat = [float(v) for v in given]
        if flat in ([], [0.0]):
            return []
        if len(flat) % self.size:
            raise ParameterError(what, flat, f"needs groups of {self.size} values ({names})")
        return [self.check(flat[k:k + self.size], what) for k in range(0, len(flat), self.size)]

    def with_bounds(self, name: str, low: float, high: float) -> SearchSpace:
        """This space with the dimension ``name`` searched over [low, high] instead, within its
        declared bounds (its scale kept; random starts stay inside the new bounds)."""
        if name not in self.names:
            raise ParameterError("bounds", name, f"names no dimension of {list(self.names)}")
        old = self.dimensions[self.names.index(name)]
        for what, value in (("low", low), ("high", high)):
            if not (math.isfinite(value) and old.low <= value <= old.high):
                raise ParameterError(f"{name}.{what}", value,
                                     f"must be in [{old.low:g}, {old.high:g}]")
        if not low < high:
            raise ParameterError(f"{name}.high", high, f"must be > low = {low:g}")
        floor = min(old.floor, 0.5 * high) if low <= 0.0 else min(old.floor, low)
        start_high = min(old.starts_high, high)
        new = replace(old, low=float(low), high=float(high), floor=floor,
                      start_high=start_high if start_high > low else None)
        return SearchSpace(tuple(new if d.name == name else d for d in self.dimensions))
