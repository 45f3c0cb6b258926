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

"""Time stepping schemes of section 5.2 / Table 5.4, as integer-nanosecond step grids.

Every scheme lands exactly on each switch time of the reference (a step that would overrun a
switch is shortened), so the costs J2 and J3 read samples taken at the switch times themselves.

* ``fd`` / ``rk4``: fixed ``dt`` (``rk4`` is the thesis's RK4 at 1 ms).
* ``v-fd`` / ``v-rk4`` / ``v-rkfd``: ``fine_dt`` (1 ms) for ``fine_window`` (1 s) after each
  switch, ``coarse_dt`` (10 ms) for the rest of the half period; forward difference, RK4, or RK4
  on the fine part and forward difference on the coarse part.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from sma_nodes.core.params import _Validated
from sma_nodes.core.reference import Reference
from sma_nodes.core.schema import param
from sma_nodes.errors import ParameterError

# scheme name -> (variable step?, RK4 on fine steps?, RK4 on coarse steps?)
SCHEMES: dict[str, tuple[bool, bool, bool]] = {
    "v-fd": (True, False, False),
    "v-rk4": (True, True, True),
    "v-rkfd": (True, True, False),
    "fd": (False, False, False),
    "rk4": (False, True, True),
}
CHUNK_STEPS = 1 << 16  # steps per chunk when streaming a run
MAX_STEPS = 10_000_000  # a run's steps: bounds the grid a lockstep node holds (~160 MB)


@dataclass(frozen=True)
class Scheme(_Validated):
    """A named time-stepping scheme; ``dt`` applies to the fixed schemes only."""

    name: str = param("v-fd", choices=tuple(sorted(SCHEMES)), name="scheme", read_only=True,
                      doc="time stepping scheme (section 5.2, Table 5.4)")
    dt: float = param(1e-3, low=1e-5, high=10.0, unit="s", read_only=True,
                      doc="step of the fixed schemes fd/rk4 and of realtime mode")
    fine_dt: float = param(1e-3, low=1e-5, high=10.0, unit="s", read_only=True,
                           doc="variable schemes: step after each switch")
    coarse_dt: float = param(1e-2, low=1e-5, high=10.0, unit="s", read_only=True,
                             doc="variable schemes: step for the rest of each half period")
    fine_window: float = param(1.0, low=0.0, high=1e7, unit="s", read_only=True,
                               doc="variable schemes: time after each switch on fine_dt")

    @property
    def variable(self) -> bool:
        return SCHEMES[self.name][0]

    def describe(self) -> dict:
        data = {"name": self.name}
        if self.variable:
            data.update(fine_dt=self.fine_dt, coarse_dt=self.coarse_dt,
                        fine_window=self.fine_window)
        else:
            data["dt"] = self.dt
        return data

    def pieces(self, start: int, end: int) -> list[tuple[int, int, int, bool]]:
        """Uniform pieces ``(first_ns, step_ns, count, rk4)`` covering one half period
        [start, end]: step k of a piece ends at ``first_ns + k * step_ns``, k = 1..count."""
        _, rk4_fine, rk4_coarse = SCHEMES[self.name]
        if self.variable:
            fine_end = min(start + int(round(self.fine_window * 1e9)), end)
            parts = [(start, fine_end, int(round(self.fine_dt * 1e9)), rk4_fine),
                     (fine_end, end, int(round(self.coarse_dt * 1e9)), rk4_coarse)]
        else:
            parts = [(start, end, int(round(self.dt * 1e9)), rk4_fine)]
        result = []
        for first, last, step, rk4 in parts:
            whole = (last - first) // step
            if whole:
                result.append((first, step, whole, rk4))
            rest = last - first - whole * step
            if rest:
                result.append((first + whole * step, rest, 1, rk4))
        return result

    def chunks(self, reference: Reference,
               max_steps: int = CHUNK_STEPS) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield the run's grid as ``(t_ns, rk4)`` chunks: ``t_ns`` holds m+1 samples (the first
        is the last of the previous chunk), ``rk4`` m step flags. Memory stays O(max_steps)."""
        switches = reference.switch_times_ns()
        times: list[np.ndarray] = []
        flags: list[np.ndarray] = []
        pending = 0
        last_time = 0
        for start, end in zip(switches[:-1], switches[1:]):
            for first, step, count, rk4 in self.pieces(int(start), int(end)):
                done = 0
                while done < count:
                    take = min(count - done, max_steps - pending)
                    k = np.arange(done + 1, done + take + 1, dtype=np.int64)
                    times.append(first + k * step)
                    flags.append(np.full(take, rk4, dtype=np.int8))
                    pending += take
                    done += take
                    if pending == max_steps:
                        t_ns = np.concatenate([[last_time], *times])
                        yield t_ns, np.concatenate(flags)
                        last_time = int(t_ns[-1])
                        times, flags, pending = [], [], 0
        if pending:
            yield np.concatenate([[last_time], *times]), np.concatenate(flags)

    def count_steps(self, reference: Reference) -> int:
        """The number of steps of a run, without building its grid (a half period's pieces
        depend only on its length, and a run's half periods have at most two lengths)."""
        lengths, counts = np.unique(np.diff(reference.switch_times_ns()), return_counts=True)
        return int(sum(int(c) * sum(p[2] for p in self.pieces(0, int(length)))
                       for length, c in zip(lengths, counts)))

    def check_steps(self, reference: Reference) -> int:
        """The run's step count, or ParameterError if it exceeds ``MAX_STEPS`` (checked by every
        entry point before anything starts: memory stays bounded)."""
        steps = self.count_steps(reference)
        if steps > MAX_STEPS:
            raise ParameterError("steps", steps, f"must be <= {MAX_STEPS:,} (fewer cycles, a "
                                 "shorter duration or a coarser step)")
        return steps

    def grid(self, reference: Reference) -> tuple[np.ndarray, np.ndarray]:
        """The whole grid at once: ``(t_ns, rk4)`` with N+1 samples and N step flags."""
        return next(self.chunks(reference, max_steps=1 << 62))
