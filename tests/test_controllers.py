"""Controller plug-ins: the registry, sliding-mode and inverse-pid against their definitions,
every controller through the graph equal to the core, and a controller from a test module
(one file plus its registry line) in process, through the graph, in the optimiser and study."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from commands import one_line_error, sma_rig

from sma_nodes.core import RunConfig, Scheme, SquareWave, Step, controllers, simulate
from sma_nodes.core.controllers.inverse_pid import InversePidParams
from sma_nodes.core.controllers.pid_2dof import Pid2DofParams
from sma_nodes.core.controllers.sliding_mode import SlidingModeParams
from sma_nodes.core.params import FodSurface, Wire

TESTS = Path(__file__).resolve().parent


def test_registry_lists_the_built_in_controllers_with_their_search_spaces():
    assert {"pid", "sliding-mode", "inverse-pid", "pid-2dof"} <= set(controllers.names())
    pid = controllers.get("pid").space()
    assert pid.names == ("kp", "ki", "kd")
    assert [(d.low, d.high, d.scale, d.starts_high, d.floor) for d in pid.dimensions] == [
        (0.0, 1000.0, "log0", 20.0, 1e-3), (0.0, 1000.0, "log0", 12.0, 1e-3),
        (0.0, 1000.0, "log0", 12.0, 1e-3)]
    data = json.loads(sma_rig("controllers", "--json").stdout)["controllers"]
    by_name = {c["name"]: c for c in data}
    phi = next(p for p in by_name["sliding-mode"]["parameters"] if p["name"] == "phi")
    assert (phi["low"], phi["high"], phi["unit"], phi["scale"]) == (1e-3, 1000.0, "mm/s", "log")
    with pytest.raises(Exception, match="controller = 'fuzzy': must be one of"):
        controllers.get("fuzzy")


def test_a_vector_maps_to_the_parameters_in_field_order():
    config = RunConfig(SquareWave(0.25, 1), SlidingModeParams())
    moved = config.with_vector([2.0, 3.0, 0.5, 0.1])
    assert moved.controller == SlidingModeParams(lam=2.0, phi=3.0, k=0.5, k_eq=0.1)
    assert list(moved.controller.vector()) == [2.0, 3.0, 0.5, 0.1]
    assert RunConfig.from_dict(json.loads(json.dumps(moved.describe()))) == moved
    with pytest.raises(Exception, match=r"phi = 0\.0: must be in"):
        config.with_vector([2.0, 0.0, 0.5, 0.1])


def test_sliding_mode_current_is_its_definition_sample_by_sample():
    params = SlidingModeParams(lam=0.8, phi=2.0, k=0.6, k_eq=0.05)
    run = simulate(RunConfig(SquareWave(0.125, 1), params), keep_trajectory=True).trajectory
    e = run.reference - run.contraction
    rate = np.concatenate([[0.0], np.diff(e) / np.diff(run.t_ns * 1e-9)])
    s = params.lam * e + rate
    expected = np.clip(params.k_eq * run.reference + params.k * np.clip(s / params.phi, -1, 1),
                       0.0, 1.0)
    expected[run.reference == 0.0] = 0.0
    np.testing.assert_allclose(run.current, expected, rtol=0, atol=1e-12)
    assert 0.0 < run.current.max() <= 1.0  # saturated to the limits, and it heats


def test_inverse_feedforward_alone_holds_the_reference_in_steady_state():
    """kp = ki = kd = 0: the current is the inverse model's steady-state current, which holds
    the reference exactly once the wire has settled (heat balance + Preisach inverse), from
    below (heating branch) and, after an overshoot, on a minor loop."""
    for amplitude in (4.0, 9.0):
        config = RunConfig(Step(40.0, amplitude), InversePidParams(0.0, 0.0, 0.0))
        run = simulate(config, keep_trajectory=True).trajectory
        assert abs(run.contraction[-1] - amplitude) < 1e-4, run.contraction[-1]
    wire = Wire()
    theta = run.temperature[-1] - wire.t_ambient
    resistance = (amplitude / wire.y_max) * wire.r_austenite + (
        1 - amplitude / wire.y_max) * wire.r_martensite
    assert run.current[-1] == pytest.approx(np.sqrt(wire.h_a * theta / resistance), rel=1e-4)


def test_inverse_pid_uses_the_model_it_is_given():
    """The same gains on another wire give another current: the feedforward inverts the
    configured wire, not the thesis's."""
    other = Wire(convection=90.0)
    base = RunConfig(Step(5.0), InversePidParams())
    a = simulate(base, keep_trajectory=True).trajectory.current
    b = simulate(RunConfig(Step(5.0), InversePidParams(), wire=other),
                 keep_trajectory=True).trajectory.current
    assert not np.allclose(a, b)


