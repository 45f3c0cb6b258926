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

"""``sma-rig bench``: speed and memory measured on this machine (never asserted in tests)."""

from __future__ import annotations

import json
import os
import platform
import runpy
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from std_msgs.msg import Float64

from sma_nodes.app.study import run_study
from sma_nodes.bags.reader import read_bag
from sma_nodes.bags.writer import BagWriter
from sma_nodes.core import Gains, RunConfig, Scheme, SquareWave, Step, simulate
from sma_nodes.core import controllers as registry
from sma_nodes.core.kernel import HAVE_NUMBA
from sma_nodes.core.simulate import RunCost
from sma_nodes.engine.cluster import DaskPool
from sma_nodes.engine.parallel import RunPool, default_workers
from sma_nodes.errors import UsageError
from sma_nodes.nodes.base import DATA_QOS, make_executor
from sma_nodes.ros.compose import ComposedRig
from sma_nodes.ros.rig import Rig
from sma_nodes.ros.runs import run_realtime

SCALAR = RunConfig(SquareWave(0.05, 5), Gains(7.9383, 4.4434, 2.0528))  # Table 6.2, 0.05 Hz

_FIRST_CALL = """
import json, time
t = time.perf_counter()
from sma_nodes.core import Gains, RunConfig, SquareWave, simulate
imported = time.perf_counter()
simulate(RunConfig(SquareWave(0.05, 5), Gains(7.9383, 4.4434, 2.0528)))
print(json.dumps({"import_s": imported - t, "first_call_s": time.perf_counter() - imported}))
"""

_LONG_RUN = """
import json, resource, sys
from sma_nodes.core import Gains, RunConfig, Scheme, Step, simulate
result = simulate(RunConfig(Step(float(sys.argv[1])), Gains(4.5228, 0.094519, 0.0013198),
                            Scheme("fd", dt=1e-3)))
print(json.dumps({"steps": result.steps, "wall_time_s": result.wall_time_s,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


_PLAIN = """
import json, sys, time
from sma_nodes.app.bench import controller_config
from sma_nodes.core import simulate
from sma_nodes.core.kernel import HAVE_NUMBA
figures = {"compiled": HAVE_NUMBA}
for name in sys.argv[1:]:
    config = controller_config(name)
    best = float("inf")
    for _ in range(3):
        began = time.perf_counter()
        steps = simulate(config).steps
        best = min(best, time.perf_counter() - began)
    figures[name] = steps / best
