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

"""``exciter``: an open-loop excitation source in the controller's place (``sma-rig excite``).
Subscribes ``reference``, ``contraction`` and ``/clock``; publishes ``current``: the seeded
random levels of ``core.excitation.Excitation`` at the sample's time, whatever the wire does.

It keeps the foreign-controller contract (the k-th ``current`` answers sample k: the k-th
``/clock``, ``reference`` and ``contraction``), so the plant steps in lockstep exactly as with
the PID controller, and a run equals the in-process open loop on the same currents. Realtime:
a wall-clock timer at ``dt`` publishes the level at the time since the first contraction
sample after ``~/reset``.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import fields

from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.core.excitation import Excitation
from sma_nodes.nodes import config
from sma_nodes.nodes.base import DATA_QOS, RigNode, clock_ns_of, float64_of, run

PARAMETERS = {  # Excitation field -> (description, low, high)
    "duration": ("length of the excitation, s", 1e-3, 1e7),
    "seed": ("seed of the random levels and hold times", 0, 2**31 - 1),
    "hold_min": ("shortest hold of a level, s", 1e-3, 1e5),
    "hold_max": ("longest hold of a level, s", 1e-3, 1e5),
    "current_max": ("full current, A (every sixth level)", 1e-3, 100.0),
}


def excitation_from(values: dict) -> Excitation:
    return Excitation(**{f.name: values[f.name] for f in fields(Excitation)})


def exciter_parameters(excitation: Excitation, mode: str = "lockstep") -> dict:
    """The exciter node's parameters for a run of ``excitation``."""
    return {**{f.name: getattr(excitation, f.name) for f in fields(Excitation)},
            "mode": mode, "use_sim_time": mode == "lockstep"}


class ExciterNode(RigNode):
    def __init__(self) -> None:
        super().__init__("exciter")
        config.declare_mode(self)
        defaults = Excitation()
        for name, (description, low, high) in PARAMETERS.items():
            self.declare(name, getattr(defaults, name), description, low, high)
        self.declare("dt", 1e-2, "realtime mode: period, s", 1e-5, 10.0)
        self.validate(self.current_values())
        self.mode = self.param("mode")
        self.excitation = excitation_from(self.current_values())
        self.add_post_set_parameters_callback(
            lambda _p: setattr(self, "excitation", excitation_from(self.current_values())))
        self.current_pub = self.create_publisher(Float64, topics.CURRENT, DATA_QOS)
        self.clock: deque[int] = deque()
        self.references: deque[float] = deque()
        self.contractions: deque[float] = deque()
        self.create_subscription(Float64, topics.REFERENCE, self.on_reference, DATA_QOS,
                                 raw=True)
        self.create_subscription(Float64, topics.CONTRACTION, self.on_contraction, DATA_QOS,
                                 raw=True)
        self.started: int | None = None
        if self.mode == "lockstep":
            self.create_subscription(Clock, topics.CLOCK, self.on_clock, DATA_QOS, raw=True)
        else:
            self.create_timer(self.param("dt"), self.realtime_step)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.get_logger().info(f"exciter ready ({self.mode}): {self.excitation}")

    def validate(self, values: dict) -> None:
        excitation_from(values)

    def on_deactivate_node(self) -> None:
        self.clear()

    def on_cleanup_node(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.clock.clear()
        self.references.clear()
        self.contractions.clear()
        self.started = None

    def on_reset(self, _request, response):
        self.clear()
        self.set_state("idle", "reset")
        response.success, response.message = True, f"exciter reset: {self.excitation}"
        return response

    def on_clock(self, raw: bytes) -> None:
        if not self.active:  # inactive: inputs are ignored
            return
        self.clock.append(clock_ns_of(raw))
        self.answer()

    def on_reference(self, raw: bytes) -> None:
        if not self.active:  # inactive: inputs are ignored
            return
        self.references.append(float64_of(raw))
        self.answer()

    def on_contraction(self, raw: bytes) -> None:
        if not self.active:  # inactive: inputs are ignored
            return
        if self.mode != "lockstep":
            if self.started is None:
                self.started = time.monotonic_ns()
            return
        self.contractions.append(float64_of(raw))
        self.answer()

    def answer(self) -> None:
        """Lockstep: one current per complete (clock, reference, contraction) sample."""
        if self.mode != "lockstep":
            self.references.clear()
            return
        while self.clock and self.references and self.contractions:
            t_ns = self.clock.popleft()
            self.references.popleft()
            self.contractions.popleft()
            self.publish_data(self.current_pub, topics.float64_payload(
                float(self.excitation.values(t_ns))))

    def realtime_step(self) -> None:
        if self.started is not None and self.active:
            t_ns = time.monotonic_ns() - self.started
            self.publish_data(self.current_pub, topics.float64_payload(
                float(self.excitation.values(t_ns))))


def main(args=None) -> int:
    return run(ExciterNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
