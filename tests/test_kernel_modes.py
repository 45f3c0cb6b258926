"""One implementation of the model: compiled and interpreted runs agree to 1e-12; the package
works without numba; the numerical core imports nothing from ROS."""

import json
import signal
from pathlib import Path

import numpy as np
import pytest
from commands import python

from sma_nodes.core import kernel

CORE = Path(__file__).resolve().parents[1] / "src" / "sma_nodes" / "sma_nodes" / "core"

TRAJECTORY = """
import json, sys
from sma_nodes.core import Gains, RunConfig, Scheme, SquareWave, controllers, simulate, kernel
out = {}
for scheme in ("v-fd", "v-rkfd"):
    config = RunConfig(SquareWave(0.25, 2), Gains(1.1477, 0.4265, 1.346), Scheme(scheme))
    trj = simulate(config, keep_trajectory=True).trajectory
    out[scheme] = [trj.contraction.tolist(), trj.temperature.tolist(), trj.current.tolist()]
for name in controllers.names():  # every controller through the one run loop
    config = RunConfig(SquareWave(0.125, 1), controllers.default_params(name))
    trj = simulate(config, keep_trajectory=True).trajectory
    out[name] = [trj.contraction.tolist(), trj.temperature.tolist(), trj.current.tolist()]
out["compiled"] = kernel.HAVE_NUMBA and hasattr(kernel.run_steps, "signatures")
json.dump(out, sys.stdout)
"""


def run_python(code, **env):
    return json.loads(python(code, **env).stdout)


@pytest.mark.skipif(not kernel.HAVE_NUMBA, reason="numba is not installed")
def test_compiled_and_interpreted_runs_agree():
    compiled = run_python(TRAJECTORY)
    interpreted = run_python(TRAJECTORY, NUMBA_DISABLE_JIT="1")
    assert compiled.pop("compiled") is True and interpreted.pop("compiled") is False
    assert {"pid", "sliding-mode", "inverse-pid"} <= set(compiled)
    for scheme in compiled:
        for a, b in zip(compiled[scheme], interpreted[scheme]):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_package_works_without_numba():
    code = ("import sys; sys.modules['numba'] = None\n" + TRAJECTORY)
    result = run_python(code)
    assert result.pop("compiled") is False
    assert len(result["v-fd"][0]) == 2 * 2 * 1100 + 1


def test_core_imports_without_ros():
    code = ("import sys, json\n"
            "for name in ('rclpy', 'std_msgs', 'rosgraph_msgs', 'std_srvs'):\n"
            "    sys.modules[name] = None\n"
            "import sma_nodes.core, sma_nodes.bags.reader, sma_nodes.bags.writer, sma_nodes.cli\n"
            "loaded = [m for m, v in sys.modules.items() if v and m.startswith('rcl')]\n"
            "json.dump(sorted(loaded), sys.stdout)")
    assert run_python(code) == []


def test_no_ros_import_anywhere_in_the_core():
    for path in CORE.rglob("*.py"):
        text = path.read_text()
        for name in ("rclpy", "std_msgs", "rosgraph_msgs", "std_srvs"):
            assert f"import {name}" not in text and f"from {name}" not in text, path


# every compiled function of the kernel and each controller's step: (cache hits, cache misses,
# the signatures it has) in this process
DISPATCHERS = """
def DISPATCHERS():
    from numba.core.registry import CPUDispatcher
    from sma_nodes.core import controllers, kernel
    functions = dict(vars(kernel))
    for n in controllers.names():
        step = controllers.get(n).step
        functions[step.__name__] = kernel.compiled(step)
    return {name: (sum(f.stats.cache_hits.values()), sum(f.stats.cache_misses.values()),
                   sorted(str(s) for s in f.signatures))
            for name, f in functions.items() if isinstance(f, CPUDispatcher)}
"""