print(json.dumps(figures))
"""


def controller_config(name: str) -> RunConfig:
    """The scalar run with controller ``name`` (its default parameters; PID: Table 6.2's)."""
    return SCALAR if name == "pid" else SCALAR.with_controller(registry.get(name).params())


def _python(code: str, *args: str, **env: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         check=True, timeout=1800, env={**os.environ, **env})
    return json.loads(out.stdout.strip().splitlines()[-1])


def _startup_figures(repeat: int = 5) -> dict:
    """Wall time (best of ``repeat``) of ``sma-rig --help``, of an argument error and of a bare
    interpreter, each a fresh process, side by side."""
    def command(*argv: str):
        return lambda: subprocess.run([sys.executable, *argv], capture_output=True, timeout=60)

    return {"help_s": best_time(command("-m", "sma_nodes", "sma-rig", "--help"), repeat),
            "argument_error_s": best_time(
                command("-m", "sma_nodes", "sma-rig", "simulate", "--kp", "x"), repeat),
            "bare_python_s": best_time(command("-c", "pass"), repeat)}


def best_time(function, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        began = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - began)
    return best


def run_bench(quick: bool = False, log=print) -> dict:

    figures: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                                f"Python {platform.python_version()}", "numba": HAVE_NUMBA,
                     # a shared machine: the load it was measured under (1, 5, 15 min)
                     "load_average_start": list(os.getloadavg()),
                     "quick": quick}  # shorter graph, live and realtime runs
    simulate(SCALAR)
    steps = simulate(SCALAR).steps
    run_s = best_time(lambda: simulate(SCALAR), 30)
    figures.update(scalar_run_ms=run_s * 1e3, scalar_steps=steps,
                   scalar_steps_per_s=steps / run_s)
    names = registry.names()
    plain = _python(_PLAIN, *names, NUMBA_DISABLE_JIT="1")  # the same source, interpreted
    figures.update(plain_python_steps_per_s=plain["pid"],
                   compiled_to_plain_python=figures["scalar_steps_per_s"] / plain["pid"])
    log(f"scalar: {steps} steps in {run_s * 1e3:.2f} ms ({steps / run_s / 1e6:.1f} M steps/s; "
        f"plain Python {plain['pid'] / 1e3:.0f} k steps/s: "
        f"{figures['compiled_to_plain_python']:.0f}x)")
    by_controller = {}
    for name in names:  # every controller's run loop, the same scalar run
        config = controller_config(name)
        simulate(config)
        by_controller[name] = {"steps_per_s": steps / best_time(lambda c=config: simulate(c), 30),
                               "plain_python_steps_per_s": plain[name]}
        by_controller[name]["compiled_to_plain_python"] = (
            by_controller[name]["steps_per_s"] / plain[name])
        log(f"  {name}: {by_controller[name]['steps_per_s'] / 1e6:.1f} M steps/s, "
            f"{by_controller[name]['compiled_to_plain_python']:.0f}x plain Python")
    figures["scalar_by_controller"] = by_controller
    with tempfile.TemporaryDirectory() as cache:
        cold = _python(_FIRST_CALL, NUMBA_CACHE_DIR=cache)
        warm = _python(_FIRST_CALL, NUMBA_CACHE_DIR=cache)
    figures.update(first_call_s=cold["first_call_s"], first_call_cached_s=warm["first_call_s"])
    log(f"first call: {cold['first_call_s']:.2f} s compiling, {warm['first_call_s']:.2f} s cached")
    figures.update(_startup_figures(repeat=2 if quick else 5))
    log(f"start-up: sma-rig --help {figures['help_s']:.2f} s, argument error "
        f"{figures['argument_error_s']:.2f} s (a bare interpreter: "
        f"{figures['bare_python_s']:.2f} s)")

    cost = RunCost(SCALAR, "j2")
    grid = [Gains(1.0 + 0.05 * k, 0.5, 0.1 * (k % 7)) for k in range(240)]
    serial = best_time(lambda: [cost(g) for g in grid], 1)
    with RunPool() as pool:
        list(pool.map(cost, grid[:8]))  # start the workers
        parallel = best_time(lambda: list(pool.map(cost, grid)), 1)
    figures.update(workers=default_workers(), serial_runs_per_s=len(grid) / serial,
                   parallel_runs_per_s=len(grid) / parallel)
    log(f"runs: {len(grid) / serial:.0f}/s serial, {len(grid) / parallel:.0f}/s parallel")

    figures.update(_cluster_figures(cost, default_workers(), log))
    figures.update(_bag_figures(log))
    # --quick: one 1 Hz cycle (550 steps) a graph run, 1 s realtime runs
    short = SquareWave(1.0, 1)
    figures.update(_graph_figures(log, short if quick else SquareWave(0.25, 4),
                                  round_trips=1000 if quick else 5000))
    figures.update(_evaluation_figures(log, short if quick else SquareWave(0.25, 1),
                                       evaluations=1 if quick else 6))
    figures.update(_live_figures(log, short if quick else SquareWave(0.25, 2),
                                 pairs=1 if quick else 5))
    figures.update(_realtime_figures(log, seconds=1.0 if quick else 10.0))
    figures.update(_optimiser_figures(log, quick))
    if not quick:
        every = run_study(controllers=names)
        figures.update(study_all_controllers_wall_s=every.wall_time_s,
                       study_all_controllers_runs=every.runs)
        log(f"study of {', '.join(names)}: {every.runs} runs in {every.wall_time_s:.1f} s")
        short = _python(_LONG_RUN, "600")
        hour = _python(_LONG_RUN, "3600")
        figures.update(peak_rss_mb_10min=short["peak_rss_mb"], peak_rss_mb_1h=hour["peak_rss_mb"],
                       steps_1h=hour["steps"], wall_1h_s=hour["wall_time_s"])
        log(f"1 h run: {hour['steps']} steps, peak RSS {hour['peak_rss_mb']:.0f} MB "
            f"(10 min run: {short['peak_rss_mb']:.0f} MB)")
    figures["load_average_end"] = list(os.getloadavg())
    return figures


