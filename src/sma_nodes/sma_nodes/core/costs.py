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

"""Tracking costs J1, J2, J3 and their normalized errors (eq. 6.2-6.8).

One implementation, fed in chunks: the in-process run streams its chunks into it, and the
offline evaluation of a bag feeds it the recorded arrays in one go.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from sma_nodes.core.reference import Reference
from sma_nodes.errors import SmaError

DELTA_Y_D = 7.4  # desired travel Δy_d of J3, mm (2 % strain)
THESIS_COSTS = ("j1", "j2", "j3")
# sums over the run's step responses (core.response): computed only for runs that ask for them
RESPONSE_COSTS = ("iae", "ise", "itae")
COSTS = THESIS_COSTS + RESPONSE_COSTS


@dataclass(frozen=True)
class Costs:
    """The thesis's three costs and their normalized errors (None where undefined: J2, J3 of a
    step), and the step-response costs IAE, ISE, ITAE summed over the run's responses (None
    unless the run computed its step response: ``simulate(response=True)``, the graph, a bag),
    each normalized by the same integral of the reference (of |r|, r², t |r|)."""

    j1: float
    j1_normalized: float
    j2: float | None
    j2_normalized: float | None
    j3: float | None
    j3_normalized: float | None
    iae: float | None = None
    iae_normalized: float | None = None
    ise: float | None = None
    ise_normalized: float | None = None
    itae: float | None = None
    itae_normalized: float | None = None

    def value(self, name: str, normalized: bool = False) -> float:
        result = getattr(self, f"{name}_normalized" if normalized else name)
        if result is None and name in RESPONSE_COSTS:
            raise SmaError(f"cost {name!r} is undefined for this run (no step response was "
                           "computed, or the reference never steps to a target)")
        if result is None:
            raise SmaError(f"cost {name!r} is undefined for this reference (a step has no "
                           "switch times)")
        return result

    def with_response(self, response: dict) -> Costs:
        """These costs and the step-response costs of ``response`` (``core.response``)."""
        steps = response["by_step"]
        if not steps:
            return self
        totals = {}
        for name in RESPONSE_COSTS:
            total = sum(s[name] for s in steps)
            scale = sum(s[f"{name}_reference"] for s in steps)
            totals.update({name: total, f"{name}_normalized": total / scale if scale else None})
        return replace(self, **totals)

    def as_dict(self) -> dict:
        return asdict(self)


def samples(t_ns, r, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample times (ns, int64), reference and contraction as the accumulators take them."""
    return (np.asarray(t_ns, dtype=np.int64), np.asarray(r, dtype=float),
            np.asarray(y, dtype=float))


class CostAccumulator:
    """Accumulates ∫(r-y)² dt, ∫r² dt (trapezoid on the step grid) and the contraction at the
    reference's switch times, over samples given in time order, in any number of chunks."""

    def __init__(self, reference: Reference, travel: float = DELTA_Y_D) -> None:
        self.reference = reference
        self.travel = travel
        switches = reference.switch_times_ns()
        self._switches = switches[1:] if reference.targets() is not None else switches[:0]
        self._switch_y = np.full(len(self._switches), np.nan)
        self._last: tuple[int, float, float] | None = None
        self._error_integral = 0.0
        self._energy = 0.0
        self.samples = 0

    def feed(self, t_ns: np.ndarray, r: np.ndarray, y: np.ndarray) -> None:
        """Add samples (not repeating any already fed)."""
        t_ns, r, y = samples(t_ns, r, y)
        if not len(t_ns):
            return
        dt = np.diff(t_ns) * 1e-9
        error2 = (r - y) ** 2
        r2 = r * r
        if self._last is not None:  # the interval from the previous chunk's last sample
            t0, r0, y0 = self._last
            gap = (int(t_ns[0]) - t0) * 1e-9
            if gap <= 0 or (len(dt) and dt.min() <= 0):
                raise SmaError("cost samples are not in strictly increasing time order")
            self._error_integral += 0.5 * ((r0 - y0) ** 2 + float(error2[0])) * gap
            self._energy += 0.5 * (r0 * r0 + float(r2[0])) * gap
        elif len(dt) and dt.min() <= 0:
            raise SmaError("cost samples are not in strictly increasing time order")
        # plain sums, not np.dot: BLAS threads would fight the worker processes for the cores
        self._error_integral += 0.5 * float(np.sum((error2[1:] + error2[:-1]) * dt))
        self._energy += 0.5 * float(np.sum((r2[1:] + r2[:-1]) * dt))
        if len(self._switches):
            index = np.searchsorted(t_ns, self._switches)
            hit = (index < len(t_ns)) & (t_ns[np.minimum(index, len(t_ns) - 1)] == self._switches)
            self._switch_y[hit] = y[index[hit]]
        self.samples += len(t_ns)
        self._last = (int(t_ns[-1]), float(r[-1]), float(y[-1]))

    def result(self) -> Costs:
        """The costs of everything fed so far; J2/J3 need every switch time to be sampled."""
        if self._energy <= 0.0:
            raise SmaError("cannot normalise J1: the reference has no energy over the samples")
        j1 = self._error_integral
        targets = self.reference.targets()
        if targets is None:
            return Costs(j1, j1 / self._energy, None, None, None, None)
        if np.isnan(self._switch_y).any():
            missing = self._switches[np.isnan(self._switch_y)]
            raise SmaError(f"no sample at {len(missing)} switch time(s), first at "
                           f"{missing[0] * 1e-9:.9f} s: the run is incomplete")
        j2 = float(np.sum((self._switch_y - targets) ** 2))
        j2n = j2 / float(np.sum(targets ** 2))
        travel = np.abs(np.diff(self._switch_y))
        j3 = float(np.sum((travel - self.travel) ** 2))
        j3n = j3 / (len(travel) * self.travel ** 2)
        return Costs(j1, j1 / self._energy, j2, j2n, j3, j3n)


def compute_costs(reference: Reference, t_ns: np.ndarray, r: np.ndarray,
                  y: np.ndarray) -> Costs:
    """Costs of a whole recorded or simulated trajectory."""
    accumulator = CostAccumulator(reference)
    accumulator.feed(t_ns, r, y)
    return accumulator.result()
