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

"""The open-loop excitation that ``sma-rig excite`` applies to a wire to collect identification
data: seeded random current levels held for seconds.

The sequence is designed so that a fit of the FOD surface and the heat loss is well conditioned
(section 5.1 fits the surface to temperature-contraction loops):

* every sixth segment is the full current (``current_max``, held ``hold_max``): the wire heats
  towards full austenite, which pins ``y_sat`` and the rising branch's upper end;
* three segments later comes a cooling phase (0 A for 2 ``hold_max``: 12 s by default, the
  thesis wire's 98 % cooling time, section 6.1): back to (nearly) full martensite, which pins
  the falling branch's lower end and the cooling rate, hence ``convection``;
* the segments in between are random levels (uniform in heating power, i.e. in the steady
  temperature rise ``R i^2 / (h A)``, between 5 % and 90 % of the full power), held a random
  ``hold_min``..``hold_max`` seconds: partial transformations up and down, i.e. minor loops
  inside the major one, at every depth.

A level is a function of time only, so the exciter node, the in-process run and a test draw
the same current at the same sample from the same seed.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from sma_nodes.core.params import _Validated, check_range
from sma_nodes.errors import ParameterError

FULL_EVERY = 6  # segment k is the full current when k % FULL_EVERY == 0 ...
COOL_AT = 3  # ... and a cooling phase (0 A) when k % FULL_EVERY == COOL_AT
COOL_FACTOR = 2.0  # a cooling phase lasts COOL_FACTOR * hold_max
POWER_RANGE = (0.05, 0.90)  # random levels: this fraction of the full heating power


@dataclass(frozen=True)
class Excitation(_Validated):
    """Seeded random current levels (A) held for ``hold_min``..``hold_max`` s over ``duration``
    seconds, with regular full-heating and cooling phases (see the module's docstring)."""

    duration: float = 120.0  # s
    seed: int = 1
    hold_min: float = 2.0  # s
    hold_max: float = 6.0  # s
    current_max: float = 1.0  # A

    def validate(self) -> None:
        name = type(self).__name__
        check_range(name, "duration", self.duration, 0.0, 1e7, low_open=True)
        check_range(name, "hold_min", self.hold_min, 0.0, 1e5, low_open=True)
        check_range(name, "hold_max", self.hold_max, 0.0, 1e5, low_open=True)
        check_range(name, "current_max", self.current_max, 0.0, 100.0, low_open=True)
        if self.hold_max < self.hold_min:
            raise ParameterError(f"{name}.hold_max", self.hold_max,
                                 f"must be >= hold_min = {self.hold_min:g}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ParameterError(f"{name}.seed", self.seed, "must be a whole number >= 0")
        object.__setattr__(self, "seed", int(self.seed))

    @functools.cached_property
    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """(start times in ns, levels in A) of the held segments; the first starts at 0."""
        rng = np.random.default_rng(self.seed)
        starts, levels = [], []
        t = 0.0
        k = 0
        while t < self.duration:
            hold = rng.uniform(self.hold_min, self.hold_max)  # drawn always: one stream
            power = rng.uniform(*POWER_RANGE)
            if k % FULL_EVERY == 0:
                level, hold = self.current_max, self.hold_max
            elif k % FULL_EVERY == COOL_AT:
                level, hold = 0.0, COOL_FACTOR * self.hold_max
            else:
                level = self.current_max * math.sqrt(power)
            starts.append(int(round(t * 1e9)))
            levels.append(level)
            t += hold
            k += 1
        result = (np.array(starts, dtype=np.int64), np.array(levels))
        for array in result:
            array.flags.writeable = False
        return result

    def values(self, t_ns: np.ndarray | int) -> np.ndarray:
        """The current (A) at the given times (ns from the start of the run)."""
        starts, levels = self.segments
        index = np.searchsorted(starts, np.asarray(t_ns, dtype=np.int64), side="right") - 1
        return levels[np.clip(index, 0, len(levels) - 1)]

    def describe(self) -> dict:
        return {"kind": "excitation", "duration": self.duration, "seed": self.seed,
                "hold_min": self.hold_min, "hold_max": self.hold_max,
                "current_max": self.current_max}
