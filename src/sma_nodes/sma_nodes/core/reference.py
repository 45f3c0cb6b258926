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

"""Reference signals: the square wave of eq. 6.1 and the step.

Times are integer nanoseconds everywhere (the ROS clock's unit), so that a run computed in
process, one run through the ROS graph and one recomputed from a bag see the very same grid.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from sma_nodes.core.params import _Validated
from sma_nodes.core.schema import Spec, param, specs
from sma_nodes.errors import ParameterError

AMPLITUDE_MM = 8.0  # q of eq. 6.1
MAX_CYCLES = 1_000_000  # bounds the switch times a run keeps (16 MB at most)
MAX_DURATION_S = 1e7
KINDS = ("square", "step")
KIND = Spec("reference", str, "square", description="reference signal: square (eq. 6.1) or "
            "step", choices=KINDS, read_only=True)


@dataclass(frozen=True)
class SquareWave(_Validated):
    """r = q on ((i-1)τ, (i-1/2)τ], r = 0 on ((i-1/2)τ, iτ], i = 1..n (and r(0) = 0)."""

    frequency: float = param(0.25, low=1e-4, high=1000.0, unit="Hz",
                             doc="square wave frequency 1/tau")
    cycles: int = param(5, low=1, high=MAX_CYCLES, doc="whole cycles of the square wave")
    amplitude: float = param(AMPLITUDE_MM, low=1e-3, high=100.0, unit="mm",
                             doc="reference amplitude q")

    @property
    def kind(self) -> str:
        return "square"

    @property
    def duration_ns(self) -> int:
        return int(self.switch_times_ns()[-1])

    def switch_times_ns(self) -> np.ndarray:
        """t_k = k τ / 2 for k = 0..2n, rounded to the nanosecond (computed once: the reference
        node evaluates the wave at every step)."""
        return self._switches

    @functools.cached_property
    def _switches(self) -> np.ndarray:
        switches = np.rint(np.arange(2 * self.cycles + 1) * (0.5e9 / self.frequency))
        switches = switches.astype(np.int64)
        switches.flags.writeable = False
        return switches

    def targets(self) -> np.ndarray:
        """r_s^k for k = 1..2n: the target of the half period that ends at t_k."""
        return np.where(np.arange(1, 2 * self.cycles + 1) % 2 == 1, self.amplitude, 0.0)

    def values(self, t_ns: np.ndarray | int) -> np.ndarray:
        """r at the given times: q inside heating half periods (left-open intervals), else 0."""
        switches = self.switch_times_ns()
        half = np.searchsorted(switches, np.asarray(t_ns, dtype=np.int64), side="left") - 1
        inside = (half >= 0) & (half < 2 * self.cycles)
        return np.where(inside & (half % 2 == 0), self.amplitude, 0.0)

    def describe(self) -> dict:
        return {"kind": "square", "frequency": self.frequency, "cycles": self.cycles,
                "amplitude": self.amplitude}


@dataclass(frozen=True)
class Step(_Validated):
    """r = q for all 0 < t <= duration (and r(0) = 0)."""

    duration: float = param(50.0, low=1e-3, high=MAX_DURATION_S, unit="s",
                            doc="step duration")
    amplitude: float = param(AMPLITUDE_MM, low=1e-3, high=100.0, unit="mm",
                             doc="reference amplitude q")

    @property
    def kind(self) -> str:
        return "step"

    @property
    def duration_ns(self) -> int:
        return int(round(self.duration * 1e9))

    def switch_times_ns(self) -> np.ndarray:
        """The step switches once, at 0; the run ends at ``duration``."""
        return np.array([0, self.duration_ns], dtype=np.int64)

    def targets(self) -> None:
        """A step has no switch times to score: J2 and J3 are undefined."""
        return None

    def values(self, t_ns: np.ndarray | int) -> np.ndarray:
        t_ns = np.asarray(t_ns, dtype=np.int64)
        return np.where((t_ns > 0) & (t_ns <= self.duration_ns), self.amplitude, 0.0)

    def describe(self) -> dict:
        return {"kind": "step", "duration": self.duration, "amplitude": self.amplitude}


Reference = SquareWave | Step


CLASSES = {"square": SquareWave, "step": Step}


def reference_specs() -> tuple[Spec, ...]:
    """The reference's run parameters: its kind, then the fields of both kinds (once each)."""
    seen: dict[str, Spec] = {KIND.name: KIND}
    for cls in CLASSES.values():
        for spec in specs(cls):
            seen.setdefault(spec.name, spec)
    return tuple(seen.values())


def reference_from_values(values: dict) -> Reference:
    """The reference from flat parameter values (kind ``reference`` and the kind's fields;
    missing fields take their defaults)."""
    kind = KIND.check(values.get("reference", KIND.default))
    cls = CLASSES[kind]
    return cls(**{s.name: values[s.name] for s in specs(cls) if s.name in values})


def reference_from_dict(data: dict) -> Reference:
    """Inverse of ``describe()`` (used to read a run's configuration back from a bag)."""
    if not isinstance(data, dict) or data.get("kind") not in CLASSES:
        raise ParameterError("reference.kind", data.get("kind") if isinstance(data, dict)
                             else data, f"must be one of {list(KINDS)}")
    cls = CLASSES[data["kind"]]
    names = {s.name for s in specs(cls)}
    unknown = set(data) - names - {"kind"}
    if unknown:
        raise ParameterError("reference", sorted(unknown), f"unknown for a {data['kind']} "
                             f"reference (known: {', '.join(sorted(names))})")
    return cls(**{k: v for k, v in data.items() if k != "kind"})