def _optimiser_figures(log, quick: bool) -> dict:
    """``auto`` (the default) against the thesis's 8-start Nelder-Mead, side by side (issue 26
    item 4): the main job's optimisation (J1, 0.25 Hz x 5, seed 1, on the worker pool) with
    each, alternately, best of 3 (of 1 with ``--quick``); unless quick, the PID study with
    each, twice, alternating (best of 2 each)."""
    from sma_nodes.app.optimise import OptimiseSettings, run_optimisation

    config = RunConfig(SquareWave(0.25, 5), Gains())  # what `sma-rig main` optimises
    figures: dict = {}
    methods = ("auto", "nelder-mead")
    walls: dict[str, list[float]] = {m: [] for m in methods}
    for _ in range(1 if quick else 3):
        for method in methods:
            result = run_optimisation(config, OptimiseSettings(method=method))
            walls[method].append(result.wall_time_s)
            key = method.replace("-", "_")
            figures.update({f"main_optimise_runs_{key}": result.evaluations,
                            f"main_optimise_cost_{key}": result.cost,
                            f"main_optimise_agreement_{key}": result.agreement})
    for method in methods:
        figures[f"main_optimise_wall_s_{method.replace('-', '_')}"] = min(walls[method])
    figures["main_optimise_auto_to_nelder_mead"] = (
        figures["main_optimise_wall_s_auto"] / figures["main_optimise_wall_s_nelder_mead"])
    log(f"main job's optimisation: auto {figures['main_optimise_wall_s_auto']:.2f} s "
        f"({figures['main_optimise_runs_auto']} runs), 8-start nelder-mead "
        f"{figures['main_optimise_wall_s_nelder_mead']:.2f} s "
        f"({figures['main_optimise_runs_nelder_mead']} runs)")
    if not quick:
        # auto, nelder-mead, nelder-mead, auto: a drift of the machine's speed over the four
        # (the same study took 33-40 s minutes apart) falls on both alike; best of two each
        studies: dict[str, list] = {m: [] for m in methods}
        for method in (*methods, *reversed(methods)):
            studies[method].append(run_study(method=method))
        auto, nelder_mead = (min(studies[m], key=lambda r: r.wall_time_s) for m in methods)
        figures.update(study_wall_s=auto.wall_time_s, study_runs=auto.runs,
                       study_wall_s_nelder_mead=nelder_mead.wall_time_s,
                       study_runs_nelder_mead=nelder_mead.runs,
                       study_auto_to_nelder_mead=auto.wall_time_s / nelder_mead.wall_time_s,
                       study_walls_s={m: [r.wall_time_s for r in studies[m]] for m in methods})
        log(f"study: auto {auto.runs} runs in {auto.wall_time_s:.1f} s, 8-start nelder-mead "
            f"{nelder_mead.runs} runs in {nelder_mead.wall_time_s:.1f} s (best of 2 each, "
            "alternating)")
    return figures


def _cluster_figures(cost, workers: int, log) -> dict:
    """Runs/s on the local pool and on a Dask LocalCluster of as many worker processes, the
    same 240 runs measured alternately (best of 2 each), both engines started and warm."""
    grid = [Gains(1.0 + 0.05 * k, 0.5, 0.1 * (k % 7)) for k in range(240)]
    best = {"pool": float("inf"), "cluster": float("inf")}
    with RunPool(workers) as pool, DaskPool(f"local:{workers}") as cluster:
        engines = {"pool": pool, "cluster": cluster}
        for engine in engines.values():
            list(engine.map(cost, grid[:4 * workers]))
        for _ in range(2):
            for name, engine in engines.items():
                best[name] = min(best[name],
                                 best_time(lambda e=engine: list(e.map(cost, grid)), 1))
    pool_rate, cluster_rate = len(grid) / best["pool"], len(grid) / best["cluster"]
    log(f"runs: {pool_rate:.0f}/s on the local pool, {cluster_rate:.0f}/s on a local Dask "
        f"cluster ({workers} workers each): {cluster_rate / pool_rate:.0%}")
    return {"pool_runs_per_s": pool_rate, "cluster_runs_per_s": cluster_rate,
            "cluster_to_pool": cluster_rate / pool_rate}


def _bag_figures(log) -> dict:

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench"
        writer = BagWriter(path, SCALAR)
        result = simulate(SCALAR, keep_trajectory=True)
        began = time.perf_counter()
        writer.write_chunk(result.trajectory)
        writer.close()
        write_s = time.perf_counter() - began
        count = sum(writer.counts.values())
        read_s = best_time(lambda: read_bag(path), 5)
        rosbags_s = best_time(lambda: read_bag(path, via_rosbags=True), 1)
    log(f"mcap: {count / write_s:.0f} msgs/s written, {count / read_s:.0f} msgs/s read "
        f"({rosbags_s / read_s:.0f}x rosbags' {count / rosbags_s:.0f} msgs/s)")
    return {"mcap_write_msgs_per_s": count / write_s, "mcap_read_msgs_per_s": count / read_s,
            "mcap_read_rosbags_msgs_per_s": count / rosbags_s}


