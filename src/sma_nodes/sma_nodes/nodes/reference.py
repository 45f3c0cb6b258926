"""``reference``: publishes ``reference`` (mm), the square wave of eq. 6.1 or a step.

Lockstep: one value per ``/clock`` tick, r(t) at the tick's sim time. Realtime: a wall-clock
timer at ``dt`` publishing r(time since the run started, by ``~/start``).
"""

from __future__ import annotations

import time

from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.nodes import config
from sma_nodes.nodes.base import DATA_QOS, RigNode, run


class ReferenceNode(RigNode):
    def __init__(self) -> None:
        super().__init__("reference")
        config.declare_mode(self)
        config.declare_reference(self)
        self.declare("dt", 1e-3, "realtime mode: publishing period, s", 1e-5, 10.0)
        self.validate(self.current_values())
        self.mode = self.param("mode")
        self.add_post_set_parameters_callback(lambda _p: self.rebuild())
        self.rebuild()
        self.pub = self.create_publisher(Float64, topics.REFERENCE, DATA_QOS)
        self.started: int | None = None
        if self.mode == "lockstep":
            self.create_subscription(Clock, topics.CLOCK, self.on_clock, DATA_QOS)
        else:
            self.create_timer(self.param("dt"), self.realtime_step)
            self.create_service(Trigger, "~/start", self.on_start)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.get_logger().info(f"reference ready ({self.mode}): {self.reference}")

    def validate(self, values: dict) -> None:
        config.reference_from(values)

    def rebuild(self) -> None:
        self.reference = config.reference_from(self.current_values())

    def on_reset(self, _request, response):
        self.started = None
        self.set_state("idle", "reset")
        response.success, response.message = True, f"reference: {self.reference}"
        return response

    def on_start(self, _request, response):
        self.started = time.monotonic_ns()
        self.set_state("running", "started")
        response.success, response.message = True, "reference started"
        return response

    def on_clock(self, message: Clock) -> None:
        t_ns = message.clock.sec * 1_000_000_000 + message.clock.nanosec
        self.pub.publish(Float64(data=float(self.reference.values(t_ns))))

    def realtime_step(self) -> None:
        if self.started is not None:
            t_ns = time.monotonic_ns() - self.started
            self.pub.publish(Float64(data=float(self.reference.values(t_ns))))


def main(args=None) -> int:
    return run(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
