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

"""``live``: the live view (``bags.live.LiveView``: the rig's signals over the Foxglove
WebSocket protocol, decimated) as a node of its own, for a rig started elsewhere: ``ros2 run
sma_nodes live --ros-args -r __ns:=/rig1`` beside the rig's nodes, then Foxglove: Open
connection -> Foxglove WebSocket -> ws://localhost:8765, with the shipped layout. (``sma-rig
rig --live`` serves the same view from its recorder, which already reads every sample.)

It subscribes ``reference``, ``contraction``, ``current``, ``temperature`` under its namespace
and ``/diagnostics``. Lockstep (``stamp:=step``): the k-th message of a topic belongs to the
k-th ``/clock`` tick and is forwarded at that sim time, as the recorder logs it, so what it
serves is a subset of the bag's samples at the bag's times; realtime (``stamp:=receipt``): at
its time of receipt. Its subscriptions are one more reliable, keep-all reader on each rig topic
(the rig's data QoS), which a rig counts as any reader before its first sample
(``RigNode.matched_readers``); each costs the rig's publishers a delivery and this process a
callback per sample.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.bags.live import DEFAULT_PORT, DEFAULT_RATE_HZ, HOST, LiveView
from sma_nodes.nodes.base import DATA_QOS, RigNode, clock_ns_of, run

PENDING_MAX = 10_000  # samples held for a /clock tick that does not come


class LiveNode(RigNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("live", **kwargs)
        host = self.declare("live_host", HOST, "address the WebSocket server listens on "
                            "(0.0.0.0: every interface)")
        port = self.declare("live_port", DEFAULT_PORT, "TCP port of the Foxglove WebSocket "
                            "server (0: any free port; the bound one is in ~/status as 'port')",
                            0, 65535, read_only=True)
        self.rate = self.declare("max_rate", DEFAULT_RATE_HZ, "samples forwarded per topic and "
                                 "second of the run's time, at most (the first of every "
                                 "1/max_rate s), Hz", 0.01, 100000.0)
        self.stamp = self.declare("stamp", "step", "step: each sample at the sim time of its "
                                  "step (lockstep); receipt: at its time of arrival (realtime)",
                                  choices=("step", "receipt"))
        self.view = LiveView(port, self.rate, host)
        self.reset()
        for key in topics.SIGNALS:
            self.create_subscription(Float64, key, lambda raw, key=key: self.on_signal(key, raw),
                                     DATA_QOS, raw=True)
        if self.stamp == "step":
            self.create_subscription(Clock, topics.CLOCK, self.on_clock, DATA_QOS, raw=True)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.on_diagnostics,
                                 10, raw=True)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.get_logger().info(f"live view on {self.view.url} (Foxglove WebSocket), at most "
                               f"{self.rate:g} samples per topic and second of the run")
        self.set_state("idle", self.view.url)

    def reset(self) -> None:
        """Forget the run before: a new one starts at step 0 (and sim time 0)."""
        self.ticks = 0  # /clock ticks so far
        self.counts = dict.fromkeys(topics.SIGNALS, 0)  # messages so far, per topic
        self.pending: dict[str, dict[int, bytes]] = {key: {} for key in topics.SIGNALS}
        self.times: dict[int, int] = {}  # step -> its sim time, until every topic passed it

    def on_reset(self, _request, response):
        self.reset()
        self.view.reset()
        self.set_state("idle", self.view.url)
        response.success, response.message = True, "live view reset"
        return response

    def on_clock(self, raw: bytes) -> None:
        t_ns = clock_ns_of(raw)
        k = self.ticks
        self.ticks = k + 1
        self.times[k] = t_ns
        for key, waiting in self.pending.items():
            payload = waiting.pop(k, None)
            if payload is not None:
                self.view.write(key, t_ns, payload)
        self.passed(k)

    def on_signal(self, key: str, raw: bytes) -> None:
        k = self.counts[key]
        self.counts[key] = k + 1
        if self.stamp == "receipt":
            self.view.write(key, self.get_clock().now().nanoseconds, raw)
        elif k < self.ticks:  # its step's tick is here
            self.view.write(key, self.times[k], raw)
            self.passed(k)
        else:  # ahead of /clock (the reference is one sample ahead): until its tick comes
            waiting = self.pending[key]
            waiting[k] = raw
            if len(waiting) > PENDING_MAX:  # no /clock (a realtime rig, with stamp:=step)
                self.warn_once("no clock", f"{len(waiting)} {key} samples and no /clock tick "
                               "for them: not forwarded (stamp:=receipt for a realtime run)")
                waiting.clear()

    def passed(self, k: int) -> None:
        """Step ``k``'s time is not needed once every topic has had its k-th sample."""
        if all(count > k for count in self.counts.values()):
            self.times.pop(k, None)

    def on_diagnostics(self, raw: bytes) -> None:
        self.view.write_diagnostics(raw)

    def publish_status(self, **extra) -> None:
        view = getattr(self, "view", None)
        super().publish_status(port=view.port if view else None,
                               forwarded=view.forwarded if view else {}, **extra)

    def destroy_node(self) -> None:
        if getattr(self, "view", None) is not None:
            self.view.close()
        super().destroy_node()


def main(args=None) -> int:
    return run(LiveNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