NODE_WORK = DISPATCHERS + """
import json, sys
from sma_nodes.core import Controller, Gains, Pid, Plant, RunConfig, Scheme, Step, kernel, simulate
from sma_nodes.core import controllers
plant = Plant()
for k in range(50):
    plant.step(0.8, 1e-3, k % 2 == 0)
Pid(Gains(2.0, 0.1, 0.01)).step(3.0, plant.contraction, 5_000_000)
plant.preisach.update(70.0)
simulate(RunConfig(Step(0.5), Gains(4.5, 0.09, 0.001), Scheme("v-rkfd")))
for name in controllers.names():
    Controller(controllers.default_params(name)).step(3.0, plant.contraction, 5_000_000)
    simulate(RunConfig(Step(0.5), controllers.default_params(name)))
print(json.dumps(DISPATCHERS()))
"""


@pytest.mark.skipif(not kernel.HAVE_NUMBA, reason="numba is not installed")
def test_after_warm_up_nodes_and_runs_compile_nothing():
    """setup.sh's warm-up leaves nothing for a node or a command to compile at its start: numba's
    own cache, the one setup.sh filled (the warm-up again first, as setup.sh runs it: it
    compiles only what an edit since then made stale, and loads the rest)."""
    warm = json.loads(python(DISPATCHERS + "import json\nfrom sma_nodes.core.simulate import "
                             "warm_up\nwarm_up()\nprint(json.dumps(DISPATCHERS()))").stdout)
    stats = json.loads(python(NODE_WORK).stdout)
    assert {name for name, (_hits, misses, _s) in stats.items() if misses} == set()
    assert {name for name, (hits, _misses, _s) in stats.items() if hits} >= {
        "plant_step", "pid_step", "sliding_mode_step", "inverse_pid_step", "preisach_update",
        "preisach_reset", "run_steps"}
    # the warm-up itself made (compiled or loaded) every signature the node work used, so the
    # hits above are its, whatever else has filled the cache
    assert {name: sorted(set(sigs) - set(warm.get(name, (0, 0, []))[2]))
            for name, (_h, _m, sigs) in stats.items()} == {name: [] for name in stats}


def numba_loaded(pid: int) -> bool:
    """Whether process ``pid`` has imported numba (its extension modules are mapped)."""
    return "/numba/_dispatcher" in Path(f"/proc/{pid}/maps").read_text()


@pytest.mark.skipif(not kernel.HAVE_NUMBA, reason="numba is not installed")
def test_node_processes_step_the_model_interpreted_unless_asked_to_compile(ros, start_node,
                                                                            monkeypatch):
    """A plant node process steps its model without numba (one step a message: the compiler
    would cost it its start-up and buys it nothing); ``SMA_NODES_NODE_NUMBA=1`` makes it
    compile. The model is loaded (and stepped once) at configure, before the node is active."""
    from rclpy.node import Node
    from ros_harness import spin_until
    from std_msgs.msg import String

    from sma_nodes.nodes.base import STATUS_QOS

    context, executor = ros
    plain = start_node("plant", namespace="/plain")
    monkeypatch.setenv("SMA_NODES_NODE_NUMBA", "1")
    compiling = start_node("plant", namespace="/compiling")
    probe = Node("probe", context=context)
    executor.add_node(probe)
    lifecycle: dict[str, str] = {}
    for namespace in ("/plain", "/compiling"):
        probe.create_subscription(String, f"{namespace}/plant/status", lambda m, n=namespace:
                                  lifecycle.__setitem__(n, json.loads(m.data)["lifecycle"]),
                                  STATUS_QOS)
    spin_until(executor, lambda: lifecycle == {"/plain": "active", "/compiling": "active"},
               120, lambda: f"both plants to be active: {lifecycle}")
    assert not numba_loaded(plain.process.pid)
    assert numba_loaded(compiling.process.pid)
    for node in (plain, compiling):
        assert node.stop(signal.SIGINT, 30) == 130, node.text()
