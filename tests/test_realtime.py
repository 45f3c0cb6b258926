"""Realtime mode tells the truth: step k is due at start + k periods (absolute deadlines), the
plant integrates over the time that actually passed, each missed deadline is counted once, and
the period statistics reach the status, the CLI and the bag's run record."""

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from commands import one_line_error, sma_rig

from sma_nodes.core.timing import PeriodStats, sleep_until

MS = 1_000_000


def test_period_stats_count_each_missed_deadline_once():
    """One step 2.5 periods late misses two deadlines and is one late step; the steps after it
    are on time again (lateness is per step, against its own deadline, not the start)."""
    stats = PeriodStats(MS)
    stats.begin(0)
    k = 0
    wakes = {1: 1 * MS + 10_000, 2: 2 * MS + 20_000, 3: 3 * MS + 2_500_000}
    answered = [True, True, False, True, True, True]
    for step in range(6):
        due = stats.deadline(k + 1)
        now = wakes.get(k + 1, due + 5_000)
        k += 1 + stats.step(now, due, answered[step])
    summary = stats.summary()
    assert summary["missed"] == 2 and summary["late"] == 1
    assert summary["steps"] == 6 and k == 8
    assert summary["answered"] == 5 and summary["answered_fraction"] == pytest.approx(5 / 6)
    assert summary["sim_s"] == summary["wall_s"] == pytest.approx((8 * MS + 5_000) * 1e-9)
    assert summary["drift"] == 0.0
    periods = [p * 1e-6 for p in stats.periods]
    assert summary["period"]["max_ms"] == pytest.approx(max(periods))
    assert summary["period_error"]["max_ms"] == pytest.approx(max(abs(p - 1.0) for p in periods))
    assert summary["lateness"]["max_ms"] == pytest.approx(2.5)


def test_sleep_until_never_wakes_before_its_deadline():
    for offset_ns in (-MS, 0, 200_000, 2 * MS):
        deadline = time.monotonic_ns() + offset_ns
        sleep_until(deadline)
        assert time.monotonic_ns() >= deadline


def _mcap_records(bag):
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as stream:
        return {record.name: record.metadata for record in make_reader(stream).iter_metadata()}


