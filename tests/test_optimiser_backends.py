"""The optimiser's two backends agree; a journal resumes; the optimiser node drives a rig."""

import json

import pytest
from ros_harness import spin_until

from sma_nodes.bag import evaluate_bag
from sma_nodes.core import Gains, RunConfig, SquareWave
from sma_nodes.errors import SmaError
from sma_nodes.optimiser import OptimiseSettings, run_optimisation

CONFIG = RunConfig(SquareWave(0.5, 1), Gains(0.0, 0.0, 0.0))
THESIS = (1.1477, 0.4265, 1.346)


def test_graph_and_inproc_backends_give_the_same_optimum(domain, tmp_path):
    common = {"cost": "j1", "starts": 2, "seed": 3, "given": [THESIS], "max_evaluations": 8}
    local = run_optimisation(CONFIG, OptimiseSettings(**common, workers=1))
    graph = run_optimisation(CONFIG, OptimiseSettings(**common, backend="graph",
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


def test_optimiser_node_drives_a_rig_started_separately(ros, start_node):
    from rclpy.node import Node
    from std_msgs.msg import String

    from sma_nodes.nodes.base import STATUS_QOS

    context, executor = ros
    run = {"frequency": 0.5, "cycles": 1}
    namespace = "/lab_rig"
    start_node("plant", run, namespace=namespace)
    start_node("controller", {"use_sim_time": True}, namespace=namespace)
    start_node("reference", {**run, "use_sim_time": True}, namespace=namespace)
    optimiser = start_node("optimiser", {**run, "backend": "graph", "rig_namespace": namespace,
                                         "starts": 1, "start": list(THESIS),
                                         "max_evaluations": 6, "bag_dir": "/tmp/sma_opt_test"},
                           namespace=namespace)
    node = Node("probe", context=context)
    executor.add_node(node)
    results, progress = [], []
    node.create_subscription(String, f"{namespace}/optimiser/result",
                             lambda m: results.append(json.loads(m.data)), STATUS_QOS)
    node.create_subscription(String, f"{namespace}/optimiser/progress",
                             lambda m: progress.append(json.loads(m.data)), STATUS_QOS)
    spin_until(executor, lambda: results, timeout=300, what="the optimiser's result")
    assert optimiser.process.wait(timeout=30) == 0
    local = run_optimisation(CONFIG, OptimiseSettings(cost="j1", starts=1, given=[THESIS],
                                                      max_evaluations=6, workers=1))
    assert results[0]["controller"] == "pid"
    assert [results[0]["kp"], results[0]["ki"], results[0]["kd"]] == list(local.x)
    assert results[0]["cost"] == local.cost and progress
    assert results[0]["method"] == "nelder-mead"
