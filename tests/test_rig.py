"""The rig through the ROS graph: nodes in separate processes, lockstep, equal to the core."""

import json
import os
import shutil
import signal
import time
from types import SimpleNamespace

import numpy as np
import pytest
from commands import sma_rig
from ros_harness import spin_until
from same import assert_same_metrics

from sma_nodes.core import Gains, RunConfig, SquareWave, Step, Wire, simulate
from sma_nodes.errors import PeerTimeout, SmaError
from sma_nodes.ros.rig import Rig
from sma_nodes.ros.runs import run_graph

CONFIG = RunConfig(SquareWave(0.25, 1), Gains(1.1477, 0.4265, 1.346))


def assert_same_run(graph, config):
    local = simulate(config, keep_trajectory=True, response=True)
    assert_same_metrics(graph.response, local.response)  # the step-response metrics too
    for name in ("t_ns", "reference", "contraction", "temperature", "current"):
        np.testing.assert_allclose(getattr(graph.trajectory, name),
                                   getattr(local.trajectory, name), rtol=0, atol=1e-12)
    for key, value in local.costs.as_dict().items():
        if value is None:
            assert getattr(graph.costs, key) is None
        else:
            assert getattr(graph.costs, key) == pytest.approx(value, rel=1e-12, abs=1e-15)
    assert graph.steps == local.steps


@pytest.mark.quick
@pytest.mark.parametrize("executor", ["events", "single"])
def test_graph_run_equals_the_in_process_core(domain, executor):
    assert_same_run(run_graph(CONFIG, executor=executor), CONFIG)


def test_step_reference_and_rk4_through_the_graph(domain):
    from sma_nodes.core import Scheme

    config = RunConfig(Step(2.0), Gains(4.5228, 0.094519, 0.0013198), Scheme("rk4"))
    graph = run_graph(config)
    assert_same_run(graph, config)
    worst = graph.response["worst"]  # a response that rises and settles: compared, not None
    assert worst["rise_s"] > 0 and worst["settling_s"] > worst["rise_s"]


def test_gains_change_between_runs_without_restarting(domain):
    with Rig(CONFIG) as rig:
        pids = {name: p.pid for name, p in rig.processes.items()}
        first = rig.run()
        other = Gains(5.3877, 4.577, 5.1752)
        second = rig.run(other)
        assert {name: p.pid for name, p in rig.processes.items()} == pids
        assert_same_run(first, CONFIG)
        assert_same_run(second, CONFIG.with_gains(other))
        with pytest.raises(SmaError, match="kp"):
            # bypass the dataclass's own check: the controller must refuse by itself
            rig.client.set_controller(SimpleNamespace(kp=-1.0, ki=0.0, kd=0.0))
        assert_same_run(rig.run(), CONFIG)  # a refused change leaves the gains as they were


def test_invalid_parameters_are_refused_with_a_reason(ros, start_node):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    context, executor = ros
    start_node("controller", {"kp": 1.0})
    node = rclpy_node(context, "probe")
    executor.add_node(node)
    client = AsyncParameterClient(node, "/controller")
    spin_until(executor, client.services_are_ready, what="controller parameter services")
    cases = [([Parameter("kp", value=-1.0)], "kp"),
             ([Parameter("current_max", value=0.0)], "CurrentLimits.high = 0.0"),
             ([Parameter("kd", value=float("nan"))], "kd")]
    for parameters, reason in cases:
        future = client.set_parameters(parameters)
        spin_until(executor, future.done, what="set_parameters")
        result = future.result().results[0]
        assert not result.successful and reason in result.reason, result.reason
    future = client.get_parameters(["kp", "current_max"])
    spin_until(executor, future.done, what="get_parameters")
    assert [v.double_value for v in future.result().values] == [1.0, 1.0]


