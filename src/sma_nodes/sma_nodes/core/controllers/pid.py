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

"""``pid``: the PID controller of eq. 4.1 (section 5.1, Appendix B.1), the thesis's controller.

Trapezoid integral, backward-difference derivative over the last sample interval (the first
sample has no derivative: e_{-1} = e_0), output clamped to the limits; while the reference is 0
the current is 0 and the integral is reset (Appendix B.1).

State: ``[integral, previous error, previous sample time (ns), has previous sample]``.
"""

from __future__ import annotations

from dataclasses import dataclass

from sma_nodes.core import kernel
from sma_nodes.core.controllers import ControllerParams, ControllerSpec, register
from sma_nodes.core.schema import param

NS = kernel.NS


def gain(default: float, unit: str, doc: str, start_high: float):
    """A non-negative gain: [0, 1000], searched on the log0 scale (shared by PID-like
    controllers)."""
    return param(default, low=0.0, high=1000.0, unit=unit, doc=doc,
                 search={"scale": "log0", "start_high": start_high, "floor": 1e-3})


@dataclass(frozen=True)
class Gains(ControllerParams):
    """PID gains (eq. 4.1); non-negative as in the thesis (defaults: Table 6.1, 0.25 Hz)."""

    controller = "pid"
    kp: float = gain(1.1477, "A/mm", "proportional gain", 20.0)
    ki: float = gain(0.4265, "A/(mm s)", "integral gain", 12.0)
    kd: float = gain(1.3460, "A s/mm", "derivative gain", 12.0)


@kernel.controller
def pid_step(gains, pid, reference, contraction, t_ns, limits):
    """One sample at time ``t_ns`` (ns, as a float): the current (A) to hold until the next."""
    error = reference - contraction
    derivative = 0.0
    if pid[3] != 0.0:
        dt = (t_ns - pid[2]) * NS
        pid[0] += 0.5 * (pid[1] + error) * dt
        derivative = (error - pid[1]) / dt
    pid[1] = error
    pid[2] = t_ns
    pid[3] = 1.0
    if reference == 0.0:
        pid[0] = 0.0
        return 0.0
    current = gains[1] * pid[0] + gains[0] * error + gains[2] * derivative
    return min(max(current, limits[0]), limits[1])


SPEC = register(ControllerSpec(
    "pid", Gains, pid_step, 4, "PID on the tracking error (eq. 4.1, the thesis's controller)",
    module=__name__))
