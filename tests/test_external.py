"""Foreign controllers: a PID written outside the project (tests/external_pid.py, plain rclpy,
no sma_nodes import) is scored and tuned by ``sma-rig ... --controller external`` through the
lockstep contract alone, equal to the project's in-process PID; every contract violation gives
one line, status 2, and leaves no process of the rig running."""

import ast
import itertools
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from commands import one_line_error, sma_rig
from ros_harness import spin_until

from sma_nodes.bags.reader import read_bag
from sma_nodes.cli.options import tune_dimension
from sma_nodes.core import Gains, RunConfig, Scheme, SquareWave, simulate
from sma_nodes.core.optimise import optimise
from sma_nodes.core.simulate import RunCost, agreement_floor
from sma_nodes.core.space import Dimension, SearchSpace
from sma_nodes.errors import ParameterError

SCRIPT = Path(__file__).with_name("external_pid.py")
GAINS = Gains(1.1477, 0.4265, 1.346)
RUN = ["--frequency", "0.25", "--cycles", "1"]
FAST = [*RUN, "--scheme", "fd", "--dt", "0.02"]  # 200 steps a run
FAST_SCHEME = Scheme("fd", dt=0.02)
_names = itertools.count()


@pytest.fixture
def namespace(domain):
    return f"/ext_{os.getpid()}_{next(_names)}"


@pytest.fixture
def foreign(ros, namespace, tmp_path):
    """Start the foreign PID under the test's namespace, as a user would (its own
    interpreter, no sma_nodes on its path), and wait until the graph shows it (a loaded
    machine takes seconds to start a Python process); stopped at the end of the test."""
    from rclpy.node import Node

    context, executor = ros
    probe = Node("probe", context=context)
    executor.add_node(probe)
    started = []

    def start(*flags: str, **parameters) -> subprocess.Popen:
        command = [sys.executable, str(SCRIPT), *flags, "--ros-args", "-r",
                   f"__ns:={namespace}", "-r", f"/clock:={namespace}/clock"]
        for key, value in parameters.items():
            command += ["-p", f"{key}:={value}"]
        log = open(tmp_path / f"external_pid_{len(started)}.log", "wb")  # noqa: SIM115
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, env=env)
        started.append((process, log))

        def up() -> bool:
            assert process.poll() is None, Path(log.name).read_text()
            return ("pid", namespace) in probe.get_node_names_and_namespaces()

        spin_until(executor, up, timeout=120, what=f"{namespace}/pid to appear")
        return process

    yield start
    for process, log in started:
        stop(process)
        log.close()


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def processes_under(namespace: str) -> list[str]:
    """Command lines of every process on the machine started under ``namespace``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                argv = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:  # gone meanwhile
                continue
            if f"__ns:={namespace}".encode() in argv:
                found.append(b" ".join(argv).decode(errors="replace"))
    return found


def gains_parameters(gains: Gains) -> dict:
    return {"kp": repr(gains.kp), "ki": repr(gains.ki), "kd": repr(gains.kd)}


def test_the_foreign_controller_is_written_without_the_project():
    tree = ast.parse(SCRIPT.read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree)
                if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module}
    assert "rclpy" in imported and "sma_nodes" not in imported


@pytest.mark.quick
def test_a_foreign_pid_scores_as_the_in_process_pid_live_and_from_its_bag(foreign, namespace,
                                                                           tmp_path):
    foreign(**gains_parameters(GAINS))
    bag = tmp_path / "run"
    out = sma_rig("rig", "--controller", "external", "--namespace", namespace, *RUN,
                  "--bag", str(bag), "--json", "--timeout", "30")
    live = json.loads(out.stdout)
    local = simulate(RunConfig(SquareWave(0.25, 1), GAINS)).summary()
    offline = json.loads(sma_rig("evaluate", str(bag), "--json").stdout)
    for key in ("j1", "j1_normalized", "j2", "j2_normalized", "j3", "j3_normalized"):
        assert live[key] == pytest.approx(local[key], rel=1e-9, abs=1e-12), key
        assert offline[key] == pytest.approx(local[key], rel=1e-9, abs=1e-12), key
    assert live["steps"] == local["steps"] and "gains" not in live
    controller = live["controller"]
    assert controller["node"] == f"{namespace}/pid"
    assert controller["violations"] == [] and controller["clamped"] == 0
    assert controller["samples"] == controller["answers"] == local["steps"] + 1
    assert 0 < controller["latency_s"]["p50"] <= controller["latency_s"]["p99"]
    assert controller["parameters"] == {"kp": GAINS.kp, "ki": GAINS.ki, "kd": GAINS.kd,
                                        "current_min": 0.0, "current_max": 1.0}
    recorded = read_bag(bag)
    assert json.loads(recorded.metadata["sma_nodes.controller"]["report"]) == controller
    config = recorded.run_config()
    assert config["controller"] == {"name": "external", "node": f"{namespace}/pid",
                                    "parameters": controller["parameters"]}
    assert processes_under(namespace) != []  # the user's controller is left alone ...
    assert all(str(SCRIPT) in p for p in processes_under(namespace))  # ... and only it


def test_a_foreign_controller_meets_the_imperfect_bench_and_sees_only_its_sensors(
        foreign, namespace, tmp_path):
    """Issue 27, item 5: the plant's sensors and driver stand between any controller and the
    wire; the foreign PID's answers are the PID of what the sensors gave, not of the wire."""
    from sma_nodes.core.bench import Actuator, BenchSetup, Sensors
    from sma_nodes.core.model import Controller

    foreign(**gains_parameters(GAINS))
    bag = tmp_path / "bench"
    bench = ["--sensor-noise", "0.05", "--sensor-quantum", "0.01", "--current-delay", "2",
             "--temperature-noise", "0.5", "--noise-seed", "5"]
    live = json.loads(sma_rig("rig", "--controller", "external", "--namespace", namespace,
                              *RUN, *bench, "--bag", str(bag), "--json", "--timeout",
                              "30").stdout)
    setup = BenchSetup(Sensors(noise=0.05, quantum=0.01, t_noise=0.5, seed=5),
                       Actuator(delay=2))
    local = simulate(RunConfig(SquareWave(0.25, 1), GAINS, bench=setup)).summary()
    offline = json.loads(sma_rig("evaluate", str(bag), "--json").stdout)
    for key in ("j1", "j2", "j3"):
        assert live[key] == pytest.approx(local[key], rel=1e-9, abs=1e-12), key
        assert offline[key] == pytest.approx(local[key], rel=1e-9, abs=1e-12), key
    recorded = read_bag(bag)
    t = recorded.find("reference").times()  # grid stamps: the sim time of each sample
    r = recorded.find("reference").values()
    seen = recorded.find("contraction").values()
    true = recorded.find("wire/contraction").values()
    answered = recorded.find("current").values()
    assert (seen - true).std() > 0.04  # the sensors are not the wire
    ours, on_the_wire = Controller(GAINS), Controller(GAINS)
    mine = [ours.step(a, b, int(c)) for a, b, c in zip(r, seen, t, strict=True)]
    ideal = [on_the_wire.step(a, b, int(c)) for a, b, c in zip(r, true, t, strict=True)]
    np.testing.assert_allclose(answered, mine, rtol=0, atol=1e-9)
    assert np.abs(answered - np.array(ideal)).max() > 0.1
    flowing = recorded.find("wire/current").values()
    assert np.array_equal(flowing[2:], answered[:-2]) and (flowing[:2] == 0.0).all()