@pytest.fixture
def toy_path(monkeypatch):
    """Node processes import the toy module too (their PYTHONPATH includes tests/)."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [os.environ.get("PYTHONPATH", ""), str(TESTS)]))


def toy_config():
    from toy_controller import ToyParams

    return RunConfig(SquareWave(0.5, 1), ToyParams(gain=0.3, bias=0.2))


def test_a_toy_controller_from_a_test_module_runs_in_process_and_in_the_optimiser():
    from sma_nodes.app.optimise import OptimiseSettings, best_params, run_optimisation

    config = toy_config()
    run = simulate(config, keep_trajectory=True).trajectory
    expected = np.clip(0.2 + 0.3 * (run.reference - run.contraction), 0.0, 1.0)
    expected[run.reference == 0.0] = 0.0
    np.testing.assert_allclose(run.current, expected, rtol=0, atol=1e-15)
    result = run_optimisation(config, OptimiseSettings(
        cost="j1", starts=2, seed=1, max_evaluations=30, workers=2,
        given=[config.controller.vector()]))
    best = best_params(config, result.x)
    assert best.controller == "toy-p" and result.cost <= simulate(config).costs.j1
    assert result.cost == simulate(config.with_controller(best)).costs.j1


def test_a_toy_controller_runs_in_the_study(tmp_path):
    from sma_nodes.app.reports import write_report
    from sma_nodes.app.study import run_study

    toy_config()  # registers it
    study = run_study(starts=1, seed=1, cycles=1, max_evaluations=10, workers=2,
                      costs=("j3",), landscape_points=3, controllers=("pid", "toy-p"))
    assert {r.controller for r in study.rows} == {"pid", "toy-p"}
    comparison = study.comparison("j3")
    assert set(comparison) == {"pid", "toy-p"} and len(comparison["toy-p"]["e_n"]) == 6
    text = write_report(study, tmp_path, cycles=1).read_text()
    assert "Controllers compared" in text and "| toy-p |" in text
    assert (tmp_path / "fig_controllers_comparison.png").stat().st_size > 5000


def test_a_toy_controller_on_the_command_line(toy_path):
    out = sma_rig("--plugin", "toy_controller", "simulate", "--controller", "toy-p",
                  "--set", "gain=0.3", "--bias", "0.2", "--frequency", "0.5", "--cycles", "1",
                  "--json")
    local = simulate(toy_config()).costs
    assert json.loads(out.stdout)["j1"] == local.j1
    one_line_error(sma_rig("simulate", "--controller", "sliding-mode", "--kp", "1", ok=False),
                   "--kp is not a parameter of sliding-mode")


def test_a_controller_of_another_package_is_found_through_its_entry_point(tmp_path,
                                                                          monkeypatch):
    """A package that names its module in the entry-point group ``sma_nodes.controllers`` (a
    dist-info folder on the path, as pip installs one) is found without ``--plugin``: listed,
    and run by name."""
    site = tmp_path / "site"
    info = site / "toy_package-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-package\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[sma_nodes.controllers]\ntoy = toy_controller\n")
    (site / "toy_controller.py").write_text((TESTS / "toy_controller.py").read_text())
    monkeypatch.setenv("PYTHONPATH", str(site))
    listed = json.loads(sma_rig("controllers", "--json").stdout)["controllers"]
    assert [c["name"] for c in listed] == ["pid", "sliding-mode", "inverse-pid", "pid-2dof",
                                           "toy-p"]
    out = sma_rig("simulate", "--controller", "toy-p", "--set", "gain=0.3", "--bias", "0.2",
                  "--frequency", "0.5", "--cycles", "1", "--json")
    assert json.loads(out.stdout)["j1"] == simulate(toy_config()).costs.j1


@pytest.mark.parametrize(("source", "fragment"), [
    ("raise RuntimeError('boom')", "failed while it was imported (RuntimeError: boom)"),
    ("import sys\nsys.exit(3)", "exited (status 3) while it was imported"),
    ("def (", "failed while it was imported (SyntaxError"),
    ("raise KeyboardInterrupt", "raised KeyboardInterrupt while it was imported"),
    ((TESTS / "toy_controller.py").read_text().replace('"toy-p"', '"pid"'),
     "controller = 'pid': is registered by sma_nodes.core.controllers.pid already"),
])
def test_a_plugin_that_fails_is_refused_in_one_line(tmp_path, monkeypatch, source, fragment):
    (tmp_path / "bad_plugin.py").write_text(source)
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    one_line_error(sma_rig("--plugin", "bad_plugin", "controllers", ok=False), fragment)


def test_every_controller_and_a_custom_model_through_the_graph(domain, toy_path, tmp_path):
    """sliding-mode, inverse-pid (whose node gets the model as parameters), pid-2dof with its
    features on and the toy, on a
    non-default wire and FOD surface, through the graph equal the in-process runs to 1e-12."""
    from test_rig import assert_same_run

    from sma_nodes.ros.rig import Rig

    wire = Wire(convection=82.0, r_austenite=4.2, latent_heat=0.05)
    surface = FodSurface(x2=0.052, x3=-45.0, x4=0.11, x5=-25.0, y_sat=12.0)
    configs = [RunConfig(SquareWave(1.0, 1), SlidingModeParams(), Scheme("v-rkfd"), wire,
                         surface),
               RunConfig(SquareWave(1.0, 1), InversePidParams(), Scheme(), wire, surface),
               RunConfig(SquareWave(1.0, 1), toy_config().controller, Scheme(), wire, surface),
               RunConfig(SquareWave(1.0, 1), Pid2DofParams(tf=0.05, b_weight=0.7, c_weight=0.0,
                                                           tt=1.0), Scheme(), wire, surface)]
    assert simulate(configs[0]).costs != simulate(RunConfig(SquareWave(1.0, 1),
                                                            SlidingModeParams())).costs
    for config in configs:
        with Rig(config) as rig:
            assert_same_run(rig.run(), config)
            other = config.with_vector(config.controller.vector() * 1.1)
            assert_same_run(rig.run(other.controller), other)  # generic set-parameters


def test_a_wire_file_runs_alike_in_process_and_through_the_graph(domain, tmp_path):
    """``--wire FILE`` on the command line and ``wire_file`` on the plant node: the fitted wire
    runs in process and through the graph alike (1e-12)."""
    from sma_nodes.core.wirefile import WireFile, save_wire

    path = save_wire(tmp_path / "fitted.yaml", WireFile(
        Wire(convection=68.0, heat_capacity=480.0), FodSurface(x2=0.045, x4=0.098)))
    common = ["--frequency", "0.25", "--cycles", "1", "--wire", str(path), "--json"]
    local = json.loads(sma_rig("simulate", *common).stdout)
    graph = json.loads(sma_rig("rig", *common, "--bag", str(tmp_path / "bag")).stdout)
    default = json.loads(sma_rig("simulate", *common[:4], "--json").stdout)
    assert local["j1"] != default["j1"]
    for key in ("j1", "j2", "j3"):
        assert graph[key] == pytest.approx(local[key], rel=1e-12)
    params = sma_rig("params", *common[:-1]).stdout
    assert "convection: 68.0" in params and "x2: 0.045" in params


RACE = """
import json, threading
from sma_nodes.core import controllers
barrier, errors = threading.Barrier(6), []
def look():
    barrier.wait()
    try:
        controllers.get("pid-2dof")
    except Exception as error:
        errors.append(str(error))
threads = [threading.Thread(target=look) for _ in range(6)]
[t.start() for t in threads]
[t.join() for t in threads]
print(json.dumps(errors))
"""


def test_threads_that_first_ask_the_registry_together_all_find_every_controller():
    """The registry fills once; a thread that asks while another fills it waits for it (it
    saw ['pid'] alone before)."""
    from commands import python

    for _ in range(3):
        assert json.loads(python(RACE).stdout) == []