@pytest.mark.parametrize(("name", "parameter", "message"), [
    ("plant", "timeout:=abc", "timeout = 'abc': must be a real number"),
    ("plant", "dt:=0.0", "dt = 0.0: must be in [1e-05, 10]"),
    ("plant", "scheme:=euler", "scheme = 'euler': must be one of"),
    ("controller", "kp:=-1.0", "kp = -1.0: must be in [0, 1000]"),
    ("controller", "controller:=fuzzy", "controller = 'fuzzy': must be one of"),
    ("plant", "surface.x2:=0.0", "surface.x2 = 0.0: must be in (0, 10]"),
    ("controller", "current_max:=0.0", "CurrentLimits.high = 0.0"),
])
def test_invalid_start_parameters_end_the_node_with_one_line(domain, name, parameter, message):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "sma_nodes", name, "--ros-args", "-p",
                          parameter], capture_output=True, text=True, timeout=60)
    lines = [line for line in out.stderr.splitlines() if "RTPS_TRANSPORT_SHM" not in line]
    assert out.returncode == 2 and len(lines) == 1 and message in lines[0], out.stderr


def test_an_integer_is_taken_for_a_float_parameter(ros, start_node):
    from rclpy.parameter_client import AsyncParameterClient

    context, executor = ros
    start_node("plant", {"timeout": 60, "dt": 1})  # as `ros2 run ... -p timeout:=60` gives
    node = rclpy_node(context, "probe")
    executor.add_node(node)
    client = AsyncParameterClient(node, "/plant")
    spin_until(executor, client.services_are_ready, what="plant parameter services")
    future = client.get_parameters(["timeout", "dt"])
    spin_until(executor, future.done, what="get_parameters")
    assert [v.double_value for v in future.result().values] == [60.0, 1.0]


def rclpy_node(context, name):
    from rclpy.node import Node

    return Node(name, context=context)


def test_plant_cleans_bad_current_and_stays_finite(ros, start_node):
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64
    from std_srvs.srv import Trigger

    from sma_nodes.nodes.base import DATA_QOS

    context, executor = ros
    plant = start_node("plant", {"frequency": 0.5, "cycles": 1, "scheme": "fd", "dt": 0.01})
    node = rclpy_node(context, "fake_controller")
    executor.add_node(node)
    received = {"contraction": [], "temperature": [], "clock": []}
    subscriptions = []
    for topic, kind in (("contraction", Float64), ("temperature", Float64), ("/clock", Clock)):
        sink = received[topic.strip("/")]
        subscriptions.append(node.create_subscription(
            kind, topic, lambda m, sink=sink: sink.append(m), DATA_QOS))
    current = node.create_publisher(Float64, "current", DATA_QOS)
    start = node.create_client(Trigger, "/plant/start")
    status = node_status(node)
    # matched from both sides (ours and the plant's, by its status), not just discovered
    spin_until(executor, lambda: current.get_subscription_count() >= 1
               and all(s.get_publisher_count() >= 1 for s in subscriptions)
               and start.service_is_ready() and matched(status, {"/current": 1},
                                                       {"/contraction": 1, "/clock": 1}),
               timeout=60, what="plant discovery")
    future = start.call_async(Trigger.Request())
    spin_until(executor, future.done, what="start")
    bad = [float("nan"), float("inf"), -float("inf"), -3.0, 7.0]
    values = bad * 4 + [0.5] * 180
    for k, value in enumerate(values):
        spin_until(executor, lambda k=k: len(received["temperature"]) > k, what=f"sample {k}")
        current.publish(Float64(data=value))
    spin_until(executor, lambda: len(received["temperature"]) == 201, what="the last sample")
    temperatures = [m.data for m in received["temperature"]]
    assert np.isfinite(temperatures).all()
    assert max(temperatures) < 25 + 165  # 7 A was clamped to 1 A
    plant.stop()
    log = plant.text()
    for kind in ("not finite", "below", "above"):
        assert log.count(kind) == 1, log  # warned once per kind


def node_status(node, name: str = "plant") -> dict:
    """The latest status of a node, kept up to date by a subscription of ``node``."""
    from std_msgs.msg import String

    from sma_nodes.nodes.base import STATUS_QOS

    status: dict = {}
    node.create_subscription(String, f"/{name}/status",
                             lambda m: status.update(json.loads(m.data)), STATUS_QOS)
    return status


def matched(status: dict, subscriptions: dict, publishers: dict) -> bool:
    """The node's status reports at least these matched peers per topic."""
    return (all(status.get("subscriptions", {}).get(t, 0) >= n for t, n in subscriptions.items())
            and all(status.get("publishers", {}).get(t, 0) >= n for t, n in publishers.items()))


