"""Replay: a recorded run's topics, with its /clock, back onto the graph."""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_harness import spin_until

from sma_nodes.bags.reader import read_bag

SAMPLE = Path(__file__).resolve().parents[1] / "bags" / "sample_run"


def sma_rig_replay(*args, timeout=120):
    return subprocess.Popen([sys.executable, "-m", "sma_nodes", "sma-rig", "replay", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("rate", ["0", "20"])
def test_replay_into_the_controller_alone_reproduces_the_currents(ros, start_node, rate):
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from sma_nodes.nodes.base import DATA_QOS

    bag = read_bag(SAMPLE)
    record = json.loads(bag.metadata["sma_nodes.run"]["config"])
    gains = {k: v for k, v in record["controller"].items() if k != "name"}  # PID's kp, ki, kd
    recorded = bag.topic("current").values()
    context, executor = ros
    start_node("controller", {**gains, "use_sim_time": True})
    node = Node("probe", context=context)
    executor.add_node(node)
    currents = []
    node.create_subscription(Float64, "current", lambda m: currents.append(m.data), DATA_QOS)
    spin_until(executor, lambda: node.count_publishers("current") >= 1, what="controller")
    began = time.monotonic()
    replay = sma_rig_replay(str(SAMPLE), "--rate", rate, "--topics", "/clock", "reference",
                            "contraction")
    spin_until(executor, lambda: len(currents) == len(recorded), timeout=60,
               what=lambda: f"{len(recorded)} currents (got {len(currents)}; replay "
               f"{'running' if replay.poll() is None else 'ended ' + str(replay.poll())})")
    elapsed = time.monotonic() - began
    assert replay.wait(timeout=30) == 0, replay.stderr.read()
    np.testing.assert_array_equal(currents, recorded)
    if rate == "20":  # 8 s of sim time at 20x: at least 0.4 s of wall time
        assert elapsed >= 0.4


def test_replay_with_remapping_and_selection(ros):
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from sma_nodes.nodes.base import DATA_QOS

    context, executor = ros
    node = Node("probe", context=context)
    executor.add_node(node)
    got = []
    node.create_subscription(Float64, "measured", lambda m: got.append(m.data), DATA_QOS)
    replay = sma_rig_replay(str(SAMPLE), "--rate", "0", "--topics", "contraction",
                            "--remap", "contraction:=measured")
    expected = read_bag(SAMPLE).topic("contraction").values()
    spin_until(executor, lambda: len(got) == len(expected), timeout=60, what="remapped topic")
    assert replay.wait(timeout=30) == 0
    np.testing.assert_array_equal(got, expected)


def test_replay_of_a_broken_bag_is_a_one_line_error(tmp_path, domain):
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "bad_0.mcap").write_bytes(b"nope" * 10)
    replay = sma_rig_replay(str(tmp_path / "bad"))
    _, err = replay.communicate(timeout=60)
    assert replay.returncode == 2 and "not an MCAP file" in err and "Traceback" not in err