def _graph_figures(log, reference: SquareWave, round_trips: int = 5000) -> dict:
    """Lockstep steps/s through the graph - node processes with either executor, and the
    composed rig - next to the bare rclpy round trip measured in the same run (a lockstep
    step is eight messages, so the round trip bounds it), each a run of ``reference`` (4
    cycles of 0.25 Hz, 8,800 steps; ``--quick``: one of 1 Hz, 550)."""
    figures = {}
    config = RunConfig(reference, Gains(1.1477, 0.4265, 1.346))
    patient = 60.0  # peer timeout: a loaded machine must slow the figure, not fail it
    for key, make in (("single", lambda: Rig(config, executor="single", timeout=patient)),
                      ("events", lambda: Rig(config, executor="events", timeout=patient)),
                      ("composed", lambda: ComposedRig(config, timeout=patient))):
        with make() as rig:
            before = _cpu_seconds(rig)
            result = rig.run()
            after = _cpu_seconds(rig)
        figures[f"graph_steps_per_s_{key}"] = result.steps / result.wall_time_s
        figures[f"graph_cpu_us_per_step_{key}"] = {
            name: (after[name] - before[name]) / result.steps * 1e6 for name in after}
        log(f"graph ({key}): {result.steps / result.wall_time_s:.0f} steps/s, CPU per step "
            + ", ".join(f"{name} {us:.0f} us" for name, us in
                        figures[f"graph_cpu_us_per_step_{key}"].items()))
    figures["pingpong_round_trips_per_s"] = pingpong(round_trips)
    figures["pingpong_round_trips_per_s_composed"] = pingpong(round_trips, composed=True)
    figures["graph_events_to_pingpong"] = (figures["graph_steps_per_s_events"]
                                           / figures["pingpong_round_trips_per_s"])
    log(f"ping-pong: {figures['pingpong_round_trips_per_s']:.0f} round trips/s across "
        f"processes, {figures['pingpong_round_trips_per_s_composed']:.0f} in one; the process "
        f"rig runs at {figures['graph_events_to_pingpong']:.2f}x the cross-process rate")
    return figures


