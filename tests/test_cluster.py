"""The Dask engine: a LocalCluster of 2 worker processes on loopback gives the local pool's
results to the bit, warms the kernel on every worker, and survives a worker killed mid-study."""

import io
import os
import signal
import time

import numpy as np
import pytest
from processes import wait_for

from sma_nodes.app.robust import RobustSettings, robust_study
from sma_nodes.core import Gains, RunConfig, SquareWave
from sma_nodes.core.simulate import RunCost
from sma_nodes.engine.cluster import DaskPool, parse_cluster
from sma_nodes.engine.parallel import RunPool
from sma_nodes.engine.tracking import ProgressBar, TrackedPool
from sma_nodes.errors import ParameterError

CONFIG = RunConfig(SquareWave(0.25, 1), Gains(0.0, 0.0, 0.0))
SETTINGS = RobustSettings((0.125, 0.25), samples=2, starts=4, max_evaluations=40)


def _compiled() -> int:
    from sma_nodes.core import kernel

    return len(kernel.run_steps.signatures) if kernel.HAVE_NUMBA else 1


@pytest.fixture(scope="module")
def cluster():
    with DaskPool("local:2") as pool:
        yield pool


@pytest.fixture(scope="module")
def on_local_pool():
    with RunPool(2) as pool:
        return robust_study(CONFIG, SETTINGS, pool=pool)


def _same(a, b) -> None:
    for one, two in zip([a.robust, a.nominal, *a.per_frequency],
                        [b.robust, b.nominal, *b.per_frequency]):
        assert np.array_equal(one.x, two.x) and one.cost == two.cost
        assert one.evaluations == two.evaluations
        assert np.array_equal(one.errors, two.errors)


def test_cluster_addresses_are_checked():
    assert parse_cluster("local:3") == ("local", 3)
    assert parse_cluster("tcp://10.0.0.5:8786") == ("remote", "tcp://10.0.0.5:8786")
    for bad in ("local:0", "local:x", "10.0.0.5:8786", "tcp://host"):
        with pytest.raises(ParameterError, match="cluster"):
            parse_cluster(bad)


def test_workers_are_warm_and_loopback_only(cluster):
    assert cluster.workers == 2
    # the kernel is compiled on every worker before any task ran there
    assert set(cluster.client.run(_compiled).values()) != {0}
    info = cluster.client.scheduler_info()
    assert info["address"].startswith("tcp://127.0.0.1:")
    assert all(address.startswith("tcp://127.0.0.1:") for address in info["workers"])


def test_maps_equal_the_local_pool_to_the_bit(cluster):
    cost = RunCost(CONFIG, "j2")
    grid = [Gains(kp, 0.3, 0.1 * (k % 3)) for k, kp in enumerate(np.linspace(0.0, 3.0, 17))]
    with RunPool(2) as pool:
        assert list(cluster.map(cost, grid)) == list(pool.map(cost, grid)) == [
            cost(g) for g in grid]
    assert list(cluster.map(cost, [])) == []


def test_robust_optimisation_on_the_cluster_equals_the_local_pool(cluster, on_local_pool):
    _same(robust_study(CONFIG, SETTINGS, pool=cluster), on_local_pool)


def test_the_thesis_study_on_the_cluster_equals_the_local_pool(cluster):
    from sma_nodes.app.study import run_study

    kwargs = dict(starts=1, seed=1, cycles=1, max_evaluations=20, costs=("j1",),
                  landscape_points=4)
    local, remote = run_study(workers=2, **kwargs), run_study(pool=cluster, **kwargs)
    assert [(r.params, r.normalized) for r in local.rows] == [
        (r.params, r.normalized) for r in remote.rows]
    assert np.array_equal(local.cross["pid"]["j1"], remote.cross["pid"]["j1"])
    assert np.array_equal(local.landscape["values"], remote.landscape["values"])


class _KillOnFirst(ProgressBar):
    """Kills a worker process that is running a batch as soon as the first task finishes."""

    def __init__(self, pool: DaskPool) -> None:
        super().__init__(io.StringIO())
        self.pool, self.killed = pool, None

    def advance(self, runs: int) -> None:
        super().advance(runs)
        if self.killed is None:
            pids = self.pool.worker_pids()
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                busy = [w for w, keys in self.pool.client.processing().items() if keys]
                if busy:
                    break
                time.sleep(0.05)
            assert busy, "no worker held a batch to kill"
            self.killed = pids[busy[0]]
            os.kill(self.killed, signal.SIGKILL)


def test_a_worker_killed_mid_study_is_survived_with_the_same_result(on_local_pool):
    with DaskPool("local:2") as cluster:
        bar = _KillOnFirst(cluster)
        result = robust_study(CONFIG, SETTINGS, pool=TrackedPool(cluster, progress=bar))
        assert bar.killed is not None
        # the nanny restarted the worker: the killed process is gone from the cluster
        assert bar.killed not in cluster.worker_pids().values()
    _same(result, on_local_pool)


def _free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _listening(port: int) -> bool:
    """Something accepts TCP connections on localhost:``port``."""
    import socket

    with socket.socket() as probe:
        probe.settimeout(1.0)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def test_a_cluster_started_with_dasks_own_commands_runs_the_cli(tmp_path):
    """docs/robust.md's several-machine recipe on one machine: ``dask scheduler``, ``dask worker``,
    then ``sma-rig optimise --cluster tcp://...`` gives the local pool's answer."""
    import json
    import shutil
    import subprocess

    from commands import sma_rig

    dask = shutil.which("dask")
    assert dask, "the dask command comes with dask[distributed]"
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path / "dask.log", "w")  # noqa: SIM115 - closed below
    scheduler = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port",
                                  str(port), "--no-dashboard"], stdout=log, stderr=log)
    workers = subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                "--host", "127.0.0.1", "--no-dashboard"], stdout=log,
                               stderr=log)
    try:
        # the scheduler listening first: the CLI refuses an address nobody answers at once
        wait_for(lambda: scheduler.poll() is not None or _listening(port), timeout=120,
                 what="the dask scheduler to listen")
        assert scheduler.poll() is None, (tmp_path / "dask.log").read_text()
        args = ["optimise", "--frequencies", "0.125,0.25", "--cycles", "1",
                "--population-samples", "2", "--starts", "2", "--max-evaluations", "16",
                "--robust-only", "--json"]
        remote = json.loads(sma_rig(*args, "--cluster", address, timeout=600).stdout)
        local = json.loads(sma_rig(*args, "--workers", "2", timeout=600).stdout)
        assert remote["robust"] == local["robust"]
    finally:
        for process in (workers, scheduler):
            process.send_signal(signal.SIGINT)
        for process in (workers, scheduler):
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        log.close()


def test_plain_optimise_on_a_local_cluster_equals_the_local_pool():
    import json

    from commands import sma_rig

    args = ["optimise", "--cycles", "1", "--starts", "2", "--max-evaluations", "20", "--json"]
    remote = json.loads(sma_rig(*args, "--cluster", "local:2", timeout=600).stdout)
    local = json.loads(sma_rig(*args, "--workers", "2", timeout=600).stdout)
    for key in ("kp", "ki", "kd", "cost", "evaluations"):
        assert remote[key] == local[key], key
