"""The optimiser's two backends agree; a journal resumes; the optimiser node drives a rig."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from processes import wait_for
from ros_harness import spin_until

from sma_nodes.app.optimise import OptimiseSettings, run_optimisation
from sma_nodes.bags.evaluate import evaluate_bag
from sma_nodes.core import Gains, RunConfig, SquareWave
from sma_nodes.errors import SmaError

CONFIG = RunConfig(SquareWave(0.5, 1), Gains(0.0, 0.0, 0.0))
GRAPH = RunConfig(SquareWave(1.0, 1), Gains(0.0, 0.0, 0.0))  # through the graph: 550 steps
THESIS = (1.1477, 0.4265, 1.346)
LONG_LEASE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="long_lease" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseDuration><sec>600</sec></leaseDuration>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


def test_graph_and_inproc_backends_give_the_same_optimum(domain, tmp_path):
    common = {"cost": "j1", "starts": 2, "seed": 3, "given": [THESIS], "max_evaluations": 8}
    local = run_optimisation(GRAPH, OptimiseSettings(**common, workers=1))
    graph = run_optimisation(GRAPH, OptimiseSettings(**common, backend="graph",
                                                      bag_dir=str(tmp_path)))
    assert (list(graph.x), graph.cost, graph.evaluations) == (list(local.x), local.cost,
                                                              local.evaluations)
    bags = sorted(tmp_path.glob("optimise_*/evaluation_*"))
    assert len(bags) == graph.evaluations  # every evaluation is a recorded run
    costs = [evaluate_bag(b).costs.j1 for b in bags]
    assert min(costs) == graph.cost


def test_interrupted_optimisation_resumes_from_its_journal(tmp_path):
    settings = OptimiseSettings(cost="j2", starts=2, seed=5, max_evaluations=30,
                                journal=str(tmp_path / "journal.jsonl"))
    uninterrupted = run_optimisation(CONFIG, OptimiseSettings(cost="j2", starts=2, seed=5,
                                                              max_evaluations=30, workers=1))

    def stop_after_25(progress):
        if progress["evaluations"] > 25:
            raise SmaError("interrupted")

    with pytest.raises(SmaError, match="interrupted"):
        run_optimisation(CONFIG, settings, on_update=stop_after_25)
    resumed = run_optimisation(CONFIG, settings)
    assert resumed.reused == 26  # the 26th had finished (and was journaled) when it stopped
    assert (list(resumed.x), resumed.cost) == (list(uninterrupted.x), uninterrupted.cost)
    other = OptimiseSettings(cost="j1", starts=2, seed=5, journal=settings.journal)
    with pytest.raises(SmaError, match="another optimisation"):
        run_optimisation(CONFIG, other)


@pytest.mark.parametrize("method", ["differential-evolution", "cma", "tpe"])
def test_an_interrupted_global_search_resumes_from_its_journal(tmp_path, method):
    common = {"cost": "j1", "seed": 7, "method": method, "max_evaluations": 70,
              "given": [THESIS]}
    uninterrupted = run_optimisation(CONFIG, OptimiseSettings(**common, workers=1))
    settings = OptimiseSettings(**common, journal=str(tmp_path / "journal.jsonl"))

    def stop_after_40(progress):
        if progress["evaluations"] > 40:
            raise SmaError("interrupted")

    with pytest.raises(SmaError, match="interrupted"):
        run_optimisation(CONFIG, settings, on_update=stop_after_40)
    resumed = run_optimisation(CONFIG, settings)
    assert resumed.reused >= 41 and resumed.evaluations == uninterrupted.evaluations
    assert (resumed.x.tolist(), resumed.cost) == (uninterrupted.x.tolist(), uninterrupted.cost)
    other = OptimiseSettings(**{**common, "seed": 8}, journal=settings.journal)
    with pytest.raises(SmaError, match="another optimisation"):
        run_optimisation(CONFIG, other)


@pytest.fixture
def listener(domain, tmp_path):
    """Start ``tests/latched_listener.py`` (a foreign subscriber, plain rclpy) on some topics:
    returns its process and the file it prints to; killed at the end, even when stopped."""
    started = []
    # a stopped process sends no discovery announcements, and a participant is dropped when its
    # lease (Fast DDS: 20 s) runs out: the listener's is made longer than the whole test
    lease = tmp_path / "lease.xml"
    lease.write_text(LONG_LEASE)

    def start(*topics: str):
        heard = tmp_path / f"listener_{len(started)}.out"
        with open(heard, "wb") as out:
            started.append(subprocess.Popen(
                [sys.executable, Path(__file__).with_name("latched_listener.py"), *topics],
                stdout=out, stdin=subprocess.DEVNULL,
                # UDP only, as every process this module kills (conftest: this profile
                # replaces the tests' own, which sets the transports)
                env={**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": str(lease),
                     "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}))
        return started[-1], heard

    yield start
    for process in started:
        process.kill()
        process.wait(timeout=30)


def heard_on(heard: Path, topic: str) -> list:
    """The messages (JSON) the listener printed for ``topic``."""
    return [json.loads(line.split(" ", 1)[1]) for line in heard.read_text().splitlines()
            if line.startswith(f"{topic} ")]


def stop_once_it_hears(process, heard: Path, topics: list[str], wait) -> None:
    """SIGSTOP the listener once it has seen the result's publisher and a progress message."""
    wait(lambda: f"matched {topics[1]}" in heard.read_text() and heard_on(heard, topics[0]))
    os.kill(process.pid, signal.SIGSTOP)


