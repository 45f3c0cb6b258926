"""The live view (``sma-rig rig --live``, the ``live`` node): a client that speaks the Foxglove
WebSocket protocol itself (``foxglove_client``, the standard library only) subscribes while a
run goes on; what it receives, decoded by rosbags (not our decoder), equals the recorded bag's
samples at the same log times, decimated as documented."""

from __future__ import annotations

import json
import socket
import sys

import pytest
from commands import one_line_error, run, sma_rig
from conftest import REPO
from foxglove_client import try_connect
from processes import Command, wait_for
from rosbags.typesys import Stores, get_typestore

from sma_nodes.bags.reader import read_bag

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("foxglove")

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
RATE = 50.0  # --live-rate of the run below (the default)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def layout_topics() -> set[str]:
    """The topics the shipped Foxglove layout plots."""
    shipped = REPO / "src/sma_nodes/share/foxglove/sma_rig.json"
    panels = json.loads(shipped.read_text())["configById"]
    paths = [p["value"] for panel in panels.values() for p in panel.get("paths", [])]
    return {path.rsplit(".", 1)[0] for path in paths}


def first_of_each_slot(times, rate: float) -> list[int]:
    """Indices of the first sample in every 1/rate s of run time (the documented rule)."""
    kept, last = [], None
    for i, t in enumerate(times):
        slot = int(t) * rate // 1e9
        if slot != last:
            kept.append(i)
            last = slot
    return kept


def test_live_view_streams_the_bags_samples_decimated(domain, tmp_path):
    port = free_port()
    bag = tmp_path / "run"
    command = Command(tmp_path, "rig", "--cycles", "1", "--frequency", "1", "--live",
                      "--live-port", str(port), "--bag", str(bag), "--json")
    try:
        # the rig starts its run only once the live node reads its topics: the server is up
        # before the first sample, so a client that connects at once sees the whole run
        client = wait_for(lambda: try_connect(port), 120, "the live view's server")
        names = {"/contraction", "/reference", "/current", "/temperature"}
        wait_for(lambda: (client.poll(0.1), names <= {c["topic"] for c in
                                                      client.channels.values()})[1],
                 30, "the channels' advertisements")
        for topic in names:
            channel = client.channel_of(topic)
            assert (channel["schemaName"], channel["encoding"], channel["schemaEncoding"]) == (
                "std_msgs/msg/Float64", "cdr", "ros2msg")
        assert layout_topics() <= names  # the shipped layout plots what the view serves
        assert client.channel_of("/diagnostics")["schemaName"] == (
            "diagnostic_msgs/msg/DiagnosticArray")
        client.subscribe("/contraction", "/reference")
        # the rig stops the live node once the run is recorded: the server closes then
        wait_for(lambda: (client.poll(0.5), client.closed)[1], 120, "the end of the run")
        assert command.wait(60) == 0, command.stderr()
    finally:
        command.reap()
    recorded = read_bag(bag)
    for key in ("contraction", "reference"):
        channel = recorded.topic(key)
        times, values = list(channel.times()), list(channel.values())
        kept = first_of_each_slot(times, RATE)
        received = client.received(f"/{key}")
        decoded = [(t, TYPESTORE.deserialize_cdr(payload, "std_msgs/msg/Float64").data)
                   for t, payload in received]
        assert decoded == [(int(times[i]), float(values[i])) for i in kept], key
        # decimated: one sample per 1/RATE s of run time (1 s: 50, and the last, at 1 s)
        assert len(decoded) == RATE + 1 < len(times) / 10


def test_a_live_view_on_a_taken_port_ends_with_one_line(domain):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = run([sys.executable, "-m", "sma_nodes", "live", "--ros-args", "-p",
                      f"live_port:={port}"], ok=False, timeout=120)
    one_line_error(result, f"live_port = {port}")


