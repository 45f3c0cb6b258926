"""A rig started by hand - plant, controller, reference and recorder each `ros2 run` with
`--ros-args -r __ns:=/rig1`, the recorder told nothing but its path - records a bag that
`sma-rig evaluate` scores equal to the in-process run; the recorder learned the run record
from the nodes' parameter services."""

import json
import signal
import sys
import time

import numpy as np
import pytest
from commands import one_line_error, run, sma_rig
from ros_harness import spin_until

from sma_nodes.bags.reader import read_bag
from sma_nodes.core import Gains, RunConfig, SquareWave, Wire, simulate
from sma_nodes.ros.rig import PEERS as RIG_PEERS
from sma_nodes.ros.rig import readers_matched, sees_peers

NAMESPACE = "/rig1"


# what each node must see from its own side before the plant may start: the rig's table (what
# `sma-rig rig --attach` waits for) and the recorder's five subscriptions, and every writer must
# have matched every reader the others report (`readers_matched`: counts alone were met by the
# TimeSource's /clock readers while a node's own reader was not yet matched, and step 0 was lost).
PEERS = {**RIG_PEERS,
         "recorder": ({}, {topic: 1 for topic in ("clock", "reference", "current",
                                                  "contraction", "temperature")})}


def start_hand_rig(ros, start_node, tmp_path, options, bag):
    """plant, controller, reference (from `sma-rig params`) and a recorder told only its path,
    all under /rig1; returns the recorder, a status dict kept up to date, start() and
    until(condition, timeout, what) (which fails at once, with the node logs, if the plant's
    run fails)."""
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from sma_nodes.nodes.base import STATUS_QOS

    context, executor = ros
    params = tmp_path / "rig.yaml"
    sma_rig("params", *options, "--out", str(params))
    nodes = {name: start_node(name, namespace=NAMESPACE, params_file=params)
             for name in ("plant", "controller", "reference")}
    recorder = nodes["recorder"] = start_node("recorder", {"path": str(bag)},
                                              namespace=NAMESPACE)
    node = rclpy_node(context)
    status: dict[str, dict] = {}
    for name in PEERS:
        node.create_subscription(String, f"{NAMESPACE}/{name}/status",
                                 lambda m, name=name: status.__setitem__(name, json.loads(m.data)),
                                 STATUS_QOS)
    executor.add_node(node)

    def ready() -> bool:
        return (all(sees_peers(status.get(name), need) for name, need in PEERS.items())
                and readers_matched(status.values()))

    def until(condition, timeout: float, what: str) -> None:
        def check() -> bool:
            plant = status.get("plant", {})
            if plant.get("state") == "failed":
                logs = "\n".join(f"{name}: {n.text()}" for name, n in nodes.items())
                raise AssertionError(f"the run failed: {plant['detail']}\n{logs}")
            return condition()

        spin_until(executor, check, timeout, what)

    def start() -> None:
        until(ready, 120, "every hand-started node to see its peers")
        client = node.create_client(Trigger, f"{NAMESPACE}/plant/start")
        spin_until(executor, client.service_is_ready, 60, "the plant's start service")
        future = client.call_async(Trigger.Request())
        spin_until(executor, future.done, 60, "the plant to start")
        assert future.result().success

    return recorder, status, start, until