def test_a_writer_must_name_every_reader_of_every_node():
    """``readers_matched``: each writer must have matched, by node, as many readers as each
    node reports having; a total met by other nodes' readers does not do."""
    from sma_nodes.ros.rig import readers_matched, unmatched_reader

    plant = {"node": "/r/plant", "reads": {"/r/current": 1},
             "readers": {"/r/clock": {"/r/controller": 2, "/r/reference": 1, "/r/recorder": 1}}}
    others = [{"node": "/r/controller", "reads": {"/r/clock": 2}},
              {"node": "/r/reference", "reads": {"/r/clock": 2}},
              {"node": "/r/recorder", "reads": {"/r/clock": 1}}]
    assert sum(plant["readers"]["/r/clock"].values()) >= 3  # the old count of 3 was met
    assert unmatched_reader([plant, *others]) == ("/r/plant has matched 1 of the 2 readers of "
                                                  "/r/clock of /r/reference")
    plant["readers"]["/r/clock"]["/r/reference"] = 2
    assert readers_matched([plant, *others])
    assert not readers_matched([plant, *others, {"node": "/r/new", "reads": {"/r/clock": 1}}])
    assert readers_matched([plant, *others, {"node": "/r/new", "reads": {"/r/other": 1}}])


def test_a_writer_names_the_readers_it_has_matched(ros, start_node):
    """The plant's status names, per node, the /clock readers it has matched. A node with
    use_sim_time has two (its TimeSource's and its own), so a count of matched readers is met
    by the TimeSource's alone while the node's own reader may not be matched yet (then it
    never gets tick 0: volatile); once the plant names both, that reader gets tick 0."""
    from collections import Counter

    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    from sma_nodes.nodes.base import DATA_QOS
    from sma_nodes.ros.rig import readers_matched, sees_peers

    context, executor = ros
    start_node("plant", {"timeout": 30.0})
    probe = rclpy_node(context, "probe")
    executor.add_node(probe)
    status = node_status(probe)
    listener = Node("listener", context=context,
                    parameter_overrides=[Parameter("use_sim_time", value=True)])
    executor.add_node(listener)
    spin_until(executor, lambda: sees_peers(status or None, ({"clock": 1}, {})), 120,
               "the plant to match the TimeSource's /clock reader")
    ticks: list = []
    listener.create_subscription(Clock, "/clock", ticks.append, DATA_QOS)
    reads = Counter(s.topic_name for s in listener.subscriptions)
    assert reads["/clock"] == 2  # the TimeSource's and the one just made
    mine = {"node": listener.get_fully_qualified_name(), "reads": dict(reads)}
    # the count is met, the names are not: the plant has not reported the new reader yet
    assert sees_peers(status, ({"clock": 1}, {})) and not readers_matched([status, mine])
    spin_until(executor, lambda: readers_matched([status, mine]), 60,
               "the plant to name both /clock readers of the listener")
    assert status["readers"]["/clock"]["/listener"] == 2
    start = probe.create_client(Trigger, "/plant/start")
    spin_until(executor, start.service_is_ready, 60, "the plant's start service")
    future = start.call_async(Trigger.Request())
    spin_until(executor, lambda: future.done() and ticks, 30, "tick 0 at the listener")
    assert (ticks[0].clock.sec, ticks[0].clock.nanosec) == (0, 0)


def test_missing_controller_times_out_with_a_message(ros, start_node):
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from sma_nodes.nodes.base import STATUS_QOS

    context, executor = ros
    start_node("plant", {"timeout": 1.0})
    node = rclpy_node(context, "probe")
    executor.add_node(node)
    status = []
    node.create_subscription(String, "/plant/status", lambda m: status.append(json.loads(m.data)),
                             STATUS_QOS)
    start = node.create_client(Trigger, "/plant/start")
    spin_until(executor, start.service_is_ready, what="plant start service")
    future = start.call_async(Trigger.Request())
    spin_until(executor, future.done, what="start")
    spin_until(executor, lambda: status and status[-1]["state"] == "failed", timeout=60,
               what="the plant to give up")
    assert "no current for step 0" in status[-1]["detail"]


def test_killed_controller_ends_a_run_with_an_error(domain):
    with pytest.raises((SmaError, PeerTimeout), match="controller"), Rig(
            RunConfig(SquareWave(0.05, 2), CONFIG.gains), timeout=3.0) as rig:
        rig.processes["controller"].kill()
        rig.run()
    shutil.rmtree(rig.log_dir)  # kept for the user after a failure


