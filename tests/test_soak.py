"""Soak: consecutive runs on one Rig, new gains each time. No process (runner, plant,
controller, reference) grows in resident memory, open files or threads beyond the bounds
below, and every run equals the in-process core for its gains (hence a fresh run) exactly.

``SMA_SOAK_RUNS`` runs (default 30; the issue's and benchmarks/README.md's figure: 1,000).
"""

from __future__ import annotations

import os
import random

import pytest
from processes import stats

from sma_nodes.core import Gains, RunConfig, Scheme, SquareWave, simulate
from sma_nodes.ros.rig import Rig

RUNS = int(os.environ.get("SMA_SOAK_RUNS", "30"))
WARM_UP = max(3, min(20, RUNS // 5))  # first-use caches, DDS discovery, allocator pools
CONFIG = RunConfig(SquareWave(2.0, 1), Gains(1.0, 0.1, 0.1), Scheme("fd", dt=0.005))
# bounds from the end of the warm-up to the last run, per process
RSS_BOUND = 16 * 2**20  # bytes, whatever the number of runs (measured: ~3 kB a run)
FDS_BOUND = 0  # not one file descriptor more
THREADS_BOUND = 0  # not one thread more


def gains(rng: random.Random) -> Gains:
    return Gains(rng.uniform(0, 20), rng.uniform(0, 12), rng.uniform(0, 12))


@pytest.mark.timeout(300 + 10 * RUNS)  # ~1-3 s a run on this shared machine
def test_runs_on_one_rig_leak_nothing_and_equal_fresh_runs(domain):
    rng = random.Random(1000)
    with Rig(CONFIG) as rig:
        pids = {"runner": os.getpid(), **{n: p.pid for n, p in rig.processes.items()}}
        before = None
        for k in range(RUNS):
            g = gains(rng)
            result = rig.run(g)
            local = simulate(CONFIG.with_gains(g))
            assert result.steps == local.steps
            for key, value in local.costs.as_dict().items():
                if value is not None:
                    assert getattr(result.costs, key) == pytest.approx(value, rel=1e-12,
                                                                       abs=1e-15), (k, g, key)
            if k + 1 == WARM_UP:
                before = {name: stats(pid) for name, pid in pids.items()}
        after = {name: stats(pid) for name, pid in pids.items()}
        assert {n: p.pid for n, p in rig.processes.items()} == {
            n: pid for n, pid in pids.items() if n != "runner"}  # never restarted
    growth = {name: {key: after[name][key] - before[name][key] for key in after[name]}
              for name in pids}
    print(f"\nsoak: {RUNS} runs ({RUNS - WARM_UP} after warm-up), growth per process: "
          + "; ".join(f"{name} rss {d['rss'] / 2**20:+.1f} MiB fds {d['fds']:+d} "
                      f"threads {d['threads']:+d}" for name, d in growth.items()))
    for name, d in growth.items():
        assert d["rss"] <= RSS_BOUND, (name, growth)
        assert d["fds"] <= FDS_BOUND, (name, growth)
        assert d["threads"] <= THREADS_BOUND, (name, growth)
    # the last gains once more on a fresh rig: equal to the soaked one's run to the bit
    fresh = Rig(CONFIG)
    try:
        again = fresh.run(g)
    finally:
        fresh.close()
    assert again.costs.as_dict() == result.costs.as_dict()
    assert (again.trajectory.current == result.trajectory.current).all()
