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

"""``reference``: publishes ``reference`` (mm), the square wave of eq. 6.1 or a step.

Lockstep: the node builds the run's step grid (the same ``Scheme.grid`` as the plant, from the
same ``scheme``/``dt`` parameters) and, on ``/clock`` tick k, publishes r for sample k+1 (and, on
tick 0, r for sample 0 first). The reference is thus one sample ahead and off the critical path
plant -> controller -> plant. A tick that is not on the grid fails the run with a message.
Realtime: a wall-clock timer at ``dt`` publishing r(time since ``~/start``).
"""

from __future__ import annotations

import time

from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.nodes import config
from sma_nodes.nodes.base import DATA_QOS, RigNode, clock_ns_of, run


class ReferenceNode(RigNode):
    def __init__(self, **kwargs) -> None:
        """``kwargs`` go to ``rclpy.node.Node`` (namespace, context, parameter_overrides, ...:
        a composed rig builds the node in its own process)."""
        super().__init__("reference", **kwargs)
        config.declare_mode(self)
        config.declare_reference(self)
        config.declare_scheme(self)
        self.validate(self.current_values())
        self.mode = self.param("mode")
        self.add_post_set_parameters_callback(lambda _p: self.rebuild())
        self.rebuild()
        self.pub = self.create_publisher(Float64, topics.REFERENCE, DATA_QOS)
        self.started: int | None = None
        self.published = 0  # realtime: references published since the start
        if self.mode == "lockstep":
            self.create_subscription(Clock, topics.CLOCK, self.on_clock, DATA_QOS,
                                     raw=True)
        else:
            self.create_timer(self.param("dt"), self.realtime_step)
            self.create_service(Trigger, "~/start", self.on_start)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.get_logger().info(f"reference ready ({self.mode}): {self.reference}")

    def validate(self, values: dict) -> None:
        config.scheme_from(values).check_steps(config.reference_from(values))

    def rebuild(self) -> None:
        """The reference and, for lockstep, its values on the run's grid."""
        values = self.current_values()
        self.reference = config.reference_from(values)
        self.t_ns, _ = config.scheme_from(values).grid(self.reference)
        self.r = self.reference.values(self.t_ns)
        self.k = 0

    # -- life cycle

    def on_configure_node(self) -> None:
        self.rebuild()

    def on_deactivate_node(self) -> None:
        self.started = None  # realtime: stops publishing
        self.k = 0

    def on_cleanup_node(self) -> None:
        self.on_deactivate_node()

    def on_reset(self, _request, response):
        self.started = None
        self.k = 0
        self.set_state("idle", "reset")
        response.success, response.message = True, f"reference: {self.reference}"
        return response

    def on_start(self, _request, response):
        if self.refuse_unless_active(response, "start"):
            return response
        self.started = time.monotonic_ns()
        self.published = 0
        self.set_state("running", "started")
        response.success, response.message = True, "reference started"
        return response

    def on_clock(self, raw: bytes) -> None:
        if not self.active:  # inactive: /clock is not followed
            return
        t_ns = clock_ns_of(raw)
        k = self.k
        if k >= len(self.t_ns) or t_ns != self.t_ns[k]:
            expected = f"{self.t_ns[k]} ns" if k < len(self.t_ns) else "the end of the run"
            self.set_state("failed", f"/clock tick {t_ns} ns is not sample {k} of the grid "
                           f"({expected}): do scheme/dt/reference match the plant's?")
            self.get_logger().error(self.detail)
            return
        if k == 0:
            self.publish_data(self.pub, topics.float64_payload(float(self.r[0])))
        if k + 1 < len(self.r):
            self.publish_data(self.pub, topics.float64_payload(float(self.r[k + 1])))
        self.k = k + 1

    def realtime_step(self) -> None:
        if self.started is not None and self.active:
            t_ns = time.monotonic_ns() - self.started
            self.publish_data(self.pub, topics.float64_payload(float(self.reference.values(t_ns))))
            self.published += 1

    def headline(self) -> str:
        """Lockstep: no running state (it follows /clock): the ticks answered say it."""
        if self.mode == "lockstep" and self.state == "idle":
            return f"ready: {self.k} of {len(self.t_ns)} /clock ticks answered"
        if self.mode == "realtime" and self.state == "running":
            return f"running: {self.published} references published"
        return super().headline()

    def figures(self) -> dict:
        """Mode; lockstep: the /clock ticks answered and the run's samples; realtime: the
        references published since the start."""
        figures = {**super().figures(), "mode": self.mode}
        if self.mode == "lockstep":
            figures.update({"ticks answered": self.k, "samples": len(self.t_ns)})
        else:
            figures["published"] = self.published
        return figures


def main(args=None) -> int:
    return run(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
