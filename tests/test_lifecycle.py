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

"""Managed nodes: plant, controller and reference started by hand with ``autostart:=false``
come up unconfigured; a plain rclpy client (no class of this package, as ``ros2 lifecycle``
would be) drives them through the standard ``lifecycle_msgs`` services, the standard machinery
refuses a transition the state does not allow, /diagnostics reports the lifecycle state, and
the run then equals the in-process core; a rig attached to such nodes brings them up itself."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ros_harness import spin_until

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from sma_nodes.core import Gains, RunConfig, SquareWave, simulate  # noqa: E402
from sma_nodes.nodes.config import node_parameters  # noqa: E402
from sma_nodes.ros.rig import PEERS, readers_matched, sees_peers, unmatched_reader  # noqa: E402

NAMESPACE = "/managed"
NODES = ("plant", "controller", "reference")
CONFIG = RunConfig(SquareWave(0.5, 1), Gains(2.5, 0.3, 0.9))
DATA = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def call(executor, client, request, what: str):
    spin_until(executor, client.service_is_ready, 120, f"{what}: the service")
    future = client.call_async(request)
    spin_until(executor, future.done, 120, what)
    return future.result()


def test_hand_started_nodes_are_configured_and_activated_through_lifecycle_services(
        ros, start_node):
    context, executor = ros
    parameters = node_parameters(CONFIG)
    nodes = {name: start_node(name, {**parameters[name], "autostart": False},
                              namespace=NAMESPACE) for name in NODES}
    client = Node("lifecycle_client", context=context)
    executor.add_node(client)
    change = {n: client.create_client(ChangeState, f"{NAMESPACE}/{n}/change_state")
              for n in NODES}
    get = {n: client.create_client(GetState, f"{NAMESPACE}/{n}/get_state") for n in NODES}

    def state(name: str) -> str:
        return call(executor, get[name], GetState.Request(),
                    f"{name} get_state").current_state.label

    def transition(name: str, transition_id: int) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return call(executor, change[name], request, f"{name} change_state").success

    status: dict[str, dict] = {}
    lifecycle_seen: dict[str, set[str]] = {n: set() for n in NODES}
    for name in NODES:
        client.create_subscription(
            String, f"{NAMESPACE}/{name}/status",
            lambda m, name=name: status.__setitem__(name, json.loads(m.data)), LATCHED)

    def on_diagnostics(array: DiagnosticArray) -> None:
        for item in array.status:
            name = item.name.rsplit("/", 1)[-1]
            if item.name.startswith(f"{NAMESPACE}/") and name in lifecycle_seen:
                values = {kv.key: kv.value for kv in item.values}
                lifecycle_seen[name].add(values.get("lifecycle"))

    client.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics,
                               QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    recorded: dict[str, list] = {"clock": [], "reference": [], "contraction": [],
                                 "temperature": [], "current": []}
    for topic in ("reference", "contraction", "temperature", "current"):
        client.create_subscription(Float64, f"{NAMESPACE}/{topic}",
                                   lambda m, topic=topic: recorded[topic].append(m.data), DATA)
    client.create_subscription(Clock, "/clock", lambda m: recorded["clock"].append(
        m.clock.sec * 1_000_000_000 + m.clock.nanosec), DATA)

    # unconfigured as started; activate before configure is refused by the standard machinery
    for name in NODES:
        assert state(name) == "unconfigured", nodes[name].text()
        available = call(executor, client.create_client(
            GetAvailableTransitions, f"{NAMESPACE}/{name}/get_available_transitions"),
            GetAvailableTransitions.Request(), f"{name} transitions").available_transitions
        assert "configure" in {t.transition.label for t in available}
        assert "activate" not in {t.transition.label for t in available}
        assert not transition(name, Transition.TRANSITION_ACTIVATE)
        assert state(name) == "unconfigured"
    # an unconfigured plant refuses a run (the project's start service checks the state)
    start = client.create_client(Trigger, f"{NAMESPACE}/plant/start")
    refused = call(executor, start, Trigger.Request(), "plant start while unconfigured")
    assert not refused.success and "unconfigured" in refused.message

    spin_until(executor, lambda: all("unconfigured" in lifecycle_seen[n] for n in NODES), 60,
               "/diagnostics to report unconfigured")
    for name in NODES:  # configure (parameters checked, the step loaded), then activate
        assert transition(name, Transition.TRANSITION_CONFIGURE), nodes[name].text()
        assert state(name) == "inactive"
    for name in NODES:
        assert transition(name, Transition.TRANSITION_ACTIVATE), nodes[name].text()
        assert state(name) == "active"
    spin_until(executor, lambda: all(status.get(n, {}).get("lifecycle") == "active"
                                     for n in NODES), 60, "every status to say active")
    spin_until(executor, lambda: all("active" in lifecycle_seen[n] for n in NODES), 60,
               "/diagnostics to report active")

    # every writer matched every reader (this client's too) before the plant's first sample
    probe = {"node": client.get_fully_qualified_name(),
             "reads": {f"{NAMESPACE}/{t}": 1
                       for t in ("reference", "contraction", "temperature", "current")}
             | {"/clock": 1}}
    try:
        spin_until(executor, lambda: all(sees_peers(status.get(n), PEERS[n]) for n in NODES)
                   and readers_matched([*(status.get(n) for n in NODES), probe]), 120,
                   "every node to see its peers")
    except AssertionError as error:
        unmatched = unmatched_reader([*(status.get(n) for n in NODES), probe])
        raise AssertionError(f"{error}: {unmatched}; {status}") from None
    assert call(executor, start, Trigger.Request(), "plant start").success

    local = simulate(CONFIG, keep_trajectory=True).trajectory
    samples = len(local.t_ns)
    spin_until(executor, lambda: status.get("plant", {}).get("state") in ("done", "failed")
               and len(recorded["current"]) >= samples - 1
               and all(len(recorded[t]) == samples
                       for t in ("clock", "reference", "contraction", "temperature")),
               180, lambda: f"the run to finish: {({k: len(v) for k, v in recorded.items()})}")
    assert status["plant"]["state"] == "done", status["plant"]
    np.testing.assert_array_equal(np.array(recorded["clock"]), local.t_ns)
    for name in ("reference", "contraction", "temperature"):
        np.testing.assert_allclose(recorded[name], getattr(local, name), rtol=0, atol=1e-12)
    # the controller answers every sample; the answer to the last one ends the run
    np.testing.assert_allclose(recorded["current"][:samples - 1], local.current[:samples - 1],
                               rtol=0, atol=1e-12)

    # deactivate stops, cleanup resets: back to unconfigured, and up again
    for name in NODES:
        assert transition(name, Transition.TRANSITION_DEACTIVATE)
        assert transition(name, Transition.TRANSITION_CLEANUP)
        assert state(name) == "unconfigured"
    assert not transition("plant", Transition.TRANSITION_DEACTIVATE)  # not from unconfigured
    for name in NODES:
        assert nodes[name].process.poll() is None, nodes[name].text()


def test_an_attached_rig_brings_unconfigured_nodes_up_through_their_lifecycle_services(
        domain, start_node):
    """Nodes started by hand with ``autostart:=false``: the runner configures and activates
    them (``RigClient.bring_up``, lifecycle_msgs/ChangeState) and its run equals the core."""
    from sma_nodes.ros.rig import Rig

    parameters = node_parameters(CONFIG)
    namespace = "/managed_rig"
    for name in NODES:
        start_node(name, {**parameters[name], "autostart": False}, namespace=namespace)
    with Rig(CONFIG, namespace=namespace, spawn=False, timeout=60.0) as rig:
        graph = rig.run()
        assert all(rig.client.status[n]["lifecycle"] == "active" for n in NODES)
    local = simulate(CONFIG, keep_trajectory=True)
    np.testing.assert_array_equal(graph.trajectory.t_ns, local.trajectory.t_ns)
    for name in ("reference", "contraction", "temperature", "current"):
        np.testing.assert_allclose(getattr(graph.trajectory, name),
                                   getattr(local.trajectory, name), rtol=0, atol=1e-12)
    assert graph.costs.j1 == pytest.approx(local.costs.j1, rel=1e-12)
