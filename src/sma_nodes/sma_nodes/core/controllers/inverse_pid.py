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

"""``inverse-pid``: inverse-model feedforward plus PID feedback (thesis Fig. 3.5, SPEC.md
"Beyond PID").

The feedforward u_d is the current that holds the reference y_d in steady state, from the
model's two-stage inverse:

1. the Preisach inverse: the input theta_d (°C above ambient) that brings the output to y_d
   from the present memory state. Along a branch the output is non-decreasing in the input, so
   bisection finds it, on the rising branch [u_last, u_max] when y_d is above the present output
   and on the falling branch [u_min, u_last] below it;
2. the heat balance in steady state, R i^2 = h A theta, so u_d = sqrt(h A theta_d / R), with R
   by phase fraction at y_d (eq. 5.5-5.6).

A PID on the remaining error e = r - y adds u_c (the same PID as ``pid``); u_d + u_c is clamped
to the limits, and while the reference is 0 the current is 0 (the wire cools, as for the PID).

The "present memory state" is that of the controller's own copy of the model: it integrates the
heat equation (forward difference, the kernel's ``plant_step``) with the current it gave over
each sample interval, feeding its own Preisach staircase. The model's constants reach the step
through its parameter array (``pack`` appends the wire and surface) - the controller never
imports the plant, and the node gets them as ROS parameters like the plant does.

State: PID ``[integral, previous error, previous time (ns), has previous]``, the model's
``[T, y]``, the staircase's corner count, the current held, the last inverse (reference, theta,
output, valid), then the staircase (``CAPACITY`` corners) and a scratch staircase for the
bisection. A staircase that would outgrow
``CAPACITY`` is restarted from negative saturation at the present temperature (the memory
of the oldest nested loops is lost; square waves keep a handful of corners).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sma_nodes.core import kernel
from sma_nodes.core.controllers import ControllerParams, ControllerSpec, register
from sma_nodes.core.controllers.pid import gain

NS = kernel.NS
CAPACITY = 64
BISECTIONS = 32  # u range / 2^32: ~4e-8 °C
STAIRS = CAPACITY * kernel.STAIR_COLUMNS
# parameter array: kp, ki, kd, wire (12), surface (10)
WIRE0 = 3
FOD0 = WIRE0 + 12
PACKED = FOD0 + 10
# state
T_MODEL, Y_MODEL, CORNERS, HELD = 4, 5, 6, 7
FF_REFERENCE, FF_THETA, FF_OUTPUT, FF_VALID = 8, 9, 10, 11  # the last inverse found
STAIRS0 = 12
REUSE_TOLERANCE = 1e-9  # mm
SCRATCH0 = STAIRS0 + STAIRS
STATE_SIZE = SCRATCH0 + STAIRS


@dataclass(frozen=True)
class InversePidParams(ControllerParams):
    """Gains of the PID that corrects what the feedforward leaves."""

    controller = "inverse-pid"
    kp: float = gain(0.5, "A/mm", "proportional gain of the feedback", 20.0)
    ki: float = gain(0.1, "A/(mm s)", "integral gain of the feedback", 12.0)
    kd: float = gain(0.1, "A s/mm", "derivative gain of the feedback", 12.0)


def pack(params: InversePidParams, wire, surface) -> np.ndarray:
    return np.concatenate([params.vector(), wire.packed(), surface.packed()])


def init(packed: np.ndarray, state: np.ndarray) -> None:
    """Zero PID; the model at ambient, full martensite."""
    state[:] = 0.0
    state[T_MODEL] = packed[WIRE0 + kernel.W_TAMB]
    meta = np.zeros(1, dtype=np.int64)
    stairs = state[STAIRS0:STAIRS0 + STAIRS].reshape((CAPACITY, kernel.STAIR_COLUMNS))
    state[Y_MODEL] = kernel.preisach_reset(packed[FOD0:PACKED], stairs, meta)
    state[CORNERS] = meta[0]


@kernel.controller
def inverse_pid_step(params, state, reference, contraction, t_ns, limits):
    """One sample: advance the model, invert it for the reference, add the PID, clamp."""
    w = params[WIRE0:FOD0]
    p = params[FOD0:PACKED]
    stairs = state[STAIRS0:SCRATCH0].reshape((CAPACITY, kernel.STAIR_COLUMNS))
    scratch = state[SCRATCH0:STATE_SIZE].reshape((CAPACITY, kernel.STAIR_COLUMNS))
    meta = np.empty(1, dtype=np.int64)
    meta[0] = int(state[CORNERS])
    error = reference - contraction
    derivative = 0.0
    if state[3] != 0.0:
        dt = (t_ns - state[2]) * NS
        if meta[0] + 4 > CAPACITY:  # restart the memory at the present input
            kernel.preisach_reset(p, stairs, meta)
            kernel.preisach_update(state[T_MODEL] - w[kernel.W_TAMB], p, stairs, meta)
        kernel.plant_step(state[HELD], dt, False, w, p, state[T_MODEL:Y_MODEL + 1], stairs,
                          meta)
        state[0] += 0.5 * (state[1] + error) * dt
        derivative = (error - state[1]) / dt
    state[CORNERS] = meta[0]
    state[1] = error
    state[2] = t_ns
    state[3] = 1.0
    if reference == 0.0:
        state[0] = 0.0
        state[HELD] = 0.0
        state[FF_VALID] = 0.0
        return 0.0
    # 1. Preisach inverse by bisection on the branch from the present memory state. While the
    # model moves along one branch (wiping-out property) the input found last still gives the
    # same output: one evaluation confirms it and the bisection is skipped.
    n = meta[0]
    trial = np.empty(1, dtype=np.int64)
    theta = state[FF_THETA]
    reuse = state[FF_VALID] != 0.0 and state[FF_REFERENCE] == reference
    if reuse:
        scratch[:n] = stairs[:n]
        trial[0] = n
        reuse = abs(kernel.preisach_update(theta, p, scratch, trial)
                    - state[FF_OUTPUT]) <= REUSE_TOLERANCE
    if not reuse:
        last = stairs[n - 1, kernel.ALPHA]
        if reference >= state[Y_MODEL]:
            low = last
            high = p[kernel.FOD_UMAX]
        else:
            low = p[kernel.FOD_UMIN]
            high = last
        for _ in range(BISECTIONS):
            middle = 0.5 * (low + high)
            scratch[:n] = stairs[:n]
            trial[0] = n
            if kernel.preisach_update(middle, p, scratch, trial) < reference:
                low = middle
            else:
                high = middle
        theta = 0.5 * (low + high)
        scratch[:n] = stairs[:n]
        trial[0] = n
        state[FF_OUTPUT] = kernel.preisach_update(theta, p, scratch, trial)
        state[FF_THETA] = theta
        state[FF_REFERENCE] = reference
        state[FF_VALID] = 1.0
    theta = max(theta, 0.0)
    # 2. steady-state heat balance R i^2 = h A theta, R by phase fraction at the reference
    fraction = min(max(reference / w[kernel.W_YMAX], 0.0), 1.0)
    resistance = fraction * w[kernel.W_RA] + (1.0 - fraction) * w[kernel.W_RM]
    feedforward = math.sqrt(w[kernel.W_HA] * theta / resistance)
    current = (feedforward + params[1] * state[0] + params[0] * error
               + params[2] * derivative)
    current = min(max(current, limits[0]), limits[1])
    state[HELD] = current
    return current


SPEC = register(ControllerSpec(
    "inverse-pid", InversePidParams, inverse_pid_step, STATE_SIZE,
    "inverse-model feedforward (Preisach inverse + steady heat balance, Fig. 3.5) plus PID",
    pack=pack, init=init, module=__name__, uses_model=True))
