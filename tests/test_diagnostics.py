"""/diagnostics: every node's health as diagnostic_msgs/DiagnosticArray, read by a plain rclpy
subscriber of the test's own (``diagnostics_listener``: its own context, none of the package's
node classes), as rqt_robot_monitor or Foxglove would read it. (The foreign controller's
status, published by the rig, is tested in test_external.py.)"""

from __future__ import annotations

import json
import math
import time

import pytest
from processes import Command
from ros_harness import spin_until

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from diagnostics_listener import LEVELS, listener, of, values  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402


def test_a_rig_run_has_one_status_per_node_with_its_figures(ros, tmp_path):
    context, executor = ros
    node, statuses = listener(context)
    executor.add_node(node)
    bag = tmp_path / "bag"
    # fixed 1 ms steps: 8,000 steps, several seconds of run (two 1 Hz arrays at least)
    command = Command(tmp_path, "rig", "--frequency", "0.25", "--cycles", "2",
                      "--scheme", "fd", "--json", "--bag", str(bag))
    try:
        spin_until(executor, lambda: command.process.poll() is not None, timeout=120,
                   what="the rig run")
    finally:
        command.reap()
    assert command.process.returncode == 0, command.stderr()[-2000:]
    steps = json.loads(command.stdout())["steps"]
    assert steps == 8000
    plants = [s for s in statuses if s.name.endswith("/plant")]
    assert plants, [s.name for s in statuses]
    namespace = plants[0].hardware_id
    assert namespace.startswith("/sma_rig_")
    names = {s.name for s in statuses if s.hardware_id == namespace}
    assert names == {f"{namespace}/{n}" for n in ("plant", "controller", "reference",
                                                  "recorder")}
    ours = [s for s in statuses if s.hardware_id == namespace]
    assert all(s.level in LEVELS and s.message for s in ours)
    # a clean run: nothing to warn of (but a subscriber a whole history behind, which a
    # starved recorder can be under load: a WARN that names it)
    assert all(s.level == DiagnosticStatus.OK or (s.level == DiagnosticStatus.WARN
                                                  and s.message.endswith("history behind"))
               for s in ours), [s.message for s in ours if s.level != DiagnosticStatus.OK]

    plant = of(ours, f"{namespace}/plant")
    running = [values(s) for s in plant if values(s)["state"] == "running"]
    assert len(running) >= 2, [s.message for s in plant]
    progress = [int(v["step"]) for v in running]
    assert progress == sorted(progress) and progress[-1] > progress[0]
    assert all(v["steps"] == str(steps) and v["clamped currents"] == "0" for v in running)
    final = values(plant[-1])  # published when the run ended
    assert (final["state"], final["step"], final["steps"]) == ("done", str(steps), str(steps))
    assert plant[-1].message == f"done: run 1, {steps} steps"

    answered = [int(values(s)["answered"]) for s in of(ours, f"{namespace}/controller")]
    assert answered == sorted(answered) and answered[-1] <= steps + 1
    assert all(values(s)["replaced inputs"] == "0"
               for s in of(ours, f"{namespace}/controller"))
    reference = [values(s) for s in of(ours, f"{namespace}/reference")]
    assert all(v["samples"] == str(steps + 1) for v in reference)
    recorder = [values(s) for s in of(ours, f"{namespace}/recorder")]
    assert recorder and all(v["bag"] == str(bag) and v["run record"] == "true"
                            for v in recorder)
    written = [int(v["written clock"]) for v in recorder]
    assert written == sorted(written) and written[-1] <= steps + 1


def test_plant_warns_of_clamped_and_replaced_currents_and_fails_as_error(ros, start_node):
    context, executor = ros
    start_node("plant", {"timeout": 0.5})
    arrays: list[DiagnosticArray] = []
    node, statuses = listener(context, arrays)
    executor.add_node(node)
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    current = node.create_publisher(Float64, "/current", reliable)
    spin_until(executor, lambda: current.get_subscription_count() >= 1 and of(statuses, "/plant"),
               what="the plant")
    assert of(statuses, "/plant")[-1].level == DiagnosticStatus.OK
    for value in (5.0, -1.0, math.nan):  # limits [0, 1] A
        current.publish(Float64(data=value))

    def warned():
        last = of(statuses, "/plant")[-1]
        return (last.level == DiagnosticStatus.WARN
                and values(last)["non-finite currents (0 A used)"] == "1" and last)

    spin_until(executor, warned, timeout=30, what="a WARN")
    status = warned()
    assert values(status)["clamped currents"] == "2"
    assert "2 currents clamped to [0, 1] A" in status.message
    assert "1 non-finite currents replaced by 0 A" in status.message
    start = node.create_client(Trigger, "/plant/start")
    spin_until(executor, start.service_is_ready, what="the start service")
    future = start.call_async(Trigger.Request())
    spin_until(executor, future.done, what="start")
    # nobody answers step 0: the run fails after the 0.5 s timeout
    spin_until(executor, lambda: of(statuses, "/plant")[-1].level == DiagnosticStatus.ERROR,
               timeout=30, what="an ERROR")
    failed = of(statuses, "/plant")[-1]
    assert values(failed)["state"] == "failed" and "no current for step 0" in failed.message
    assert values(failed)["clamped currents"] == "0"  # counted per run
    # stamped by the plant's clock: the system clock (the time master uses no sim time)
    stamp = arrays[-1].header.stamp
    assert abs(time.time() - (stamp.sec + stamp.nanosec * 1e-9)) < 60


def test_realtime_plant_reports_its_period_statistics(ros, start_node):
    context, executor = ros
    start_node("plant", {"mode": "realtime", "dt": 0.01, "scheme": "fd", "reference": "step",
                         "duration": 0.5})
    node, statuses = listener(context)
    executor.add_node(node)
    start = node.create_client(Trigger, "/plant/start")
    spin_until(executor, lambda: start.service_is_ready() and of(statuses, "/plant"),
               what="the plant")
    future = start.call_async(Trigger.Request())
    spin_until(executor, future.done, what="start")
    spin_until(executor, lambda: values(of(statuses, "/plant")[-1])["state"] == "done",
               timeout=30, what="the end of the run")
    done = of(statuses, "/plant")[-1]
    figures = values(done)
    steps, missed = int(figures["steps"]), int(figures["missed deadlines"])
    # every 10 ms deadline of the run was stepped or counted missed
    assert abs(steps + missed - float(figures["wall time (s)"]) * 100) <= 1
    assert float(figures["sim time (s)"]) >= 0.5
    for name in ("period error", "lateness"):
        p50, p99, most = (float(figures[f"{name} {p} (ms)"]) for p in ("p50", "p99", "max"))
        assert p50 <= p99 <= most
    # no controller: no sample was answered, which is a WARN, and no latency was measured
    assert figures["answered"] == "0" and "answer latency p50 (ms)" not in figures
    assert done.level == DiagnosticStatus.WARN
    assert f"{steps} samples not answered before the next step" in done.message