def test_a_stalled_run_says_where_each_side_stands(domain):
    """The controller stopped (SIGSTOP) mid-run: the error names the step the plant waits on
    and what the recorder got, and the two agree (one current short of the plant's samples,
    the reference one sample ahead), with the controller's last report."""
    import re
    import threading

    rig = Rig(RunConfig(SquareWave(0.05, 2), CONFIG.gains), timeout=5.0)
    error: list[Exception] = []

    def run() -> None:
        with pytest.raises(PeerTimeout) as raised:
            rig.run()
        error.append(raised.value)

    try:
        thread = threading.Thread(target=run)
        thread.start()
        deadline = time.monotonic() + 120
        while rig.client.recorder is None or rig.client.recorder.counts["current"] < 200:
            assert time.monotonic() < deadline and thread.is_alive(), "the run did not start"
            time.sleep(0.05)
        os.kill(rig.processes["controller"].pid, signal.SIGSTOP)
        thread.join(timeout=120)
    finally:
        if rig.processes["controller"].poll() is None:
            os.kill(rig.processes["controller"].pid, signal.SIGCONT)  # to stop it cleanly
        thread.join(timeout=60)
        rig.close()
    assert error, "the run did not end with PeerTimeout"
    message = str(error[0])
    # the plant's own account: its failure, or (the rig's timeout first) its last report
    found = re.search(r"no current for step (\d+)|plant last reported running at step (\d+)",
                      message)
    assert found, message
    k = int(next(group for group in found.groups() if group))
    assert k >= 200
    # what the plant and the reference (not stopped) sent, exactly; of the currents, what had
    # reached the recorder when the controller froze: the plant's k (or k - 1, if it froze
    # between its two deliveries of the last one), fewer if the recorder lagged (a loaded
    # machine: a frozen process delivers nothing more of what it published)
    assert (f"recorded clock {k + 1}, reference {k + 2}, current ") in message, message
    currents = re.search(rf"current (\d+), contraction {k + 1}, temperature {k + 1}", message)
    assert currents and 200 <= int(currents.group(1)) <= k, message
    assert "controller last reported" in message and "answered" in message


