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

"""``sweep``: what a node's periodic tick takes from its subscriptions, for the messages whose
new-message event rclpy's EventsExecutor never got (seen under load with rmw_fastrtps: a
recorder's subscription stayed hundreds of messages behind, all of them takeable). Each
message is handled once, in order, whether the executor or the sweep takes it."""

from __future__ import annotations

import time

from ros_harness import rclpy
from std_msgs.msg import Float64

from sma_nodes.nodes.base import DATA_QOS, sweep

COUNT = 200


def _pair(context):
    """A publisher node and a subscriber node on the rig's data QoS; the values received."""
    got: list[float] = []
    sender = rclpy.create_node("sweep_sender", context=context)
    receiver = rclpy.create_node("sweep_receiver", context=context)
    publisher = sender.create_publisher(Float64, "swept", DATA_QOS)
    receiver.create_subscription(Float64, "swept", lambda m: got.append(m.data), DATA_QOS)
    deadline = time.monotonic() + 30
    while publisher.get_subscription_count() < 1:
        assert time.monotonic() < deadline, "the subscription never matched"
        time.sleep(0.01)
    return sender, receiver, publisher, got


def _until(condition, what: str, step=lambda: time.sleep(0.005)) -> None:
    deadline = time.monotonic() + 30
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        step()


def test_a_sweep_alone_takes_every_waiting_message_in_order(ros):
    context, _ = ros
    sender, receiver, publisher, got = _pair(context)
    for k in range(COUNT):
        publisher.publish(Float64(data=float(k)))
    taken = []
    _until(lambda: len(got) >= COUNT, "the swept messages",
           lambda: taken.append(sweep(receiver)))
    assert got == [float(k) for k in range(COUNT)]
    assert sum(taken) == COUNT
    assert sweep(receiver) == 0  # nothing left, nothing taken twice
    sender.destroy_node()
    receiver.destroy_node()


def test_sweep_and_the_events_executor_together_handle_each_message_once(ros):
    from rclpy.experimental import EventsExecutor

    context, _ = ros
    sender, receiver, publisher, got = _pair(context)
    executor = EventsExecutor(context=context)
    executor.add_node(receiver)
    swept = []
    for k in range(COUNT):
        publisher.publish(Float64(data=float(k)))
        if k % 7 == 0:  # the executor and the sweep take turns, mid-stream
            executor.spin_once(timeout_sec=0.001)
            swept.append(sweep(receiver))

    def both() -> None:
        executor.spin_once(timeout_sec=0.01)
        swept.append(sweep(receiver))

    _until(lambda: len(got) >= COUNT, "every message", both)
    for _ in range(20):  # events still queued for messages the sweep took find nothing
        executor.spin_once(timeout_sec=0.005)
    assert got == [float(k) for k in range(COUNT)]
    executor.shutdown()
    sender.destroy_node()
    receiver.destroy_node()