def test_the_rig_sets_the_foreign_parameters_and_each_run_equals_the_core(foreign, namespace,
                                                                         ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    from diagnostics_listener import listener, of, values

    from sma_nodes.ros.external import ExternalRig

    context, executor = ros
    diagnostics, statuses = listener(context)
    executor.add_node(diagnostics)
    foreign()
    config = RunConfig(SquareWave(0.25, 1), GAINS, FAST_SCHEME)
    with ExternalRig(config, namespace, timeout=30) as rig:
        for gains in (GAINS, Gains(5.3877, 4.577, 5.1752)):  # a fresh PID state each run
            graph = rig.run({"kp": gains.kp, "ki": gains.ki, "kd": gains.kd})
            local = simulate(config.with_gains(gains), keep_trajectory=True)
            for name in ("t_ns", "reference", "contraction", "temperature", "current"):
                np.testing.assert_allclose(getattr(graph.trajectory, name),
                                           getattr(local.trajectory, name), rtol=0, atol=1e-12)
            assert graph.controller["parameters"]["kd"] == gains.kd
        space = SearchSpace((Dimension("kq", 0.0, 1.0),))
        with pytest.raises(ParameterError, match=r"declares no such parameter .*kp"):
            rig.check_tunable(space)
        with pytest.raises(ParameterError, match="declares it as string, not a double"):
            rig.check_tunable(SearchSpace((Dimension("fault", 0.0, 1.0),)))
        with pytest.raises(ParameterError, match=r"allows kp in \[0, 1e\+06\] only"):
            rig.check_tunable(SearchSpace((Dimension("kp", 0.0, 2e6),)))
    # the rig reported the foreign node on /diagnostics, under its name: the second run's end
    samples = str(len(config.scheme.grid(config.reference)[0]))

    def reported():
        mine = of(statuses, f"{namespace}/pid")
        return mine and "answer latency p50 (ms)" in values(mine[-1]) and mine[-1]

    spin_until(executor, reported, timeout=30, what="the foreign node's diagnostics")
    status = reported()
    figures = values(status)
    assert status.level == DiagnosticStatus.OK and status.hardware_id == namespace
    assert (figures["samples"], figures["answers"]) == (samples, samples)
    assert status.message == f"contract kept: {samples} answers to {samples} samples"
    assert figures["violations"] == "0" and figures["clamped answers"] == "0"
    assert figures["checked by"] == f"{namespace}/contract_monitor"
    assert 0 < float(figures["answer latency p50 (ms)"]) <= float(
        figures["answer latency max (ms)"])


def test_a_controller_without_parameter_services_runs_all_the_same(foreign, namespace):
    gains = Gains(2.0, 0.5, 0.0)
    foreign("--no-parameter-services", **gains_parameters(gains))
    out = sma_rig("rig", "--controller", "external", "--namespace", namespace, *FAST, "--json",
                  "--timeout", "30")
    live = json.loads(out.stdout)
    local = simulate(RunConfig(SquareWave(0.25, 1), gains, FAST_SCHEME)).costs
    assert live["j1"] == pytest.approx(local.j1, rel=1e-9)
    assert live["controller"]["parameters"] is None
    assert live["controller"]["violations"] == []


PID_START = (0.14, 0.0, 0.0)
PID_CONFIG = RunConfig(SquareWave(0.25, 1), Gains(0.0, 0.0, 0.0), FAST_SCHEME)


def tune_foreign_pid(namespace, tmp_path, *options: str) -> dict:
    """``optimise`` of the foreign PID's kp, ki, kd through the graph from ``PID_START``."""
    out = sma_rig("optimise", "--backend", "graph", "--controller", "external",
                  "--namespace", namespace, "--tune", "kp:0:1000", "--tune", "ki:0:1000",
                  "--tune", "kd:0:1000", "--start", ",".join(map(str, PID_START)),
                  "--starts", "1", *options, *FAST, "--bag-dir", str(tmp_path), "--json",
                  "--timeout", "30", timeout=600)
    return json.loads(out.stdout)


def test_optimise_tunes_the_foreign_pid_to_the_in_process_optimum(foreign, namespace,
                                                                  tmp_path):
    foreign()
    graph = tune_foreign_pid(namespace, tmp_path, "--method", "nelder-mead")
    local = optimise(RunCost(PID_CONFIG, "j1"), PID_CONFIG.space(),  # the project's PID
                     [np.array(PID_START)])
    assert local.starts[0].converged and graph["starts"][0]["converged"]
    assert graph["evaluations"] == local.evaluations
    assert graph["parameters"] == pytest.approx(
        dict(zip(("kp", "ki", "kd"), local.x.tolist())), rel=1e-9, abs=1e-12)
    assert graph["cost"] == pytest.approx(local.cost, rel=1e-9)
    assert graph["controller"]["node"] == f"{namespace}/pid"
    assert len(list(tmp_path.glob("optimise_*/evaluation_*"))) == local.evaluations


def test_auto_through_the_graph_is_lean_and_equals_lean_auto_in_process(foreign, namespace,
                                                                       tmp_path):
    """The default method through the graph is ``auto`` with short searches (issue 26 item 5:
    runs there cost seconds): the foreign PID's tuning is the in-process lean search of the
    project's PID, evaluation for evaluation, and says so (``lean``)."""
    foreign()
    graph = tune_foreign_pid(namespace, tmp_path, "--max-evaluations", "30")
    # --tune NAME:0:1000 is a linear axis (the PID's own space is log0): the same space here
    space = SearchSpace(tuple(tune_dimension(f"{name}:0:1000") for name in ("kp", "ki", "kd")))
    local = optimise(RunCost(PID_CONFIG, "j1"), space, [np.array(PID_START)], method="auto",
                     max_evaluations=30, seed=1, lean=True,
                     floor=agreement_floor(PID_CONFIG, "j1"))
    assert graph["method"] == "auto" and graph["lean"] is True
    assert graph["evaluations"] == local.evaluations <= 30
    assert graph["agreement"] == local.agreement
    assert graph["parameters"] == pytest.approx(
        dict(zip(("kp", "ki", "kd"), local.x.tolist())), rel=1e-9, abs=1e-12)
    assert graph["cost"] == pytest.approx(local.cost, rel=1e-9)


@pytest.mark.parametrize(("fault", "message"), [
    ("silent", "/pid did not answer sample 5 (t = 0.100 s) within 8 s"),
    ("twice", "/pid sent 202 answers to 201 samples: a sample was answered twice"),
    ("nonfinite", "/pid answered sample 5 (t = 0.100 s) with nan"),
])
def test_a_contract_violation_names_the_sample_and_leaves_nothing_running(
        foreign, namespace, tmp_path, fault, message):
    # gains that keep the current off its limit around sample 5, so that every genuine answer
    # differs from the one before it and the duplicate is named by its bit-equal repeat
    process = foreign(fault=fault, fault_sample=5, **gains_parameters(Gains(0.05, 0.05, 0.0)))
    bag = tmp_path / "run"
    # the silent case waits out its timeout, 8 s (the others answer within it, or never wait);
    # it also bounds finding the controller, which a loaded machine may see 3 s late
    timeout = "8" if fault == "silent" else "15"
    result = sma_rig("rig", "--controller", "external", "--namespace", namespace, *FAST,
                     "--bag", str(bag), "--json", "--timeout", timeout, ok=False)
    one_line_error(result, message)
    if fault == "twice":  # named from outside: the duplicated sample 5 when the controller's
        # two sends came before the plant's next sample (nearly always); never an earlier one
        named = re.search(r"first outnumbered the samples at sample (\d+) \(t = ", result.stderr)
        assert named and int(named.group(1)) >= 5, result.stderr
    stop(process)
    assert processes_under(namespace) == []
    report = json.loads(read_bag(bag, allow_truncated=True).metadata[
        "sma_nodes.controller"]["report"])
    assert [message in v for v in report["violations"]] == [True]


def test_a_contract_violation_is_an_error_on_diagnostics(foreign, namespace, ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    from diagnostics_listener import listener, of, values

    from sma_nodes.ros.external import ContractViolation, ExternalRig

    context, executor = ros
    diagnostics, statuses = listener(context)
    executor.add_node(diagnostics)
    foreign(fault="nonfinite", fault_sample=5, **gains_parameters(Gains(0.05, 0.05, 0.0)))
    config = RunConfig(SquareWave(0.25, 1), GAINS, FAST_SCHEME)
    with pytest.raises(ContractViolation, match="with nan"), ExternalRig(
            config, namespace, timeout=15) as rig:
        rig.run()
    spin_until(executor, lambda: any(s.level == DiagnosticStatus.ERROR
                                     for s in of(statuses, f"{namespace}/pid")),
               timeout=30, what="an ERROR for the foreign node")
    error = next(s for s in of(statuses, f"{namespace}/pid")
                 if s.level == DiagnosticStatus.ERROR)
    assert "answered sample 5 (t = 0.100 s) with nan" in error.message
    assert values(error)["violations"] == "1"
    assert values(error)["violation"] == error.message


def test_a_controller_that_never_appears_is_named_and_nothing_is_left_running(namespace):
    result = sma_rig("rig", "--controller", "external", "--namespace", namespace, *FAST,
                     "--timeout", "2", ok=False)
    one_line_error(result, f"no controller appeared within 2 s: waited for a node that "
                   f"publishes {namespace}/current and subscribes {namespace}/contraction")
    assert processes_under(namespace) == []


@pytest.mark.parametrize(("args", "message"), [
    (["optimise", "--controller", "external", "--backend", "graph"], "--tune NAME:LOW:HIGH"),
    (["optimise", "--tune", "kp:0:1"], "--tune kp:0:1: tunes a foreign controller's parameters"),
    (["optimise", "--controller", "external", "--backend", "graph", "--tune", "kp:0"],
     "--tune 'kp:0': expected NAME:LOW:HIGH"),
    (["optimise", "--controller", "external", "--backend", "graph", "--tune", "kp:1:0"],
     "kp.high = 0.0: must be finite and > low = 1"),
    (["optimise", "--controller", "external", "--tune", "kp:0:1"], "add --backend graph"),
    (["rig", "--namespace", "/a"], "add --controller external"),
    (["rig", "--controller", "external", "--namespace", "rig"], "namespace = 'rig'"),
])
def test_bad_external_options_give_one_line(args, message):
    one_line_error(sma_rig(*args, ok=False), message)



def test_an_existing_csv_is_refused_before_a_foreign_run_starts(namespace, tmp_path):
    """No controller is running: the refusal of --csv must come first, before any node starts
    or the bag folder is made (otherwise the run would wait for the controller and fail)."""
    existing = tmp_path / "run.csv"
    existing.write_text("t,r,y,T,i\n")
    bag = tmp_path / "bag"
    one_line_error(sma_rig("rig", "--controller", "external", "--namespace", namespace, *RUN,
                           "--bag", str(bag), "--csv", str(existing), ok=False), "--csv")
    assert existing.read_text() == "t,r,y,T,i\n" and not bag.exists()
