"""Fault injection: ``kill -9`` of each process of a graph run (plant, controller, reference,
the runner itself) at a seeded random moment of the run. Every run ends within a bound, names
what died, leaves no process behind and leaves a bag that can be read.

``SMA_FAULT_KILLS`` kills per process (default 1; the README's figures: 3).
``SMA_FAULT_SEED`` the seed (default 12).
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import time

import pytest
from processes import Command, wait_for

from sma_nodes.bag import read_bag

KILLS = int(os.environ.get("SMA_FAULT_KILLS", "1"))
SEED = int(os.environ.get("SMA_FAULT_SEED", "12"))
VICTIMS = ("plant", "controller", "reference", "runner")
# 8,800 steps; a peer timeout long enough for a loaded machine (a dead node is seen at once)
RUN = ["--frequency", "0.25", "--cycles", "4", "--timeout", "30"]
ENDS_WITHIN_S = 60.0  # after the kill: the runner reports (node killed) / the nodes go (runner)
KILL_WITHIN_S = 8.0  # the kill comes up to this long after the recorder opened the bag


@pytest.mark.parametrize("victim", VICTIMS)
@pytest.mark.timeout(300 + 120 * KILLS)  # a run each: ~15-40 s on this shared machine
def test_kill_9_of_any_process_of_a_graph_run(domain, tmp_path, victim):
    rng = random.Random(f"{SEED}-{victim}")
    outcomes = []
    for k in range(KILLS):
        work = tmp_path / f"run{k}"
        work.mkdir()
        outcomes.append(kill_during_a_run(work, victim, rng.uniform(0.0, KILL_WITHIN_S)))
    print(f"\n{victim}: {KILLS} kills: " + "; ".join(outcomes))


def message_count(bag) -> int:
    return sum(channel.count() for channel in bag.channels.values())


def kill_during_a_run(work, victim: str, delay: float) -> str:
    bag = work / "bag"
    command = Command(work, "rig", *RUN, "--bag", str(bag))
    try:
        wait_for(lambda: command.process.poll() is not None or list(bag.glob("*.mcap")),
                 timeout=180, what="the recorder to open the bag")
        assert command.process.poll() is None, command.stderr()
        deadline = time.monotonic() + delay
        wait_for(lambda: command.process.poll() is not None or time.monotonic() > deadline,
                 timeout=delay + 5, what="the moment to kill")
        if command.process.poll() is not None:
            return f"finished before the kill at {delay:.2f} s"
        pid = command.pid if victim == "runner" else command.node_pid(victim)
        assert pid is not None, (victim, command.nodes())
        killed = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        if victim == "runner":
            command.wait(10)
            wait_for(lambda: not command.nodes(), ENDS_WITHIN_S,
                     "the nodes to follow their runner")
            took = time.monotonic() - killed
            # TODO(i11): `sma-rig bag recover` + `evaluate` here, once they exist
            messages = message_count(read_bag(bag, allow_truncated=True))
            # the runner could not clean up: its node logs are the only thing left in tmp
            assert all(name.startswith("sma_rig_logs_") for name in command.leftover_temp())
            return (f"killed at {delay:.2f} s, nodes gone {took:.1f} s later, unfinished bag "
                    f"read: {messages} messages")
        status = command.wait(ENDS_WITHIN_S)
        took = time.monotonic() - killed
        lines = command.error_lines()
        assert status == 2 and len(lines) == 1, (status, command.stderr())
        assert f"the {victim} node was killed by SIGKILL" in lines[0], lines
        assert "node logs kept in" in lines[0]
        assert not command.nodes()
        if bag.exists():
            got = f"finished bag: {message_count(read_bag(bag))} messages"  # by the runner
        else:
            got = "no bag (killed before the run began: nothing recorded)"
        return f"killed at {delay:.2f} s, reported {took:.1f} s later, {got}"
    finally:
        command.reap()
        for folder in command.tmp.glob("sma_rig_logs_*"):
            shutil.rmtree(folder)
