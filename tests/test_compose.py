"""The composed rig: plant, controller, reference and recorder as nodes of one process on one
executor give the very run of the in-process core (and of the node processes)."""

import json

import pytest
from commands import sma_rig
from test_rig import CONFIG, assert_same_run

from sma_nodes.bags.evaluate import evaluate_bag
from sma_nodes.core import Gains, RunConfig, Scheme, Step, simulate
from sma_nodes.errors import ParameterError, SmaError
from sma_nodes.ros.compose import ComposedRig
from sma_nodes.ros.runs import run_graph


@pytest.mark.quick
def test_composed_runs_equal_the_core_and_take_new_gains(domain, tmp_path):
    """Two runs on one composed rig (the second with other gains, recorded to a bag): each
    equals the in-process core to 1e-12, and the bag's cost equals it too."""
    with ComposedRig(CONFIG) as rig:
        assert rig.processes == {}
        assert set(rig.components) == set(rig.nodes) == {"plant", "controller", "reference"}
        assert all(node.context is rig.context for node in rig.components.values())
        assert_same_run(rig.run(), CONFIG)
        other = Gains(5.3877, 4.577, 5.1752)
        second = rig.run(other, bag=tmp_path / "second")
        assert_same_run(second, CONFIG.with_gains(other))
        assert rig.components["controller"].param("kp") == other.kp  # set through its service
    local = simulate(CONFIG.with_gains(other))
    assert evaluate_bag(tmp_path / "second").costs.j1 == pytest.approx(local.costs.j1,
                                                                         rel=1e-12)


def _messages(bag) -> dict[str, list[tuple[int, bytes]]]:
    """Per topic (the namespace dropped), every message's log time and bytes, as ``rosbags``
    (not our reader) reads them."""
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        out: dict[str, list[tuple[int, bytes]]] = {}
        for connection, t_ns, raw in reader.messages():
            topic = "/".join(connection.topic.split("/")[2:]) or connection.topic
            out.setdefault(topic, []).append((t_ns, bytes(raw)))
    return out


def test_the_composed_recorder_takes_in_process_what_the_process_rig_records(domain,
                                                                           tmp_path):
    """The composed rig's recorder takes the components' messages in process (no DDS reader,
    ``RigNode.tap``): its bag holds, topic by topic, the very messages (log time and bytes)
    that a process rig's recorder receives through DDS; and the components still publish
    every topic for other readers (a plain rclpy subscription counts them)."""
    import rclpy
    from std_msgs.msg import Float64

    from sma_nodes.nodes.base import DATA_QOS, rig_subscriptions

    with ComposedRig(CONFIG) as rig:
        outside = rclpy.create_node("outside", namespace=rig.namespace, context=rig.context)
        seen = []
        reader = outside.create_subscription(Float64, "wire/temperature", seen.append,
                                             DATA_QOS)
        rig.client.executor.add_node(outside)
        writer = next(p for p in rig.components["plant"].publishers
                      if p.topic_name == reader.topic_name)
        rig.client.spin(lambda: writer.get_subscription_count() >= 1
                        and reader.get_publisher_count() >= 1, "the outside reader", 30.0)
        result = rig.run(bag=tmp_path / "composed")
        assert rig.client.recorder.in_process and rig_subscriptions(rig.client.recorder) == []
        rig.client.spin(lambda: len(seen) == result.steps + 1, "the outside reader", 30.0)
        rig.client.executor.remove_node(outside)
        outside.destroy_node()
    run_graph(CONFIG, bag=tmp_path / "processes")
    composed, processes = _messages(tmp_path / "composed"), _messages(tmp_path / "processes")
    assert set(composed) == set(processes) and len(composed) == 8
    for topic, messages in processes.items():
        assert composed[topic] == messages, topic
    assert len(composed["clock"]) == result.steps + 1


def test_composed_step_reference_with_rk4(domain):
    config = RunConfig(Step(2.0), Gains(4.5228, 0.094519, 0.0013198), Scheme("rk4"))
    assert_same_run(run_graph(config, compose=True), config)


def test_a_composed_run_is_refused_to_attach():
    with pytest.raises(SmaError, match="attach"):
        run_graph(CONFIG, compose=True, attach="/rig1")
    with pytest.raises(ParameterError, match="executor"):
        ComposedRig(CONFIG, executor="threads")


def test_cli_rig_compose_prints_the_costs_of_the_core(domain, tmp_path):
    out = sma_rig("rig", "--frequency", "0.25", "--cycles", "1", "--compose", "--json",
                  "--bag", str(tmp_path / "run"), timeout=300)
    summary = json.loads(out.stdout)
    local = simulate(CONFIG)
    assert summary["j1"] == pytest.approx(local.costs.j1, rel=1e-12)
    assert evaluate_bag(tmp_path / "run").costs.j1 == pytest.approx(local.costs.j1, rel=1e-12)


def test_optimiser_graph_backend_on_a_composed_rig_finds_the_in_process_optimum(domain,
                                                                                 tmp_path):
    from test_optimiser_backends import CONFIG as SHORT
    from test_optimiser_backends import THESIS

    from sma_nodes.app.optimise import OptimiseSettings, run_optimisation

    common = {"cost": "j1", "starts": 1, "seed": 3, "given": [THESIS], "max_evaluations": 6}
    local = run_optimisation(SHORT, OptimiseSettings(**common, workers=1))
    composed = run_optimisation(SHORT, OptimiseSettings(**common, backend="graph",
                                                        compose=True, bag_dir=str(tmp_path)))
    assert (composed.x.tolist(), composed.cost, composed.evaluations) == (
        local.x.tolist(), local.cost, local.evaluations)
    assert len(sorted(tmp_path.glob("optimise_*/evaluation_*"))) == composed.evaluations


def test_a_composed_realtime_recorder_takes_every_sample_in_time_order(domain, tmp_path):
    """In real time the composed recorder reads through DDS (the plant publishes from its
    timing thread): every sample the plant sent (``steps``, the sample 0 as well) is in the
    bag once, with the controller's answers and the flowing current, and the receipt times
    come in order in the file."""
    from sma_nodes.core import Scheme

    config = RunConfig(Step(1.0), Gains(7.9383, 4.4434, 2.0528), Scheme("fd", dt=1e-3))
    with ComposedRig(config, mode="realtime", timeout=30.0) as rig:
        stats = rig.run_realtime(bag=tmp_path / "run")["realtime"]
        assert not rig.client.recorder.in_process
    messages = _messages(tmp_path / "run")
    assert len(messages["contraction"]) == len(messages["wire/contraction"]) == (
        stats["steps"] + 1)
    assert len(messages["wire/current"]) == stats["steps"]
    assert len(messages["current"]) >= stats["answered"]
    from mcap.reader import make_reader

    with open(next((tmp_path / "run").glob("*.mcap")), "rb") as file:  # in the file's order
        times = [m.log_time for _, _, m in make_reader(file).iter_messages(
            log_time_order=False)]
    assert len(times) == sum(map(len, messages.values())) and times == sorted(times)