def test_process_priority_moves_every_thread_of_the_process_and_back():
    """``set_process_priority``: every thread - one started before, one after - runs
    SCHED_FIFO at the priority, and under normal scheduling again after 0 (a process of its
    own: the test's stays as it is)."""
    code = ("import os, threading\n"
            "from sma_nodes.nodes.base import set_process_priority\n"
            "stop = threading.Event()\n"
            "before = threading.Thread(target=stop.wait); before.start()\n"
            "refused = set_process_priority(7)\n"
            "after = threading.Thread(target=stop.wait); after.start()\n"
            "def policies():\n"
            "    return sorted({(os.sched_getscheduler(int(t)), os.sched_getparam(int(t))"
            ".sched_priority) for t in os.listdir('/proc/self/task')})\n"
            "on = policies(); set_process_priority(0); off = policies(); stop.set()\n"
            "print(refused is None, len(os.listdir('/proc/self/task')), on, off)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    if out.startswith("False"):
        pytest.skip("SCHED_FIFO refused here (no privilege)")
    assert f"[({os.SCHED_FIFO}, 7)] [({os.SCHED_OTHER}, 0)]" in out


@pytest.mark.parametrize("options", [["--compose"], ["--timing", "timer"],
                                     ["--priority", "5"]])
def test_cli_realtime_run_reports_its_period_statistics(domain, tmp_path, options):
    """``sma-rig rig --realtime`` (the nodes on the wall clock, composed or as processes): its
    JSON has the step period, answer latency, missed/late samples and drift, consistent with
    one another, and the bag (written by the recorder, read with the mcap library) holds the
    same statistics in its run record next to the messages of the run."""
    bag = tmp_path / "rt"
    out = sma_rig("rig", "--realtime", "--step", "--duration", "1.5", "--json", "--bag",
                  str(bag), *options, timeout=300)
    summary = json.loads(out.stdout)
    stats = summary["realtime"]
    assert summary["timing"] == ("timer" if "timer" in options else "thread")
    # every deadline up to the last step was either stepped or counted as missed (a stall of
    # the loaded machine shows as missed deadlines, never as lost sim time)
    assert abs(stats["steps"] + stats["missed"] - stats["wall_s"] * 1000) <= 1
    assert stats["sim_s"] >= 1.5 and abs(stats["drift"]) < 1e-9  # integrates the wall time
    assert stats["sim_s"] == pytest.approx(stats["wall_s"])
    assert 0 <= stats["answered"] <= stats["steps"]
    assert stats["late"] <= stats["steps"]
    for group in ("period", "period_error", "lateness"):  # an rclpy timer may fire early
        assert stats[group]["p50_ms"] <= stats[group]["p99_ms"] <= stats[group]["max_ms"]
    assert stats["period"]["p50_ms"] > 0.0 and stats["period_error"]["p50_ms"] >= 0.0
    if stats["answered"]:
        assert stats["answer_latency"]["p50_ms"] > 0
    assert summary["messages"]["contraction"] == stats["steps"] + 1  # sample 0 and each step
    records = _mcap_records(bag)
    assert json.loads(records["sma_nodes.realtime"]["steps"]) == stats["steps"]
    if "--priority" in options:
        assert summary["priority"] == 5
    assert json.loads(records["sma_nodes.realtime"]["period"]) == stats["period"]
    assert json.loads(records["sma_nodes.run"]["config"])


def test_cli_realtime_refuses_bad_options(tmp_path):
    one_line_error(sma_rig("rig", "--realtime", "--priority", "120", "--bag",
                           str(tmp_path / "x"), ok=False), "--priority 120")
    one_line_error(sma_rig("rig", "--realtime", "--attach", "/rig1", "--bag",
                           str(tmp_path / "y"), ok=False), "--attach")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def _policies(pid: int) -> set[tuple[int, int]]:
    """(policy, priority) of every thread of process ``pid``."""
    found = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(ProcessLookupError):  # a thread that just ended
            found.add((os.sched_getscheduler(int(tid)),
                       os.sched_getparam(int(tid)).sched_priority))
    return found


def test_a_prioritised_rig_runs_its_plant_and_controller_processes_fifo(domain, tmp_path):
    """``priority=5`` with node processes: the controller's process is SCHED_FIFO at 4 in
    every thread while active, the plant's during the run only (normal again after it), both
    send through Fast DDS's asynchronous thread; the reference stays as it was."""
    from sma_nodes.core import Gains, RunConfig, Scheme, Step
    from sma_nodes.ros.rig import Rig

    probe = subprocess.run([sys.executable, "-c", "from sma_nodes.nodes.base import "
                            "set_process_priority as s; print(s(1) is None)"],
                           capture_output=True, text=True, check=True).stdout
    if "True" not in probe:
        pytest.skip("SCHED_FIFO refused here (no privilege)")
    config = RunConfig(Step(0.5), Gains(7.9383, 4.4434, 2.0528), Scheme("fd", dt=1e-3))
    with Rig(config, mode="realtime", priority=5, timeout=30.0) as rig:
        pids = {name: process.pid for name, process in rig.processes.items()}
        environ = {name: Path(f"/proc/{pid}/environ").read_bytes() for name, pid in pids.items()}
        seen, done = set(), threading.Event()

        def watch():  # the plant's threads while the run goes
            while not done.is_set():
                seen.update(_policies(pids["plant"]))
                done.wait(0.01)

        watcher = threading.Thread(target=watch)
        watcher.start()
        try:
            stats = rig.run_realtime(bag=tmp_path / "run")["realtime"]
        finally:
            done.set()
            watcher.join()
        assert (os.SCHED_FIFO, 4) in seen and (os.SCHED_FIFO, 5) in seen  # the timing thread
        assert _policies(pids["controller"]) == {(os.SCHED_FIFO, 4)}  # active: answering
        assert _policies(pids["plant"]) == {(os.SCHED_OTHER, 0)}  # back after the run
        assert _policies(pids["reference"]) == {(os.SCHED_OTHER, 0)}
    assert stats["steps"] > 0
    for name in ("plant", "controller"):
        assert b"RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS" in environ[name], name
    assert b"RMW_FASTRTPS_PUBLICATION_MODE" not in environ["reference"]


def test_a_failing_realtime_step_fails_the_run_at_once_and_names_why(domain, tmp_path,
                                                                     monkeypatch):
    """An exception inside the plant's timing thread (here the model's step, from its 100th
    call on) ends the run as failed, naming the error, at once. Before, the thread died, the
    run stayed "running" until the rig's timeout, and a prioritised process kept its
    priority."""
    from sma_nodes.core import Gains, Plant, RunConfig, Scheme, Step
    from sma_nodes.errors import SmaError
    from sma_nodes.ros.compose import ComposedRig

    calls = {"n": 0}
    step = Plant.step

    def failing(self, *args):
        calls["n"] += 1
        if calls["n"] >= 100:
            raise FloatingPointError("injected")
        return step(self, *args)

    monkeypatch.setattr(Plant, "step", failing)
    config = RunConfig(Step(30.0), Gains(7.9383, 4.4434, 2.0528), Scheme("fd", dt=1e-3))
    with ComposedRig(config, mode="realtime", timeout=60.0) as rig:
        began = time.monotonic()
        with pytest.raises(SmaError, match=r"realtime step \d+ failed: FloatingPointError: "
                                           "injected"):
            rig.run_realtime(bag=tmp_path / "run")
        assert time.monotonic() - began < 15.0  # not the 30 s run, nor the 60 s timeout
        plant = rig.components["plant"]
        assert plant.state == "failed" and plant.thread is None
