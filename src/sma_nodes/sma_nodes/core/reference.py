"""Reference signals: the square wave of eq. 6.1 and the step.

Times are integer nanoseconds everywhere (the ROS clock's unit), so that a run computed in
process, one run through the ROS graph and one recomputed from a bag see the very same grid.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from sma_nodes.core.params import _Validated, check_range
from sma_nodes.errors import ParameterError

AMPLITUDE_MM = 8.0  # q of eq. 6.1


@dataclass(frozen=True)
class SquareWave(_Validated):
    """r = q on ((i-1)τ, (i-1/2)τ], r = 0 on ((i-1/2)τ, iτ], i = 1..n (and r(0) = 0)."""

    frequency: float
    cycles: int = 5
    amplitude: float = AMPLITUDE_MM

    def validate(self) -> None:
        check_range("SquareWave", "frequency", self.frequency, 0.0, 1000.0, low_open=True)
        check_range("SquareWave", "amplitude", self.amplitude, 0.0, low_open=True)
        if int(self.cycles) != self.cycles or self.cycles < 1:
            raise ParameterError("SquareWave.cycles", self.cycles, "must be a whole number >= 1")
        object.__setattr__(self, "cycles", int(self.cycles))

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

    duration: float = 50.0
    amplitude: float = AMPLITUDE_MM

    def validate(self) -> None:
        check_range("Step", "duration", self.duration, 0.0, 1e7, low_open=True)
        check_range("Step", "amplitude", self.amplitude, 0.0, low_open=True)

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


def reference_from_dict(data: dict) -> Reference:
    """Inverse of ``describe()`` (used to read a run's configuration back from a bag)."""
    if data.get("kind") == "square":
        return SquareWave(frequency=data["frequency"], cycles=data["cycles"],
                          amplitude=data["amplitude"])
    if data.get("kind") == "step":
        return Step(duration=data["duration"], amplitude=data["amplitude"])
    raise ParameterError("reference.kind", data.get("kind"), "must be 'square' or 'step'")