def test_optimiser_node_drives_a_rig_started_separately(ros, start_node, listener, tmp_path):
    """... and exits only once its result is acknowledged: a foreign subscriber stopped
    (SIGSTOP) before the result keeps it waiting, and gets the result when it goes on."""
    from rclpy.node import Node
    from std_msgs.msg import String

    from sma_nodes.nodes.base import STATUS_QOS

    context, executor = ros
    run = {"frequency": 1.0, "cycles": 1}
    namespace = "/lab_rig"
    topics = [f"{namespace}/optimiser/progress", f"{namespace}/optimiser/result"]
    process, heard = listener(*topics)
    start_node("plant", run, namespace=namespace)
    start_node("controller", {"use_sim_time": True}, namespace=namespace)
    start_node("reference", {**run, "use_sim_time": True}, namespace=namespace)
    optimiser = start_node("optimiser", {**run, "backend": "graph",
                                         "rig_namespace": namespace, "starts": 1,
                                         "method": "nelder-mead",
                                         "start": list(THESIS), "max_evaluations": 6,
                                         "bag_dir": str(tmp_path / "bags")},
                           namespace=namespace)
    node = Node("probe", context=context)
    executor.add_node(node)
    results, progress = [], []
    node.create_subscription(String, topics[1],
                             lambda m: results.append(json.loads(m.data)), STATUS_QOS)
    node.create_subscription(String, topics[0],
                             lambda m: progress.append(json.loads(m.data)), STATUS_QOS)
    stop_once_it_hears(process, heard, topics, lambda condition: spin_until(
        executor, condition, timeout=240, what="the listener's first progress"))
    spin_until(executor, lambda: results and "waiting up to" in optimiser.text(),
               timeout=240, what="the optimiser's result and its wait for the listener")
    assert optimiser.process.poll() is None, "exited with its result unacknowledged"
    os.kill(process.pid, signal.SIGCONT)
    assert optimiser.process.wait(timeout=30) == 0
    assert "not acknowledged" not in optimiser.text()
    # acknowledged on receipt, printed when the listener next spins
    assert wait_for(lambda: heard_on(heard, topics[1]), 30, "the listener's result") == results
    local = run_optimisation(GRAPH, OptimiseSettings(cost="j1", starts=1, given=[THESIS],
                                                      max_evaluations=6, workers=1))
    assert results[0]["controller"] == "pid"
    assert [results[0]["kp"], results[0]["ki"], results[0]["kd"]] == list(local.x)
    assert results[0]["cost"] == local.cost and progress
    assert results[0]["method"] == "nelder-mead"


def test_a_signal_ends_the_optimisers_wait_for_acknowledgement(start_node, listener):
    namespace = "/signalled"
    topics = [f"{namespace}/optimiser/progress", f"{namespace}/optimiser/result"]
    process, heard = listener(*topics)
    optimiser = start_node("optimiser", {"backend": "inproc", "frequency": 0.1, "cycles": 5,
                                         "starts": 8, "max_evaluations": 2000},
                           namespace=namespace)
    stop_once_it_hears(process, heard, topics,
                       lambda condition: wait_for(condition, 240, "the listener's first progress"))
    wait_for(lambda: "waiting up to" in optimiser.text(), 240, "the optimiser's wait")
    optimiser.process.send_signal(signal.SIGTERM)
    assert optimiser.process.wait(timeout=20) == 143  # 128 + SIGTERM, well before the 30 s