@pytest.mark.parametrize("executor", ["events", "single"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_nodes_shut_down_cleanly_on_signals(ros, start_node, executor, sig):
    """Signalled once up and spinning (each has published its status): exit 128 + signal
    (130 / 143, as a command), no traceback.
    (Signals during start-up: test_reliability.)"""
    context, executor_ = ros
    names = ("plant", "controller", "reference")
    nodes = [start_node(name, {"executor": executor}) for name in names]
    probe = rclpy_node(context, "probe")
    executor_.add_node(probe)
    statuses = [node_status(probe, name) for name in names]
    spin_until(executor_, lambda: all(statuses) or any(n.process.poll() is not None
                                                       for n in nodes),
               timeout=120, what="every node up")
    assert all(n.process.poll() is None for n in nodes), [n.text() for n in nodes]
    assert [n.stop(sig, timeout=30) for n in nodes] == [128 + sig] * 3
    assert not any("Traceback" in n.text() for n in nodes)


def test_two_rigs_side_by_side_in_one_domain(domain):
    """Two rigs, each under its own namespace with its own /clock, run at the same time and
    each equals its in-process run."""
    import threading

    configs = [CONFIG, RunConfig(SquareWave(0.5, 2), Gains(6.2908, 0.0, 0.0))]
    rigs = [Rig(c) for c in configs]
    results: dict[int, object] = {}
    errors: dict[int, str] = {}

    def run(i: int) -> None:
        try:
            results[i] = rigs[i].run()
        except Exception as error:  # named with the node logs below
            logs = {p.name: p.read_text(errors="replace")[-2000:]
                    for p in sorted(rigs[i].log_dir.glob("*.log"))}
            errors[i] = f"{error}\n{logs}"

    try:
        threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=120)
        assert not errors, errors
        assert set(results) == {0, 1}
        for i, config in enumerate(configs):
            assert_same_run(results[i], config)
    finally:
        for rig in rigs:
            rig.close()


def test_realtime_mode_steps_on_wall_clock(ros, start_node):
    """Realtime: the same nodes on 100 Hz timers holding the last input; the wire heats as the
    in-process run does (not to the digit: inputs are sampled by wall-clock timers)."""
    from std_msgs.msg import Float64, String
    from std_srvs.srv import Trigger

    from sma_nodes.core import Scheme
    from sma_nodes.nodes.base import DATA_QOS, STATUS_QOS

    context, executor = ros
    common = {"mode": "realtime", "dt": 0.01}
    step = {"reference": "step", "duration": 3.0}
    start_node("plant", {**common, **step, "scheme": "fd"})
    start_node("controller", {**common, "kp": 4.5228, "ki": 0.094519, "kd": 0.0013198})
    start_node("reference", {**common, **step})
    node = rclpy_node(context, "probe")
    executor.add_node(node)
    status, contraction = {}, []
    node.create_subscription(String, "/plant/status",
                             lambda m: status.update(json.loads(m.data)), STATUS_QOS)
    node.create_subscription(Float64, "contraction", lambda m: contraction.append(m.data),
                             DATA_QOS)
    clients = {name: node.create_client(Trigger, f"/{name}/start")
               for name in ("reference", "plant")}
    controller, reference = node_status(node, "controller"), node_status(node, "reference")
    spin_until(executor, lambda: all(c.service_is_ready() for c in clients.values())
               and matched(status, {"/current": 1}, {"/contraction": 2})
               and matched(controller, {"/reference": 1, "/contraction": 1}, {"/current": 1})
               and matched(reference, {}, {"/reference": 1}),
               timeout=60, what="realtime rig")
    for client in clients.values():
        future = client.call_async(Trigger.Request())
        spin_until(executor, future.done, what="start")
    began = time.monotonic()
    spin_until(executor, lambda: status.get("state") == "done", timeout=20, what="the run")
    elapsed = time.monotonic() - began
    assert 2.5 < elapsed < 30.0  # 300 steps of 10 ms on the wall clock (late under load)
    # each deadline of 10 ms up to the last step was stepped or counted as missed (not all
    # steps are late once one is: lateness is per step)
    stats = status["realtime"]
    assert abs(status["steps"] + stats["missed"] - stats["wall_s"] * 100) <= 1
    assert status["overruns"] == stats["missed"]
    assert stats["sim_s"] == pytest.approx(stats["wall_s"]) and stats["sim_s"] >= 3.0
    local = simulate(RunConfig(Step(3.0), Gains(4.5228, 0.094519, 0.0013198),
                               Scheme("fd", dt=0.01)), keep_trajectory=True)
    assert contraction[-1] == pytest.approx(local.trajectory.contraction[-1], abs=1.0)
    assert max(contraction) > 6.0


@pytest.mark.parametrize("value", [0.0, -1.5, 174.1, 1e-300, float("inf"), float("nan")])
def test_raw_float64_payloads_are_what_rclpy_serializes(value):
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64

    from sma_nodes import topics
    from sma_nodes.nodes.base import float64_of

    payload = topics.float64_payload(value)
    assert payload == serialize_message(Float64(data=value))
    assert np.array_equal(float64_of(payload), deserialize_message(payload, Float64).data,
                          equal_nan=True)
    # a big-endian CDR payload (another publisher's encoding) goes through rclpy's decoder
    big_endian = b"\x00\x00\x00\x00" + np.array([value], ">f8").tobytes()
    assert np.array_equal(float64_of(big_endian), value, equal_nan=True)


@pytest.mark.parametrize("t_ns", [0, 999_999_999, 1_000_000_000, 19_000_000_001, 2**31 * 10**9 - 1])
def test_raw_clock_payloads_are_what_rclpy_serializes(t_ns):
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    from sma_nodes import topics
    from sma_nodes.nodes.base import clock_ns_of

    message = Clock(clock=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9))
    assert topics.clock_payload(t_ns) == serialize_message(message)
    assert clock_ns_of(serialize_message(message)) == t_ns
    with pytest.raises(ValueError, match="not a little-endian CDR Clock"):
        topics.clock_ns(b"\x00\x01\x00\x00\x01")