def _evaluation_figures(log, reference: SquareWave, evaluations: int = 6) -> dict:
    """What an optimiser's evaluation through the graph costs beyond its run (issue 26): the
    wall time of one evaluation (parameters set, nodes reset, bag opened, the run, bag closed
    and scored) against the run's own (the plant's start to the run's end: the stepping, the
    last samples reaching the recorder and, for a foreign controller, the watch for late
    duplicate answers), median of ``evaluations`` after a first (discovery). For the
    registered PID (``GraphCost``) and, in a source checkout, a foreign PID that imports
    nothing of this package (``tests/external_pid.py``, ``ExternalCost``), tuning ``kp``; runs
    of ``reference`` (a 0.25 Hz cycle, 2,200 steps; ``--quick``: a 1 Hz one)."""
    from sma_nodes.app.optimise import GraphCost
    from sma_nodes.core.space import Dimension, SearchSpace
    from sma_nodes.ros.external import ExternalCost, ExternalRig

    config = RunConfig(reference, Gains(1.1477, 0.4265, 1.346))
    figures = {}

    def measure(key: str, rig, evaluate) -> None:
        runs, plain_run = [], rig.run

        def recorded(*args, **kwargs):  # the run's own figures, as the cost made it
            runs.append(plain_run(*args, **kwargs))
            return runs[-1]

        rig.run = recorded
        spent = []
        for k in range(evaluations + 1):
            began = time.perf_counter()
            evaluate(k)
            spent.append(time.perf_counter() - began)
        each, wall = _median(spent[1:]), _median([r.wall_time_s for r in runs[1:]])
        figures.update({f"evaluation_s_{key}": each, f"evaluation_run_s_{key}": wall,
                        f"evaluation_overhead_s_{key}": each - wall})
        log(f"graph evaluation ({key}): {each:.2f} s each, its run {wall:.2f} s: "
            f"{each - wall:.3f} s beyond the run")

    with tempfile.TemporaryDirectory() as bags, Rig(config, timeout=60.0) as rig:
        cost = GraphCost(rig, "j1", bags)
        measure("registered", rig, lambda k: cost(Gains(1.1477 + 0.01 * k, 0.4265, 1.346)))
    foreign = Path(__file__).resolve().parents[4] / "tests" / "external_pid.py"
    if not foreign.exists():
        log("graph evaluation (foreign): skipped (tests/external_pid.py is in the source "
            "repository)")
        return figures
    namespace = f"/bench_{os.getpid()}"
    node = subprocess.Popen([sys.executable, str(foreign), "--ros-args", "-r",
                             f"__ns:={namespace}", "-r", f"/clock:={namespace}/clock"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        with tempfile.TemporaryDirectory() as bags, \
                ExternalRig(config, namespace, timeout=60.0) as rig:
            space = SearchSpace((Dimension("kp", 0.0, 5.0, "linear"),))
            cost = ExternalCost(rig, space, "j1", bags)
            measure("foreign", rig, lambda k: cost([0.5 + 0.1 * k]))
    finally:
        _stop(node, 10.0)
    return figures


def _stop(process: subprocess.Popen, timeout_s: float) -> None:
    """SIGINT, as a user's Ctrl-C; SIGKILL if it has not ended within ``timeout_s``."""
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def _median(values: list[float]) -> float:
    return sorted(values)[len(values) // 2]


def _live_figures(log, reference: SquareWave, pairs: int = 5) -> dict:
    """The lockstep slowdown of the live view (``Rig(live=...)``, no viewer connected): wall
    time of a run of ``reference`` (``sma-rig rig --frequency 0.25 --cycles 2``, 4,400 steps;
    ``--quick``: one 1 Hz cycle) without and with it, in alternating pairs on fresh rigs; the
    ratio of the medians, and the CPU time a step of the runner's process (client, recorder and
    the view), median of each side."""
    config = RunConfig(reference, Gains(1.1477, 0.4265, 1.346))
    walls: dict[str, list[float]] = {"without": [], "with": []}
    cpu: dict[str, list[float]] = {"without": [], "with": []}
    for _ in range(pairs):
        for key, live in (("without", None), ("with", {"port": 0})):
            with Rig(config, timeout=60.0, live=live) as rig:
                before = time.process_time()
                result = rig.run()
                cpu[key].append((time.process_time() - before) / result.steps * 1e6)
            walls[key].append(result.wall_time_s)

    median = _median
    ratio = median(walls["with"]) / median(walls["without"])
    log(f"live view: lockstep run {median(walls['without']):.2f} s without, "
        f"{median(walls['with']):.2f} s with (x{ratio:.3f}); runner CPU a step "
        f"{median(cpu['without']):.0f} / {median(cpu['with']):.0f} us")
    return {"live_wall_s_without": walls["without"], "live_wall_s_with": walls["with"],
            "live_slowdown": ratio, "live_runner_cpu_us_per_step_without": median(cpu["without"]),
            "live_runner_cpu_us_per_step_with": median(cpu["with"])}


def _cpu_seconds(rig) -> dict[str, float]:
    """CPU time (user + system) so far of this process (client and recorder, and a composed
    rig's nodes) and of each node process (from /proc)."""
    times = {"this_process": time.process_time()}
    ticks = os.sysconf("SC_CLK_TCK")
    for name, process in rig.processes.items():
        try:
            fields = Path(f"/proc/{process.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        times[name] = (int(fields[11]) + int(fields[12])) / ticks
    return times


REALTIME_PRIORITY = 20


def _realtime_figures(log, seconds: float) -> dict:
    """``seconds`` of a 1 kHz realtime run through the node processes, paced by the plant's
    timing thread and by an rclpy timer, the same with ``REALTIME_PRIORITY`` (SCHED_FIFO: the
    timing thread at it, the plant's and the controller's processes one below; as without
    where the privilege is missing), and the composed rig with the timing thread."""
    config = RunConfig(Step(seconds), SCALAR.gains, Scheme("fd", dt=1e-3))
    figures = {}
    for key, timing, compose, priority in (
            ("realtime_1khz", "thread", False, 0), ("realtime_1khz_timer", "timer", False, 0),
            ("realtime_1khz_fifo", "thread", False, REALTIME_PRIORITY),
            ("realtime_1khz_composed", "thread", True, 0)):
        with tempfile.TemporaryDirectory() as folder:
            stats = run_realtime(config, Path(folder) / "run", timing=timing,
                                 compose=compose, timeout=60.0, priority=priority)["realtime"]
        figures[key] = {"seconds": seconds, "timing": timing, "composed": compose,
                        "priority": priority,
                        "answered_fraction": stats["answered_fraction"],
                        "p99_period_error_ms": stats["period_error"]["p99_ms"],
                        "max_period_error_ms": stats["period_error"]["max_ms"],
                        "p99_answer_latency_ms": stats["answer_latency"]["p99_ms"],
                        "missed": stats["missed"], "late": stats["late"],
                        "steps": stats["steps"], "drift": stats["drift"]}
        log(f"{key}: answered {(stats['answered_fraction'] or 0) * 100:.2f} %, period error "
            f"p99 {stats['period_error']['p99_ms'] or 0:.3f} ms, {stats['missed']} missed, "
            f"drift {stats['drift'] or 0:.1e}")
    return figures


_ECHO = """
import sys, rclpy
from std_msgs.msg import Float64
from sma_nodes.nodes.base import DATA_QOS, make_executor
rclpy.init()
node = rclpy.create_node("echo", namespace=sys.argv[1])
pub = node.create_publisher(Float64, "pong", DATA_QOS)
node.create_subscription(Float64, "ping", pub.publish, DATA_QOS, raw=True)
executor = make_executor("events")
executor.add_node(node)
never = rclpy.task.Future()
try:
    while rclpy.ok():  # the events executor's spin() serves nothing without a timeout
        executor.spin_until_future_complete(never, timeout_sec=1.0)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
"""


def pingpong(count: int = 5000, composed: bool = False, timeout: float = 60.0) -> float:
    """Round trips per second of one raw Float64 each way between two rclpy nodes (events
    executor, the rig's QoS): in two processes, or (``composed``) in this one. The bound of
    a lockstep rig, whose step is five such messages."""
    namespace = f"/pingpong_{os.getpid()}_{time.monotonic_ns()}"
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    echo = None
    try:
        node = rclpy.create_node("ping", namespace=namespace, context=context)
        executor = make_executor("events", context)
        executor.add_node(node)

        if composed:
            other = rclpy.create_node("echo", namespace=namespace, context=context)
            back = other.create_publisher(Float64, "pong", DATA_QOS)
            other.create_subscription(Float64, "ping", back.publish, DATA_QOS, raw=True)
            executor.add_node(other)
        else:
            echo = subprocess.Popen([sys.executable, "-c", _ECHO, namespace],
                                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        publisher = node.create_publisher(Float64, "ping", DATA_QOS)
        done = rclpy.task.Future()
        state = {"n": 0, "warm": False}
        payload, warm_up = b"\x00\x01\x00\x00" + bytes(8), b"\x00\x01\x00\x00" + bytes(7) + b"\x01"

        def on_pong(raw: bytes) -> None:
            if raw == warm_up:
                state["warm"] = True
                return
            state["n"] += 1
            if state["n"] == count and not done.done():
                done.set_result(time.perf_counter())
            elif state["n"] < count:
                publisher.publish(payload)

        node.create_subscription(Float64, "pong", on_pong, DATA_QOS, raw=True)
        deadline = time.monotonic() + timeout
        while not state["warm"]:  # until both directions are matched
            if time.monotonic() > deadline:
                raise TimeoutError("ping-pong: the echo node never answered")
            if publisher.get_subscription_count():
                publisher.publish(warm_up)
            executor.spin_once(timeout_sec=0.05)
        quiet = time.monotonic() + 0.3
        while time.monotonic() < quiet:  # the last warm-up answers
            executor.spin_once(timeout_sec=0.05)
        began = time.perf_counter()
        publisher.publish(payload)
        executor.spin_until_future_complete(done, timeout_sec=timeout)
        if not done.done():
            raise TimeoutError(f"ping-pong: {state['n']} of {count} round trips in {timeout} s")
        return count / (done.result() - began)
    finally:
        if echo is not None:
            _stop(echo, 5.0)
        rclpy.try_shutdown(context=context)


def run_optimiser_suite(arguments: list[str]) -> int:
    """``sma-rig bench --optimiser``: the optimiser's own benchmark,
    ``benchmarks/optimiser_suite.py`` of a source checkout, with ``arguments``."""
    suite = Path(__file__).resolve().parents[4] / "benchmarks" / "optimiser_suite.py"
    if not suite.exists():
        raise UsageError(f"--optimiser runs {suite}, which this installation lacks (it is in "
                         "the source repository)")
    saved = sys.argv
    sys.argv = [str(suite), *arguments]
    try:
        runpy.run_path(str(suite), run_name="__main__")
    except SystemExit as stop:
        return int(stop.code or 0)
    finally:
        sys.argv = saved
    return 0