@pytest.mark.parametrize("args, message", [
    (["--live-port", "9000"], "--live-port: add --live"),
    (["--live", "--live-port", "70000"], "must be in [0, 65535]"),
    (["--live", "--live-rate", "0"], "must be in [0.01, 100000] Hz"),
])
def test_bad_live_options_are_refused_with_one_line(tmp_path, args, message):
    result = sma_rig("rig", "--cycles", "1", "--bag", str(tmp_path / "bag"), *args, ok=False)
    one_line_error(result, message)
    assert not (tmp_path / "bag").exists()


def test_bad_live_port_of_a_rig_is_refused_before_any_node_starts(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = sma_rig("rig", "--cycles", "1", "--live", "--live-port", str(port),
                         "--bag", str(tmp_path / "bag"), ok=False, timeout=120)
    one_line_error(result, f"live_port = {port}: cannot serve")
    assert not (tmp_path / "bag").exists()
    # no node was started: no (empty) log folder is kept, nor named
    assert "node logs" not in result.stderr
    assert not list((tmp_path / "tmp").glob("sma_rig_logs_*"))


def test_the_live_node_forwards_a_lockstep_stream_at_its_steps_times(ros, start_node):
    """``ros2 run sma_nodes live`` beside a rig: fed by a plain rclpy publisher of /clock and
    the four signals (reliable, keep-all, as the rig's), 200 steps of 1 ms; at 50 Hz it
    forwards every 20th step, each value at its tick's time; and every /diagnostics message:
    the feeder's once, and the live node's own (about 1 Hz)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from ros_harness import spin_until
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    context, executor = ros
    port = free_port()
    live = start_node("live", {"live_port": port}, namespace="/lv")
    client = wait_for(lambda: try_connect(port), 120, "the live node's server")
    node = rclpy.create_node("feeder", namespace="/lv", context=context)
    executor.add_node(node)
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    clock = node.create_publisher(Clock, "/clock", qos)
    names = ("reference", "contraction", "current", "temperature")
    signals = {name: node.create_publisher(Float64, name, qos) for name in names}
    diagnostics = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
    everyone = [clock, *signals.values(), diagnostics]
    spin_until(executor, lambda: all(p.get_subscription_count() >= 1 for p in everyone),
               120, "the live node's subscriptions")
    wait_for(lambda: (client.poll(0.1), client.channel_of("/diagnostics"))[1], 30,
             "the advertisements")
    client.subscribe("/contraction", "/temperature", "/diagnostics")
    value = {name: [100 * i + 0.5 * k for k in range(200)] for i, name in enumerate(names)}
    for k in range(200):
        message = Clock()
        message.clock.nanosec = k * 1_000_000
        clock.publish(message)
        for name in names:
            signals[name].publish(Float64(data=value[name][k]))
    report = DiagnosticArray(status=[DiagnosticStatus(level=b"\x01", name="wire")])
    diagnostics.publish(report)

    def all_arrived() -> bool:
        client.poll(0.1)
        return (len(client.received("/contraction")) >= 10
                and len(client.received("/temperature")) >= 10
                and any(b"wire" in p for _t, p in client.received("/diagnostics"))
                and any(b"/lv/live" in p for _t, p in client.received("/diagnostics")))

    wait_for(all_arrived, 60, "the forwarded samples")
    for name in ("contraction", "temperature"):
        decoded = [(t, TYPESTORE.deserialize_cdr(p, "std_msgs/msg/Float64").data)
                   for t, p in client.received(f"/{name}")]
        assert decoded == [(k * 1_000_000, value[name][k]) for k in range(0, 200, 20)], name
    # every /diagnostics message is forwarded: the feeder's, and the live node's own (1 Hz)
    arrays = [TYPESTORE.deserialize_cdr(p, "diagnostic_msgs/msg/DiagnosticArray").status
              for _t, p in client.received("/diagnostics")]
    assert [[(s.name, s.level) for s in status] for status in arrays
            if status[0].name == "wire"] == [[("wire", 1)]]
    assert {status[0].name for status in arrays} == {"wire", "/lv/live"}
    client.close()
    node.destroy_node()
    assert live.stop() == 130  # SIGINT, as every node
