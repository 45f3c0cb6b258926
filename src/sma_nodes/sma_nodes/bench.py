"""``sma-rig bench``: speed and memory measured on this machine (never asserted in tests)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sma_nodes.core import Gains, RunConfig, SquareWave, simulate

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


def _python(code: str, *args: str, **env: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         check=True, timeout=1800, env={**os.environ, **env})
    return json.loads(out.stdout.strip().splitlines()[-1])


def best_time(function, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        began = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - began)
    return best


def run_bench(quick: bool = False, log=print) -> dict:
    from sma_nodes.core.kernel import HAVE_NUMBA
    from sma_nodes.core.parallel import RunPool, default_workers
    from sma_nodes.core.simulate import RunCost

    figures: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                                f"Python {platform.python_version()}", "numba": HAVE_NUMBA}
    simulate(SCALAR)
    steps = simulate(SCALAR).steps
    run_s = best_time(lambda: simulate(SCALAR), 30)
    figures.update(scalar_run_ms=run_s * 1e3, scalar_steps=steps,
                   scalar_steps_per_s=steps / run_s)
    log(f"scalar: {steps} steps in {run_s * 1e3:.2f} ms")
    with tempfile.TemporaryDirectory() as cache:
        cold = _python(_FIRST_CALL, NUMBA_CACHE_DIR=cache)
        warm = _python(_FIRST_CALL, NUMBA_CACHE_DIR=cache)
    figures.update(first_call_s=cold["first_call_s"], first_call_cached_s=warm["first_call_s"])
    log(f"first call: {cold['first_call_s']:.2f} s compiling, {warm['first_call_s']:.2f} s cached")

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
    figures.update(_graph_figures(log))
    if not quick:
        from sma_nodes.core.study import run_study

        study = run_study()
        figures.update(study_wall_s=study.wall_time_s, study_runs=study.runs)
        log(f"study: {study.runs} runs in {study.wall_time_s:.1f} s")
        short = _python(_LONG_RUN, "600")
        hour = _python(_LONG_RUN, "3600")
        figures.update(peak_rss_mb_10min=short["peak_rss_mb"], peak_rss_mb_1h=hour["peak_rss_mb"],
                       steps_1h=hour["steps"], wall_1h_s=hour["wall_time_s"])
        log(f"1 h run: {hour['steps']} steps, peak RSS {hour['peak_rss_mb']:.0f} MB "
            f"(10 min run: {short['peak_rss_mb']:.0f} MB)")
    return figures


def _cluster_figures(cost, workers: int, log) -> dict:
    """Runs/s on the local pool and on a Dask LocalCluster of as many worker processes, the
    same 240 runs measured alternately (best of 2 each), both engines started and warm."""
    from sma_nodes.core.cluster import DaskPool
    from sma_nodes.core.parallel import RunPool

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
    from sma_nodes.bag import BagWriter, read_bag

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


def _graph_figures(log) -> dict:
    from sma_nodes.rig import Rig

    figures = {}
    config = RunConfig(SquareWave(0.25, 4), Gains(1.1477, 0.4265, 1.346))  # 8,800 steps
    for executor in ("single", "events"):
        with Rig(config, executor=executor) as rig:
            result = rig.run()
        figures[f"graph_steps_per_s_{executor}"] = result.steps / result.wall_time_s
        log(f"graph ({executor}): {result.steps / result.wall_time_s:.0f} steps/s")
    return figures
