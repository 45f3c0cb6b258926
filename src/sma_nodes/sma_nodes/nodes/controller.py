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

"""``controller``: any registered controller plug-in (``controller`` parameter, e.g. ``pid``,
``sliding-mode``, ``inverse-pid``; ``sma-rig controllers`` lists them). Subscribes ``reference``
and ``contraction``; publishes ``current``. The plug-in's parameters (declared from its
schema, e.g. ``kp``, ``ki``, ``kd`` for ``pid``) and the current limits can change while it runs
(they take effect at the next sample); a controller that uses the model (``inverse-pid``) also
declares ``wire_file``, ``wire.*`` and ``surface.*``.

Lockstep: the k-th ``/clock``, ``reference`` and ``contraction`` messages make sample k (all
three topics are reliable and in order), so every sample gets exactly one answer.
Realtime: each ``contraction`` sample is answered on arrival, with the latest reference.
"""

from __future__ import annotations

import math
import time
from collections import deque

from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.core import Controller
from sma_nodes.core import controllers as registry
from sma_nodes.nodes import config
from sma_nodes.nodes.base import DATA_QOS, RigNode, clock_ns_of, float64_of, run


class ControllerNode(RigNode):
    def __init__(self, **kwargs) -> None:
        """``kwargs`` go to ``rclpy.node.Node`` (namespace, context, parameter_overrides, ...:
        a composed rig builds the node in its own process)."""
        super().__init__("controller", **kwargs)
        config.declare_mode(self)
        self.spec = config.declare_controller(self)
        config.declare_limits(self)
        self.declare("dt", 1e-3, "the run's step, s (realtime: each sample is answered on "
                     "arrival)", 1e-5, 10.0)
        self.declare_process_priority()
        self.validate(self.current_values())
        self.mode = self.param("mode")
        self.controller: Controller | None = None  # built by configure
        self.add_post_set_parameters_callback(self.apply_parameters)
        self.current_pub = self.create_publisher(Float64, topics.CURRENT, DATA_QOS)
        self.references: deque[float] = deque()
        self.contractions: deque[float] = deque()
        self.clock: deque[int] = deque()
        self.create_subscription(Float64, topics.REFERENCE, self.on_reference, DATA_QOS,
                                 raw=True)
        self.create_subscription(Float64, topics.CONTRACTION, self.on_contraction, DATA_QOS,
                                 raw=True)
        if self.mode == "lockstep":
            self.create_subscription(Clock, topics.CLOCK, self.on_clock, DATA_QOS, raw=True)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.samples = 0  # samples answered since the last reset
        self.replaced = 0  # lockstep: samples with a non-finite input, answered with 0 A
        self.dropped = 0  # realtime: non-finite inputs ignored
        self.get_logger().info(f"controller up ({self.mode}): {self.param('controller')}")

    # -- life cycle

    def on_configure_node(self) -> None:
        """Load (or compile) the step now, before the node is active: neither a realtime
        deadline nor the plant's lockstep timeout (10 s by default) must wait for it at the
        first sample (a cold compile of the PID step took 56 s here under load; cached,
        0.05 s)."""
        values = self.current_values()
        model = ((config.wire_from(values), config.surface_from(values))
                 if self.spec.uses_model else (None, None))
        self.controller = Controller(config.controller_from(values),
                                     config.limits_from(values), *model)
        Controller(config.controller_from(values), config.limits_from(values),
                   *model).step(1.0, 0.5, 0)

    def on_activate_node(self) -> None:
        if self.mode == "realtime":
            self.apply_process_priority(True)

    def on_deactivate_node(self) -> None:
        self.clear()
        if self.mode == "realtime":
            self.apply_process_priority(False)

    def on_cleanup_node(self) -> None:
        self.clear()
        self.controller = None

    def clear(self) -> None:
        """A fresh state: the controller's and the samples half received."""
        if self.controller is not None:
            self.controller.reset()
        self.references.clear()
        self.contractions.clear()
        self.clock.clear()
        self.samples = self.replaced = self.dropped = 0

    def validate(self, values: dict) -> None:
        config.controller_from(values)
        config.limits_from(values)
        if registry.get(values["controller"]).uses_model:
            config.wire_from(values)
            config.surface_from(values)

    def apply_parameters(self, _parameters: list[Parameter]) -> None:
        if self.controller is None:  # unconfigured: configure takes the values
            return
        values = self.current_values()
        self.controller.params = config.controller_from(values)
        self.controller.limits = config.limits_from(values)

    def on_reset(self, _request, response):
        if self.controller is None:
            response.success, response.message = False, "reset refused: configure it first"
            return response
        self.clear()
        self.set_state("idle", "reset")
        response.success = True
        response.message = f"controller reset: {self.controller.params}"
        return response

    def publish_status(self, **extra) -> None:
        """Lockstep: also how many samples were answered and what waits for the rest of its
        sample (one of the three topics short tells which message a stalled run lacks)."""
        if self.mode == "lockstep":
            extra = {"answered": self.samples, "holding": {
                "clock": len(self.clock), "reference": len(self.references),
                "contraction": len(self.contractions)}, **extra}
        super().publish_status(**extra)

    def headline(self) -> str:
        """It has no running state (it answers whatever comes): its count says it."""
        state = "ready" if self.state == "idle" else self.state
        if not self.active:
            state = f"{self.lifecycle}, {state}"
        return f"{state}: {self.samples} samples answered since the last reset"

    def problems(self) -> list[str]:
        problems = super().problems()
        if self.replaced:
            problems.append(f"{self.replaced} samples with a non-finite input answered with 0 A")
        if self.dropped:
            problems.append(f"{self.dropped} non-finite inputs ignored")
        return problems

    def figures(self) -> dict:
        """Mode, plug-in, samples answered, inputs replaced (lockstep) or dropped (realtime)
        for not being finite."""
        return {**super().figures(), "mode": self.mode,
                "controller": self.param("controller"), "answered": self.samples,
                "replaced inputs": self.replaced, "dropped inputs": self.dropped}

    def on_reference(self, raw: bytes) -> None:
        if not self.active:  # inactive: inputs are ignored
            return
        self.receive(self.references, "reference", float64_of(raw))

    def on_contraction(self, raw: bytes) -> None:
        if not self.active:
            return
        self.receive(self.contractions, "contraction", float64_of(raw))
        if self.mode == "realtime":
            self.realtime_step()

    def on_clock(self, raw: bytes) -> None:
        if not self.active:
            return
        self.clock.append(clock_ns_of(raw))
        self.answer()

    def receive(self, queue: deque, name: str, value: float) -> None:
        if not math.isfinite(value):
            self.warn_once(name, f"{name} {value!r} is not finite: answered with 0 A"
                           if self.mode == "lockstep" else f"{name} {value!r} ignored")
            if self.mode != "lockstep":
                self.dropped += 1
                return
        queue.append(value)
        self.answer()

    def answer(self) -> None:
        """Lockstep: one current per complete (clock, reference, contraction) sample; a sample
        with a non-finite value gets 0 A (safe: no heating) and leaves the controller's state
        alone."""
        if self.mode != "lockstep":
            return
        while self.clock and self.references and self.contractions:
            t_ns = self.clock.popleft()
            reference, contraction = self.references.popleft(), self.contractions.popleft()
            current = 0.0
            if math.isfinite(reference) and math.isfinite(contraction):
                current = self.controller.step(reference, contraction, t_ns)
            else:
                self.replaced += 1
            self.samples += 1
            self.publish_data(self.current_pub, topics.float64_payload(current))

    def realtime_step(self) -> None:
        """Realtime: each contraction sample the plant sends is answered at once, with the
        latest reference (the plant paces the loop, as a sensor's sample clock does; a timer
        of the controller's own would drift against it, answering some samples twice and
        others not at all)."""
        if not (self.references and self.contractions):
            return
        reference, contraction = self.references[-1], self.contractions[-1]
        self.references.clear()
        self.contractions.clear()
        self.references.append(reference)
        self.contractions.append(contraction)
        # a steady clock: the sample intervals must not jump with the system time
        current = self.controller.step(reference, contraction, time.monotonic_ns())
        self.samples += 1
        self.publish_data(self.current_pub, topics.float64_payload(current))


def main(args=None) -> int:
    return run(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
