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

"""``sliding-mode``: variable-structure control, the thesis's future work (section 7.2).

The sliding surface on the tracking error e = r - y is s = lambda e + de/dt (de/dt a backward
difference over the last sample interval, 0 at the first sample, as the PID's derivative). The
control is an equivalent part that holds the reference, u_eq = k_eq r, plus a switching part
k sat(s / phi): inside the boundary layer |s| < phi it is linear in s (no chattering), outside
it is +-k. The sum is saturated to the current limits. While the reference is 0 the current is
0, as for the PID (the wire is left to cool).

State: ``[previous error, previous sample time (ns), has previous sample]``.
"""

from __future__ import annotations

from dataclasses import dataclass

from sma_nodes.core import kernel
from sma_nodes.core.controllers import ControllerParams, ControllerSpec, register
from sma_nodes.core.schema import param

NS = kernel.NS


@dataclass(frozen=True)
class SlidingModeParams(ControllerParams):
    """Sliding surface slope, boundary layer and the two gains."""

    controller = "sliding-mode"
    lam: float = param(1.0, low=0.0, high=100.0, unit="1/s",
                       doc="sliding surface slope lambda (s = lambda e + de/dt)",
                       search={"scale": "log0", "start_high": 10.0, "floor": 1e-3})
    phi: float = param(5.0, low=1e-3, high=1000.0, unit="mm/s",
                       doc="boundary layer width phi (switching is s/phi saturated)",
                       search={"scale": "log", "start_high": 20.0, "floor": 1e-3})
    k: float = param(1.0, low=0.0, high=10.0, unit="A", doc="switching gain",
                     search={"scale": "log0", "start_high": 2.0, "floor": 1e-4})
    k_eq: float = param(0.07, low=0.0, high=1.0, unit="A/mm",
                        doc="equivalent control gain (u_eq = k_eq r)",
                        search={"scale": "log0", "start_high": 0.2, "floor": 1e-4})


@kernel.controller
def sliding_mode_step(params, state, reference, contraction, t_ns, limits):
    """One sample: u = k_eq r + k sat((lambda e + de/dt) / phi), clamped."""
    error = reference - contraction
    rate = 0.0
    if state[2] != 0.0:
        rate = (error - state[0]) / ((t_ns - state[1]) * NS)
    state[0] = error
    state[1] = t_ns
    state[2] = 1.0
    if reference == 0.0:
        return 0.0
    switching = (params[0] * error + rate) / params[1]
    switching = min(max(switching, -1.0), 1.0)
    current = params[3] * reference + params[2] * switching
    return min(max(current, limits[0]), limits[1])


SPEC = register(ControllerSpec(
    "sliding-mode", SlidingModeParams, sliding_mode_step, 3,
    "variable-structure control: sliding surface lambda e + de/dt, boundary layer phi, "
    "equivalent + switching gain", module=__name__))
