"""A subscriber that falls a whole history behind holds a rig node's publisher back: every
sample arrives, once and in order, when it catches up (Fast DDS alone fails the write after
100 ms: a recorder starved of CPU in a long graph run under load ended runs so). One that takes
nothing ends the node's job with one error naming the topic. The subscriber is plain rclpy."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import uuid

import pytest
from processes import wait_for
from ros_harness import rclpy

from sma_nodes import topics
from sma_nodes.errors import SmaError
from sma_nodes.nodes import base

SAMPLES = 12_000  # beyond the writer's history (10,000 unacknowledged samples, measured)

SUBSCRIBER = """
import json, os, sys, time
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
topic, flag, wanted = sys.argv[1], sys.argv[2], int(sys.argv[3])
rclpy.init()
node = rclpy.create_node("slow_subscriber")
got = []
node.create_subscription(Float64, topic, lambda m: got.append(m.data), QoSProfile(
    history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE))
print("subscribed", flush=True)
while not os.path.exists(flag):  # takes nothing until told to
    time.sleep(0.05)
deadline = time.monotonic() + 120
while len(got) < wanted and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
print(json.dumps({"count": len(got), "in_order": got == [float(k) for k in range(len(got))]}))
"""


@pytest.fixture
def publisher_node(domain):
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = base.RigNode("holder", context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def start_subscriber(tmp_path, topic: str):
    flag = tmp_path / "catch_up"
    process = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, topic, str(flag),
                                str(SAMPLES)], stdout=subprocess.PIPE, text=True)
    return process, flag


def matched(node, topic: str):
    publisher = node.create_publisher(base.Float64, topic, base.DATA_QOS)
    wait_for(lambda: publisher.get_subscription_count() == 1, 120, "the subscriber to match")
    return publisher


def test_a_subscriber_a_whole_history_behind_holds_the_publisher_back(publisher_node, tmp_path):
    topic = f"/hold_{uuid.uuid4().hex[:8]}"
    process, flag = start_subscriber(tmp_path, topic)
    try:
        publisher = matched(publisher_node, topic)
        failure = []

        def publish_all() -> None:
            try:
                for k in range(SAMPLES):
                    publisher_node.publish_data(publisher, topics.float64_payload(float(k)))
            except BaseException as error:  # reported by the test thread
                failure.append(error)

        thread = threading.Thread(target=publish_all)
        thread.start()
        wait_for(lambda: "held back" in publisher_node.warned or not thread.is_alive(), 120,
                 "the publisher to be held back")
        assert "held back" in publisher_node.warned, failure  # the history really filled
        flag.touch()
        thread.join(120)
        assert not thread.is_alive() and not failure, failure
        out, _ = process.communicate(timeout=120)
        assert json.loads(out.splitlines()[-1]) == {"count": SAMPLES, "in_order": True}
    finally:
        process.kill()
        process.wait()


def test_a_subscriber_that_takes_nothing_ends_the_job_naming_the_topic(
        publisher_node, tmp_path, monkeypatch):
    monkeypatch.setattr(base, "HOLD_BACK_S", 1.0)
    topic = f"/stuck_{uuid.uuid4().hex[:8]}"
    process, _ = start_subscriber(tmp_path, topic)
    try:
        publisher = matched(publisher_node, topic)
        with pytest.raises(SmaError, match=f"^{topic}: no sample could be sent for 1 s"):
            for k in range(SAMPLES):
                publisher_node.publish_data(publisher, topics.float64_payload(float(k)))
        assert k >= 10_000  # the whole history went before it gave up
    finally:
        process.kill()
        process.wait()