def test_hand_started_rig_is_recorded_and_scored_like_the_in_process_run(ros, start_node,
                                                                         tmp_path):
    _context, executor = ros
    options = ["--frequency", "0.5", "--cycles", "1", "--latent-heat", "0.05",
               "--kp", "2.5", "--ki", "0.3", "--kd", "0.9"]
    config = RunConfig(SquareWave(0.5, 1), Gains(2.5, 0.3, 0.9), wire=Wire(latent_heat=0.05))
    bag = tmp_path / "run1"
    recorder, status, start, until = start_hand_rig(ros, start_node, tmp_path, options, bag)
    start()
    samples = simulate(config).steps + 1
    until(lambda: status.get("plant", {}).get("state") == "done", 180, "the run to finish")
    spin_until(executor, lambda: status["recorder"]["messages"]["current"] == samples
               and status["recorder"]["messages"]["contraction"] == samples
               and status["recorder"]["run_record"], 120, "the recorder to record everything")
    assert recorder.stop(signal.SIGINT, 30) == 130, recorder.text()

    scored = json.loads(sma_rig("evaluate", str(bag), "--json").stdout)
    local = simulate(config, response=True).costs
    for key, value in local.as_dict().items():
        assert scored[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key
    assert scored["samples"] == samples and scored["inferred"]["stamping"] == "grid"
    assert scored["inferred"]["reference_source"] == "run record"
    # scored on the wire's true contraction (docs/bench.md), which the plant publishes too
    assert scored["inferred"]["topics"]["contraction"] == f"{NAMESPACE}/wire/contraction"
    assert scored["run_record"] == json.loads(json.dumps(config.describe()))
    # written as Jazzy's rosbag2 writes it: the hashes and QoS lists rosbags computes/reads
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        assert {c.topic for c in reader.connections} == {
            "/clock", *(f"{NAMESPACE}/{n}" for n in ("reference", "current", "contraction",
                                                     "temperature", "wire/contraction",
                                                     "wire/temperature", "wire/current"))}
        for connection in reader.connections:
            assert connection.digest == store.hash_rihs01(connection.msgtype)
            assert connection.ext.offered_qos_profiles[0].reliability.name == "RELIABLE"
            assert connection.msgcount == samples


def test_a_recorder_killed_mid_run_leaves_a_bag_that_recover_rebuilds(ros, start_node,
                                                                      tmp_path):
    """SIGKILL (no chance to finish): `evaluate` names `bag recover`, which rebuilds a complete
    bag holding all but at most the chunk that was being filled (64 KiB, ~1,525 messages)."""
    bag = tmp_path / "killed"
    options = ["--frequency", "0.25", "--cycles", "4"]
    recorder, status, start, until = start_hand_rig(ros, start_node, tmp_path, options, bag)
    start()
    seen = [0]

    def recorded_enough() -> bool:
        seen[0] = sum(status["recorder"]["messages"].values())
        return seen[0] >= 12_000

    until(recorded_enough, 180, "the recorder to record 12,000 messages")
    recorder.stop(signal.SIGKILL, 30)
    one_line_error(sma_rig("evaluate", str(bag), ok=False), "sma-rig bag recover")
    report = json.loads(sma_rig("bag", "recover", str(bag), "--json").stdout)
    assert report["messages"] >= seen[0] - (64 * 1024 // 43 + 1) - 10, (report, seen)
    recovered = read_bag(report["bag"])
    assert not recovered.truncated and "sma_nodes.run" in recovered.metadata
    for key in ("/clock", "reference", "current", "contraction", "temperature"):
        times = recovered.topic(key).times()
        assert len(times) and (np.diff(times) > 0).all()


def rclpy_node(context):
    from rclpy.node import Node

    return Node("hand_test_client", context=context)


def test_recorder_run_config_on_the_command_line(start_node, tmp_path):
    """A quoted JSON run_config is stored; an unquoted one (which rcl would parse as a YAML map
    and refuse with a traceback) gives one line naming the fix; so does JSON that is no run."""
    config = RunConfig(SquareWave(0.25, 2), Gains(1.0, 0.1, 0.2))
    text = json.dumps(config.describe())
    command = [sys.executable, "-m", "sma_nodes", "recorder", "--ros-args", "-p",
               f"path:={tmp_path / 'x'}"]
    one_line_error(run([*command, "-p", f"run_config:={text}"], ok=False), "quote it")
    one_line_error(run([*command, "-p", "run_config:='{\"gains\": 1}'"], ok=False),
                   "run_config")
    assert not (tmp_path / "x").exists()
    recorder = start_node("recorder", {"path": str(tmp_path / "quoted"),
                                       "run_config": f"'{text}'"})
    deadline = time.monotonic() + 60
    while not list((tmp_path / "quoted").glob("*.mcap")) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert recorder.stop(signal.SIGINT, 30) == 130, recorder.text()
    assert read_bag(tmp_path / "quoted").run_record() == json.loads(text)