def test_a_rig_attaches_to_nodes_started_separately_only_if_they_run_its_config(start_node,
                                                                                 tmp_path):
    """Nodes started by hand from ``sma-rig params``'s file run that config through the graph
    (by ``Rig(spawn=False)`` and by ``sma-rig rig --attach``); another config is refused."""
    namespace = "/bench_rig"
    gains = ["--kp", "2.5", "--ki", "0.3", "--kd", "0.9"]
    run = ["--frequency", "0.5", "--cycles", "1", "--latent-heat", "0.05", *gains]
    params = tmp_path / "rig.yaml"
    sma_rig("params", *run, "--out", str(params))
    for name in ("plant", "controller", "reference"):
        start_node(name, namespace=namespace, params_file=params)
    same = RunConfig(SquareWave(0.5, 1), Gains(2.5, 0.3, 0.9), wire=Wire(latent_heat=0.05))
    other = RunConfig(SquareWave(0.25, 1), same.gains)
    mismatch = (r"plant frequency = 0.5 \(the run: 0.25\); plant wire.latent_heat = 0.05 "
                r"\(the run: 0.0618\); reference frequency = 0.5")
    with Rig(other, namespace=namespace, spawn=False, timeout=30.0) as rig, pytest.raises(
            SmaError, match=mismatch):
        rig.run()
    with Rig(same, namespace=namespace, spawn=False, timeout=30.0) as rig:
        assert_same_run(rig.run(), same)
    # the command line's way: sma-rig rig --attach, recorded, then evaluated from the bag
    bag = tmp_path / "attached"
    out = sma_rig("rig", *run, "--attach", namespace, "--bag", str(bag), "--json")
    local = simulate(same).costs
    assert json.loads(out.stdout)["j1"] == pytest.approx(local.j1, rel=1e-12)
    assert json.loads(sma_rig("evaluate", str(bag), "--json").stdout)["j1"] == pytest.approx(
        local.j1, rel=1e-12)


def test_controller_node_takes_new_gains_at_the_next_sample_and_answers_nan_with_0_a(
        ros, start_node):
    """Samples fed by hand: the k-th current equals the core's PID, with the gains changed
    through the parameter service after sample 5 and a NaN contraction at sample 9."""
    from builtin_interfaces.msg import Time
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    from sma_nodes.core import Pid
    from sma_nodes.nodes.base import DATA_QOS

    context, executor = ros
    before, after = Gains(1.5, 0.4, 0.02), Gains(1.2, 0.1, 0.005)
    controller = start_node("controller", {"kp": before.kp, "ki": before.ki, "kd": before.kd,
                                           "use_sim_time": True})
    node = rclpy_node(context, "fake_plant")
    executor.add_node(node)
    currents = []
    node.create_subscription(Float64, "current", lambda m: currents.append(m.data), DATA_QOS)
    publishers = {topic: node.create_publisher(kind, topic, DATA_QOS) for topic, kind in
                  (("/clock", Clock), ("reference", Float64), ("contraction", Float64))}
    parameters = AsyncParameterClient(node, "/controller")
    spin_until(executor, lambda: all(p.get_subscription_count() >= 1
                                     for p in publishers.values())
               and node.count_publishers("current") >= 1 and parameters.services_are_ready(),
               what="controller discovery")
    samples = [(k * 7_000_000, 0.0 if k < 2 else 8.0, 7.6 + 0.002 * k) for k in range(14)]
    samples[9] = (samples[9][0], 8.0, float("nan"))
    pid = Pid(before)
    expected = []
    for k, (t_ns, reference, contraction) in enumerate(samples):
        if k == 6:
            future = parameters.set_parameters([Parameter("kp", value=after.kp),
                                                Parameter("ki", value=after.ki),
                                                Parameter("kd", value=after.kd)])
            spin_until(executor, future.done, what="set_parameters")
            assert all(r.successful for r in future.result().results)
            pid.gains = after
        publishers["/clock"].publish(Clock(clock=Time(sec=0, nanosec=t_ns)))
        publishers["reference"].publish(Float64(data=reference))
        publishers["contraction"].publish(Float64(data=contraction))
        spin_until(executor, lambda k=k: len(currents) > k, what=f"the current of sample {k}")
        expected.append(0.0 if k == 9 else pid.step(reference, contraction, t_ns))
    assert currents == expected
    assert all(0.4 < c < 0.6 for c in currents[3:9] + currents[10:])  # not clamped
    assert currents[6] < currents[5] - 0.1 and currents[9] == 0.0  # new kp at 6
    controller.stop()
    assert controller.text().count("contraction nan is not finite") == 1
