"""Fault injection: ``kill -9`` of each process of a graph run (plant, controller, reference,
the runner itself) at a seeded random moment of the run. Every run ends within a bound, names
what died, leaves no process behind and leaves a bag that can be read.

``SMA_FAULT_KILLS`` kills per process (default 1; benchmarks/README.md's figures: 3).
``SMA_FAULT_SEED`` the seed (default 12).
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import time
from pathlib import Path

import pytest
from commands import one_line_error, sma_rig
from processes import Command, wait_for

from sma_nodes.bags.reader import read_bag
from sma_nodes.core import RunConfig, SquareWave, simulate
from sma_nodes.errors import BagError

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


def recovered(bag) -> str:
    """`sma-rig bag recover` rebuilds the unfinished bag; `evaluate` scores its whole cycles as
    a run of that many cycles in process (or says there is no whole cycle to score)."""
    if not list(bag.glob("*.mcap")):
        return "killed before the recorder wrote anything"
    if (bag / "metadata.yaml").exists():  # written last: killed after the run, nodes stopping
        return "bag finished before the kill: " + complete(bag)
    report = json.loads(sma_rig("bag", "recover", str(bag), "--json").stdout)
    fixed = Path(report["bag"])
    assert not read_bag(fixed).truncated
    scored = sma_rig("evaluate", str(fixed), "--json", ok=False)
    if scored.returncode == 2:
        one_line_error(scored, "nothing to score")
        return f"recovered {report['messages']} messages, no whole cycle"
    assert scored.returncode == 0, scored.stderr
    summary = json.loads(scored.stdout)
    cycles = summary["reference"]["cycles"]
    alone = simulate(RunConfig(SquareWave(0.25, cycles))).costs
    assert summary["j1"] == pytest.approx(alone.j1, rel=1e-12), (summary, alone)
    return (f"recovered {report['messages']} messages, {cycles} whole cycle(s) scored "
            "= in process")


def complete(bag) -> str:
    """A run that ended well despite the kill recorded all of itself: its finished bag scores
    all its cycles as the same run in process does."""
    assert not read_bag(bag).truncated
    summary = json.loads(sma_rig("evaluate", str(bag), "--json").stdout)
    assert summary["reference"]["cycles"] == 4, summary
    alone = simulate(RunConfig(SquareWave(0.25, 4))).costs
    assert summary["j1"] == pytest.approx(alone.j1, rel=1e-12), (summary, alone)
    return "finished bag, 4 cycles scored = in process"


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
        if pid is None:  # the run ended between the two looks: its nodes are stopping
            assert command.wait(ENDS_WITHIN_S) == 0, command.stderr()
            return f"finished (nodes stopped) before the kill at {delay:.2f} s"
        killed = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        if victim == "runner":
            command.wait(10)
            wait_for(lambda: not command.nodes(), ENDS_WITHIN_S,
                     "the nodes to follow their runner")
            took = time.monotonic() - killed
            # the runner could not clean up: its node logs are the only thing left in tmp
            assert all(name.startswith("sma_rig_logs_") for name in command.leftover_temp())
            return f"killed at {delay:.2f} s, nodes gone {took:.1f} s later, " + recovered(bag)
        status = command.wait(ENDS_WITHIN_S)
        took = time.monotonic() - killed
        if status == 0:  # the kill came after the last step, while the nodes were stopping
            assert not command.nodes()
            return f"killed at {delay:.2f} s after the run's end: " + complete(bag)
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


def recorded_steps(bag: Path) -> int:
    """Reference samples in the complete chunks of a bag still being written (0 before any)."""
    try:
        return read_bag(bag, allow_truncated=True).topic("reference").count()
    except BagError:  # no file, no chunk or no reference message yet
        return 0


@pytest.mark.timeout(600)
def test_a_run_stopped_by_a_signal_scores_its_whole_cycles(domain, tmp_path):
    """SIGTERM or SIGINT to the runner at seeded moments of a 16-cycle run (the bag grown to a
    random size, in cycles 2-4): the bag is finished, and ``evaluate`` scores its whole cycles,
    saying so, equal to the in-process run of that many cycles (to 1e-12); the last sample
    whose pair is missing is dropped, never an error."""
    rng = random.Random(f"{SEED}-stopped")
    steps_per_cycle = 2200  # 4 s at the thesis's 1.8 ms step
    for k, sig in enumerate((signal.SIGTERM, signal.SIGINT, signal.SIGTERM)):
        work = tmp_path / f"run{k}"
        work.mkdir()
        bag = work / "run"
        # 16 cycles, stopped in cycles 2-4: the bag's complete chunks lag the run, and under
        # load an 8-cycle run had finished its steps when the signal came (all 8 scored)
        command = Command(work, "rig", "--frequency", "0.25", "--cycles", "16", "--timeout",
                          "30", "--bag", str(bag))
        try:
            # in cycles 2-4, counted in the bag itself (its size per cycle depends on chunking)
            steps = rng.uniform(1.2, 3.5) * steps_per_cycle
            wait_for(lambda c=command, b=bag, n=steps: c.process.poll() is not None
                     or recorded_steps(b) > n, timeout=240, what="the bag to grow", poll=0.1)
            assert command.process.poll() is None, command.stderr()
            command.signal(sig)
            assert command.wait(60) == 128 + sig, command.stderr()
            assert command.error_lines() == [f"sma-rig rig: stopped by {sig.name}"]
        finally:
            command.reap()
        summary = json.loads(sma_rig("evaluate", str(bag), "--json").stdout)
        cycles = summary["reference"]["cycles"]
        # the samples scored: the reference's paired with the wire's true contraction (each
        # topic's recorder subscription may lag the others when the run is stopped)
        recorded = read_bag(bag)
        paired = min(recorded.topic("reference").count(),
                     recorded.topic("wire/contraction").count())
        assert 1 <= cycles < 16 and cycles == (paired - 1) // steps_per_cycle
        assert summary["inferred"]["partial"].startswith("a run stopped at t = ")
        assert summary["inferred"]["partial"].endswith(
            f"its {cycles} whole cycle(s), the first {cycles * steps_per_cycle + 1} of "
            f"{paired} samples "
            "(the run record's run had 16)")
        alone = simulate(RunConfig(SquareWave(0.25, cycles))).costs
        for name in ("j1", "j2", "j3"):
            assert summary[name] == pytest.approx(getattr(alone, name), rel=1e-12, abs=0)
