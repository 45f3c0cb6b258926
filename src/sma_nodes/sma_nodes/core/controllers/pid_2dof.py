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

"""``pid-2dof``: the PID with what a real bench calls for - a filtered derivative, setpoint
weights (two degrees of freedom, as Simulink's "PID Controller (2DOF)" and control_toolbox's
PID have) and back-calculation anti-windup. Its defaults are the thesis's PID (``pid``) to the
bit: tf = 0, b = c = 1 (``b_weight``, ``c_weight``), tt = 0 (tested).

    u = ki * integral(e) + kp * (b r - y) + kd * D + A,   clamped to the current limits

* e = r - y; the integral is the trapezoid of ``pid`` (reset while the reference is 0);
* D: the backward difference of (c r - y) over the last sample interval, through the first-order
  filter 1 / (tf s + 1) discretised by backward Euler: D_k = (tf D_{k-1} + dt raw_k) / (tf + dt);
  tf = 0 is the raw difference (``pid``'s). c = 0 is the derivative on the measurement alone
  (no derivative kick when the reference steps), c = 1 on the error;
* A: back-calculation (Astrom & Hagglund): A_k = A_{k-1} + min(dt / tt, 1) (u_sat - u)_{k-1},
  which unwinds the integral while the output is clamped; tt = 0 is none (the output clamped,
  the integral free: ``pid``'s). Reset with the integral. The gain is capped at 1 (for tt < dt
  the correction closes the whole excess in one sample): forward Euler's dt / tt above 2 would
  make A grow without bound (tt <= 1e-4 s gave NaN currents and ended searches).

Conditional integration is not offered: in this search space it would be a discrete switch,
and back-calculation with a small tt approaches it.

State: ``[integral, previous error, previous (c r - y), previous time (ns), has previous,
D, A, previous (u_sat - u)]``.
"""

from __future__ import annotations

from dataclasses import dataclass

from sma_nodes.core import kernel
from sma_nodes.core.controllers import ControllerParams, ControllerSpec, register
from sma_nodes.core.controllers.pid import gain
from sma_nodes.core.schema import param

NS = kernel.NS


@dataclass(frozen=True)
class Pid2DofParams(ControllerParams):
    """PID gains (defaults: Table 6.1, 0.25 Hz), derivative filter, setpoint weights and
    the back-calculation time constant (defaults: the thesis's PID)."""

    controller = "pid-2dof"
    kp: float = gain(1.1477, "A/mm", "proportional gain", 20.0)
    ki: float = gain(0.4265, "A/(mm s)", "integral gain", 12.0)
    kd: float = gain(1.3460, "A s/mm", "derivative gain", 12.0)
    tf: float = param(0.0, low=0.0, high=10.0, unit="s",
                      doc="derivative filter time constant (0: unfiltered)",
                      search={"scale": "log0", "start_high": 0.1, "floor": 1e-4})
    b_weight: float = param(1.0, low=0.0, high=1.0,
                            doc="setpoint weight b of the proportional term",
                            search={"scale": "linear", "start_high": 1.0})
    c_weight: float = param(1.0, low=0.0, high=1.0,
                            doc="setpoint weight c of the derivative term (0: on the "
                            "measurement)", search={"scale": "linear", "start_high": 1.0})
    tt: float = param(0.0, low=0.0, high=100.0, unit="s",
                      doc="back-calculation anti-windup time constant (0: none)",
                      search={"scale": "log0", "start_high": 5.0, "floor": 1e-3})


@kernel.controller
def pid_2dof_step(params, state, reference, contraction, t_ns, limits):
    """One sample at time ``t_ns`` (ns, as a float): the current (A) to hold until the next."""
    error = reference - contraction
    weighted = params[5] * reference - contraction
    derivative = 0.0
    if state[4] != 0.0:
        dt = (t_ns - state[3]) * NS
        state[0] += 0.5 * (state[1] + error) * dt
        derivative = (weighted - state[2]) / dt
        if params[3] != 0.0:
            derivative = (params[3] * state[5] + dt * derivative) / (params[3] + dt)
        if params[6] != 0.0:
            # forward Euler (dt/tt as written before: the same bits), its gain capped at 1
            state[6] += state[7] if dt >= params[6] else dt * state[7] / params[6]
    state[1] = error
    state[2] = weighted
    state[3] = t_ns
    state[4] = 1.0
    state[5] = derivative
    if reference == 0.0:
        state[0] = 0.0
        state[6] = 0.0
        state[7] = 0.0
        return 0.0
    current = params[1] * state[0] + params[0] * (params[4] * reference - contraction) \
        + params[2] * derivative
    if params[6] != 0.0:
        current += state[6]
    clamped = min(max(current, limits[0]), limits[1])
    state[7] = clamped - current
    return clamped


SPEC = register(ControllerSpec(
    "pid-2dof", Pid2DofParams, pid_2dof_step, 8,
    "PID with a filtered derivative (tf), setpoint weights (b, c) and back-calculation "
    "anti-windup (tt); its defaults are the thesis's PID", module=__name__))
