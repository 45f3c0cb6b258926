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

"""``replay``: publishes a recorded run's topics, with its ``/clock``, at the recorded rate,
faster (``rate``), or as fast as the subscribers take them (``rate:=0``, held back by the
keep-all QoS instead of dropping).

Parameters: ``bag`` (folder or .mcap), ``rate``, ``topics`` (rig topics to publish, e.g.
``["/clock", "reference", "contraction"]`` to drive a controller alone), ``remap`` (e.g.
``["contraction:=measured"]``), ``wait_for_subscribers`` (start once every topic has that many).
"""

from __future__ import annotations

import time

from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from sma_nodes import topics
from sma_nodes.bags.reader import read_bag, timeline
from sma_nodes.errors import ParameterError, SmaError
from sma_nodes.nodes.base import DATA_QOS, RigNode, run_task

MESSAGE_TYPES = {topics.CLOCK: Clock, **dict.fromkeys(topics.SIGNALS, Float64)}


class ReplayNode(RigNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("replay", **kwargs)
        self.declare("bag", "", "bag folder or .mcap file to replay")
        self.declare("rate", 1.0, "playback rate: 1 = recorded pace, 0 = as fast as possible",
                     0.0, 1e6)
        self.declare("topics", list(MESSAGE_TYPES), "rig topics to publish")
        self.declare("remap", [""], "topic remappings FROM:=TO (e.g. contraction:=measured)")
        self.declare("wait_for_subscribers", 1, "publish once every topic has this many "
                     "subscribers", 0, 100)
        self.declare("timeout", 10.0, "seconds to wait for the subscribers", 0.0, 3600.0)
        keys = [k if k.startswith("/") else k.strip("/") for k in self.param("topics")]
        for key in keys:
            if key not in MESSAGE_TYPES:
                raise ParameterError("topics", key, f"must be among {list(MESSAGE_TYPES)}")
        renames = {}
        for rule in self.param("remap"):
            if rule:
                if ":=" not in rule:
                    raise ParameterError("remap", rule, "must be FROM:=TO")
                source, target = rule.split(":=", 1)
                if source not in keys:
                    raise ParameterError("remap", rule, f"FROM must be one of {keys}")
                try:
                    topics.check_topic(target)
                except ParameterError as error:
                    raise ParameterError("remap", rule, f"TO is {error.reason}") from None
                renames[source] = target
        if not self.param("bag"):
            raise ParameterError("bag", "", "the bag to replay is required")
        self.keys = keys
        self.times, self.which, self.payloads = timeline(read_bag(self.param("bag")), keys)
        self.pubs = [self.create_publisher(MESSAGE_TYPES[k], renames.get(k, k), DATA_QOS)
                     for k in keys]

    def wait_for_subscribers(self, executor, stop) -> None:
        wanted = self.param("wait_for_subscribers")
        deadline = time.monotonic() + self.param("timeout")
        while any(p.get_subscription_count() < wanted for p in self.pubs):
            if stop.done():
                return
            if time.monotonic() > deadline:
                missing = [p.topic_name for p in self.pubs if p.get_subscription_count() < wanted]
                raise SmaError(f"waited {self.param('timeout'):g} s (timeout) for {wanted} "
                               f"subscriber(s) on each topic: none on {', '.join(missing)}")
            executor.spin_once(timeout_sec=0.05)
        # said once it starts, so that a replay nobody listens to ends with its one line
        self.get_logger().info(f"replaying {len(self.payloads)} messages on {self.keys}")

    def play(self, executor, stop) -> int:
        """Publish every message at its time; return how many were published."""
        rate = self.param("rate")
        began = time.monotonic()
        first = int(self.times[0]) if len(self.times) else 0
        self.set_state("running", f"replaying {len(self.payloads)} messages")
        for count, (t_ns, index, payload) in enumerate(
                zip(self.times.tolist(), self.which.tolist(), self.payloads)):
            if stop.done():
                return count
            if rate > 0:
                delay = began + (t_ns - first) * 1e-9 / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            self.publish_data(self.pubs[index], payload)
            if count % 2000 == 0:
                executor.spin_once(timeout_sec=0)
        # reliable: done only once every subscriber has everything
        late = set(self.deliver(self.param("timeout"))) & {p.topic_name for p in self.pubs}
        if stop.done():
            return len(self.payloads)
        if late:
            raise SmaError(f"subscribers of {', '.join(sorted(late))} did not acknowledge every "
                           f"message within {self.param('timeout')} s")
        self.set_state("done", f"replayed {len(self.payloads)} messages")
        return len(self.payloads)


def play(node: ReplayNode, stop) -> None:
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    node.wait_for_subscribers(executor, stop)
    node.play(executor, stop)


def main(args=None) -> int:
    return run_task(ReplayNode, play, args)


if __name__ == "__main__":
    raise SystemExit(main())
