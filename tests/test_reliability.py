"""Issue 12's probes, each as a test: one line and status 2 for bad input, nothing overwritten,
SIGTERM handled as SIGINT (bag finished, nodes stopped, 130/143), nothing left running or
lying in the temp dir."""

from __future__ import annotations

import json
import random
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
from commands import one_line_error, sma_rig
from conftest import REPO
from processes import Command, wait_for

from sma_nodes import cli
from sma_nodes.bags.reader import read_bag

SAMPLE_BAG = REPO / "bags" / "sample_run"
FAST = ["--frequency", "2", "--cycles", "1", "--scheme", "fd", "--dt", "0.01"]


def run_cli(capsys, *args: str) -> tuple[int, list[str]]:
    """``sma-rig ARGS`` in process: (status, stderr lines)."""
    try:
        status = cli.main(list(args))
    except SystemExit as done:  # argparse's own errors
        status = done.code
    return status, capsys.readouterr().err.strip().splitlines()


def assert_one_line(status_lines, fragment: str) -> None:
    status, lines = status_lines
    assert status == 2 and len(lines) == 1 and fragment in lines[0], (status, lines)


# ---------------------------------------------------------------- bad input: one line, status 2

@pytest.mark.parametrize(("args", "message"), [
    (["optimise", "--start", "1,2"], "--start = '1,2': takes KP,KI,KD"),
    (["optimise", "--start", "1,x,2"], "--start = '1,x,2': takes KP,KI,KD"),
    (["optimise", "--start", "1,2,-3"], "--start kd = -3.0: must be in [0, 1000]"),
    (["optimise", "--max-evaluations", "0"], "max_evaluations = 0: must be a whole number >= 1"),
    (["optimise", "--starts", "0"], "starts = 0: must be a whole number >= 1"),
    (["optimise", "--workers", "0"], "workers = 0: must be >= 1"),
    (["optimise", "--workers", "-1"], "workers = -1: must be >= 1"),
    (["study", "--workers", "0"], "workers = 0: must be >= 1"),
    (["evaluate", "no/such/bag"], "no/such/bag"),
])
def test_bad_options_give_one_line_naming_the_option_and_value(capsys, tmp_path, args, message):
    assert_one_line(run_cli(capsys, *args), message)


MCAP = next(SAMPLE_BAG.glob("*.mcap"))
ROBUST = ["optimise", *FAST, "--frequencies", "1,2", "--workers", "1"]


@pytest.mark.parametrize(("args", "message"), [
    # a topic of the wrong type, by name
    (["evaluate", str(SAMPLE_BAG), "--contraction-topic", "/clock"],
     "the contraction topic /clock is rosgraph_msgs/msg/Clock, not std_msgs/msg/Float64"),
    (["evaluate", str(SAMPLE_BAG), "--reference-topic", "/clock"],
     "the reference topic /clock is rosgraph_msgs/msg/Clock"),
    # identify: one bag twice; options checked before any bag is read; outputs before work
    (["identify", str(SAMPLE_BAG), str(SAMPLE_BAG)], "again (each bag counts once)"),
    (["identify", str(SAMPLE_BAG), f"{SAMPLE_BAG}/"], "again (each bag counts once)"),
    (["identify", str(SAMPLE_BAG), str(MCAP)], "again (each bag counts once)"),
    (["identify", str(SAMPLE_BAG), "--starts", "0"], "starts = 0: must be a whole number >= 1"),
    (["identify", str(SAMPLE_BAG), "--seed", "-5"], "seed = -5: must be a whole number >= 0"),
    (["identify", str(SAMPLE_BAG), "--max-evaluations", "0"], "max_evaluations = 0: must be"),
    (["identify", str(SAMPLE_BAG), "--max-step", "0"], "max_step = 0.0: must be in [1e-06, 10]"),
    (["identify", str(SAMPLE_BAG), "--report", "existing.txt"],
     "--report existing.txt: exists and is not a folder"),
    (["identify", str(SAMPLE_BAG), "--out", "existing.txt"],
     "existing.txt exists: not overwritten"),
    (["identify", str(SAMPLE_BAG), "--wire", "big.yaml"], "big.yaml: 2,097,152 bytes: too big"),
    # robust tuning: bounded population, workers; duplicates
    ([*ROBUST, "--population-samples", "1000000000"],
     "population-samples = 1000000000: must be a whole number in [1, 1,000]"),
    ([*ROBUST, "--cluster", "local:1000000"], "cluster = 'local:1000000': local:N needs 1 <= N"),
    ([*ROBUST, "--cluster", "tcp://127.0.0.1:1"],
     "cluster = 'tcp://127.0.0.1:1': no Dask scheduler answers there"),
    ([*ROBUST, "--frequencies", "0.25,0.25"], "frequencies = 0.25: is listed twice"),
    ([*ROBUST, "--seed", "-5"], "seed = -5: must be a whole number >= 0"),
    ([*ROBUST, "--population", "big.yaml"], "too big for a population file"),
    (["optimise", *FAST, "--seed", "-5"], "seed = -5: must be a whole number >= 0"),
    # empty values are refused, never taken as "not given"
    ([*ROBUST, "--frequencies", ""], "argument --frequencies: '': an empty value"),
    (["simulate", *FAST, "--csv", ""], "argument --csv: '': an empty value"),
    (["simulate", *FAST, "--bag", ""], "argument --bag: '': an empty value"),
    (["simulate", *FAST, "--wire", ""], "argument --wire: '': an empty value"),
    (["rig", *FAST, "--bag", ""], "argument --bag: '': an empty value"),
    (["optimise", *FAST, "--journal", ""], "argument --journal: '': an empty value"),
    (["params", "--out", ""], "argument --out: '': an empty value"),
    (["identify", str(SAMPLE_BAG), "--report", ""], "argument --report: '': an empty value"),
    (["evaluate", ""], "argument bag: '': an empty value"),
    (["bag", "layout", "--namespace", "bad ns!"], "argument --namespace: 'bad ns!': not a ROS"),
    (["bag", "layout", "--namespace", ""], "argument --namespace: '': an empty value"),
    (["simulate", *FAST, "--backend", "graph", "--attach", "bad ns!"],
     "argument --attach: 'bad ns!': not a ROS namespace"),
    # bag recover names the file it was given
    (["bag", "recover", "garbage"], "garbage: not an MCAP file"),
    (["bag", "recover", str(MCAP)], f"{MCAP}: the bag is complete (its footer)"),
    # numbers: -inf is a value, 1e400 does not fit a double
    (["simulate", *FAST, "--frequency", "-inf"], "SquareWave.frequency = -inf"),
    (["simulate", *FAST, "--amplitude", "1e400"], "--amplitude: '1e400': out of the range"),
    (["rig", *FAST, "--priority", "100"], "--priority 100: must be in [0, 99]"),
    (["simulate", *FAST, "--wire", "/dev/zero"], "/dev/zero: not a regular file"),
    # found by the sweep: options a run does not use, study's, outputs in missing folders
    (["simulate", *FAST, "--duration", "-1"], "duration = -1.0: must be in [0.001"),
    (["simulate", *FAST, "--timeout", "nan"], "timeout = nan: must be in [0.01, 3600] s"),
    (["optimise", *FAST, "--start", "-1,0,0"], "--start kp = -1.0: must be in [0, 1000]"),
    (["optimise", *FAST, "--journal", "."], "--journal .: is a folder"),
    (["optimise", *FAST, "--journal", "nodir/j.jsonl"], "the folder nodir does not exist"),
    ([*ROBUST, "--plot", "nodir/x.png"], "--plot nodir/x.png: the folder nodir does not exist"),
    (["study", "--starts", "0"], "starts = 0: must be a whole number >= 1"),
    (["study", "--seed", "-5"], "seed = -5: must be a whole number >= 0"),
    (["study", "--cycles", "0"], "cycles = 0: must be a whole number >= 1"),
    (["study", "--e-star", "-1"], "e_star = -1.0: must be > 0"),
    (["bag", "layout", "--out", "nodir/x.json"], "--out nodir/x.json: No such file"),
    (["identify", str(SAMPLE_BAG), "--fit", "x2,x2"], "--fit = 'x2,x2': names x2 twice"),
    (["identify", str(SAMPLE_BAG), "--out", "nodir/w.yaml"], "the folder nodir does not exist"),
    (["main", *FAST, "--bag-dir", "existing.txt"], "bag_dir = 'existing.txt': exists and is not"),
    (["optimise", *FAST, "--bounds", "kp=5:1"], "bounds = 'kp=5:1': kp.high = 1.0: must be >"),
])
def test_bad_input_is_refused_before_any_work(capsys, tmp_path, monkeypatch, args, message):
    """Issue 29's sweep, each case: one line naming the option and the value, status 2, and
    nothing written into the working folder (no wire file, plot, bags/ or run folder)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing.txt").write_text("precious\n")
    (tmp_path / "garbage").write_bytes(bytes(range(256)) * 2)
    (tmp_path / "big.yaml").write_text("wire:\n  convection: 80.0\n" + "#" * (2 << 20))
    with open(tmp_path / "big.yaml", "r+") as handle:  # exactly 2 MiB
        handle.truncate(2 << 20)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert_one_line(run_cli(capsys, *args), message)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "existing.txt").read_text() == "precious\n"


def test_a_refused_cluster_address_answers_within_5_s(capsys):
    """A port nobody listens on is refused at once (a TCP probe), not after Dask's 30 s of
    connect retries; measured in process (the interpreter's start-up comes on top)."""
    began = time.monotonic()
    assert_one_line(run_cli(capsys, *ROBUST, "--cluster", "tcp://127.0.0.1:1"),
                    "no Dask scheduler answers there (Connection refused)")
    assert time.monotonic() - began < 5.0
    began = time.monotonic()
    assert_one_line(run_cli(capsys, "study", "--cluster", "tcp://127.0.0.1:1"),
                    "no Dask scheduler answers there")
    assert time.monotonic() - began < 5.0


def test_a_replay_nobody_listens_to_ends_with_one_line_saying_how_long(domain):
    began = time.monotonic()
    result = sma_rig("replay", str(SAMPLE_BAG), "--timeout", "1", ok=False)
    one_line_error(result, "waited 1 s (timeout) for 1 subscriber(s) on each topic: none on")
    assert time.monotonic() - began < 60


def journal_header(tmp_path, capsys) -> list[str]:
    """A real journal's lines: a one-start, five-evaluation optimisation."""
    path = tmp_path / "good.jsonl"
    args = ["optimise", *FAST, "--starts", "1", "--max-evaluations", "5", "--journal", str(path)]
    assert run_cli(capsys, *args)[0] == 0
    return path.read_text().splitlines(), args[:-1]


def test_bad_journal_lines_are_refused_naming_file_and_line(capsys, tmp_path):
    lines, args = journal_header(tmp_path, capsys)
    cases = {
        "number.jsonl": ([*lines[:2], "5", *lines[2:]], ":3: not a journal entry ('5')"),
        "cut_header.jsonl": ([lines[0][:25]], ":1: not a journal header"),
        "list.jsonl": ([*lines[:1], '{"gains": [1, 2], "cost": 3}', *lines[1:]],
                       ":2: not a journal entry"),
        "header_only_number.jsonl": (["5"], ":1: not a journal header ('5')"),
    }
    for name, (content, fragment) in cases.items():
        path = tmp_path / name
        path.write_text("\n".join(content) + "\n")
        before = path.read_bytes()
        assert_one_line(run_cli(capsys, *args, str(path)), f"{path}{fragment}")
        assert path.read_bytes() == before  # refused: nothing appended
    binary = tmp_path / "binary.jsonl"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    assert_one_line(run_cli(capsys, *args, str(binary)), f"{binary}: not a journal")


def test_a_journal_cut_by_a_crash_resumes(capsys, tmp_path):
    """The last line cut short (a crash while writing it) is evaluated again, not refused."""
    lines, args = journal_header(tmp_path, capsys)
    path = tmp_path / "cut.jsonl"
    path.write_text("\n".join([*lines[:-1], lines[-1][:10]]))
    status = cli.main([*args, str(path), "--json"])
    assert status == 0
    assert json.loads(capsys.readouterr().out)["reused_from_journal"] == len(lines) - 2
    again = path.read_text().splitlines()
    assert again[:-1] == lines[:-1] and again[-1] == lines[-1]  # cut line evaluated again


# ---------------------------------------------------------------- never destroy data

def test_existing_outputs_are_refused_unless_forced(capsys, tmp_path):
    csv, out = tmp_path / "run.csv", tmp_path / "rig.yaml"
    for path in (csv, out):
        path.write_text("precious\n")
    assert_one_line(run_cli(capsys, "simulate", *FAST, "--csv", str(csv)),
                    f"--csv {csv}: exists; choose a new path (or add --force")
    assert_one_line(run_cli(capsys, "params", "--out", str(out)), f"--out {out}: exists")
    mcap = next(SAMPLE_BAG.glob("*.mcap"))
    before = mcap.read_bytes()
    assert_one_line(run_cli(capsys, "simulate", *FAST, "--csv", str(mcap)), "exists")
    assert_one_line(run_cli(capsys, "simulate", *FAST, "--bag", str(SAMPLE_BAG)),
                    f"--bag {SAMPLE_BAG}: exists and is not empty")
    assert_one_line(run_cli(capsys, "simulate", *FAST, "--csv", str(tmp_path)), "is a folder")
    assert mcap.read_bytes() == before
    assert csv.read_text() == out.read_text() == "precious\n"
    # refused before anything is written: a bad run with a new --csv leaves no file
    assert_one_line(run_cli(capsys, "simulate", "--kp", "-1", "--csv", str(tmp_path / "new.csv")),
                    "Gains.kp = -1.0")
    assert not (tmp_path / "new.csv").exists()
    # the user's --force replaces a file (never a folder)
    assert run_cli(capsys, "simulate", *FAST, "--csv", str(csv), "--force")[0] == 0
    assert csv.read_text().startswith("t,r,y,T,i\n")
    assert run_cli(capsys, "params", "--out", str(out), "--force")[0] == 0
    assert "plant:" in out.read_text()
    report = tmp_path / "report"
    report.mkdir()
    (report / "notes.md").write_text("mine")
    assert_one_line(run_cli(capsys, "study", "--out", str(report)),
                    f"--out {report}: exists and is not empty")


def test_per_run_folders_are_unique_even_when_started_together(tmp_path):
    from sma_nodes.files import new_folder

    (tmp_path / "optimise_x").mkdir()
    (tmp_path / "optimise_x" / "evaluation_00001").mkdir()
    made: list = []
    threads = [threading.Thread(target=lambda: made.append(new_folder(tmp_path, "optimise_x")))
               for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(set(made)) == 8 and tmp_path / "optimise_x" not in made
    assert (tmp_path / "optimise_x" / "evaluation_00001").is_dir()  # untouched


def test_a_refused_graph_run_starts_no_node_and_creates_nothing(tmp_path):
    """An existing --bag, an existing --csv: refused before any node or folder exists."""
    bag = tmp_path / "run1"
    bag.mkdir()
    (bag / "keep.txt").write_text("mine")
    (tmp_path / "x.csv").write_text("mine")
    for args, fragment in ((["--bag", str(bag)], f"--bag {bag}: exists and is not empty"),
                           (["--csv", str(tmp_path / "x.csv")], "exists")):
        command = Command(tmp_path, "rig", *FAST, *args)
        assert command.wait(120) == 2
        assert len(command.error_lines()) == 1 and fragment in command.error_lines()[0]
        assert command.leftover_temp() == [] and not command.nodes()
    assert (bag / "keep.txt").read_text() == "mine" and not (tmp_path / "bags").exists()


def test_a_run_that_fails_before_recording_leaves_no_bag_folder(tmp_path):
    """No rig answers (nodes gone, wrong namespace): one line, no bag folder, so the same
    --bag can be used at once."""
    bag = tmp_path / "run1"
    command = Command(tmp_path, "rig", *FAST, "--attach", "/nobody_here", "--timeout", "1",
                      "--bag", str(bag))
    assert command.wait(180) == 2
    lines = command.error_lines()
    assert len(lines) == 1 and "timed out after 1 s waiting for the plant" in lines[0], lines
    assert not bag.exists() and command.leftover_temp() == []


def test_graph_evaluations_never_replace_an_existing_bag_and_logs_go_after_a_clean_run(
        domain, tmp_path):
    from sma_nodes.app.optimise import GraphCost
    from sma_nodes.core import Gains, RunConfig, Scheme, SquareWave
    from sma_nodes.errors import SmaError
    from sma_nodes.ros.rig import Rig

    config = RunConfig(SquareWave(2.0, 1), Gains(1.0, 0.1, 0.1), Scheme("fd", dt=0.01))
    folder = tmp_path / "optimise_x"
    (folder / "evaluation_00001").mkdir(parents=True)
    (folder / "evaluation_00001" / "old.mcap").write_bytes(b"old data")
    with Rig(config) as rig:
        logs = rig.log_dir
        cost = GraphCost(rig, "j1", folder)
        with pytest.raises(SmaError, match="evaluation_00001: exists and is not empty"):
            cost(config.gains)
        assert (folder / "evaluation_00001" / "old.mcap").read_bytes() == b"old data"
        assert cost(config.gains) > 0  # the rig is still fine: evaluation_00002
        assert logs.is_dir()
    assert not logs.exists()  # removed after a clean close


def test_a_failed_rig_keeps_its_logs_and_names_them(domain):
    from sma_nodes.core import Gains, RunConfig, SquareWave
    from sma_nodes.errors import SmaError
    from sma_nodes.ros.rig import Rig

    with pytest.raises(SmaError) as failure, Rig(RunConfig(SquareWave(0.05, 2),
                                                           Gains(1.0, 0.1, 0.1)),
                                                 timeout=3.0) as rig:
        rig.processes["controller"].kill()
        rig.run()
    message = str(failure.value)
    assert "controller" in message and f"node logs kept in {rig.log_dir}" in message
    assert (rig.log_dir / "controller.log").exists()
    shutil.rmtree(rig.log_dir)


# ---------------------------------------------------------------- signals

def wait_until_recording(command: Command, bag, what: str) -> None:
    """Data is flowing: the bag's file has grown past its header (a chunk is written)."""
    wait_for(lambda: command.process.poll() is not None or (
        any(f.stat().st_size > 2000 for f in bag.glob("*.mcap")) if bag.is_dir() else False),
        timeout=180, what=what)
    assert command.process.poll() is None, command.stderr()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signalled_rig_finishes_its_bag_and_stops_its_nodes(domain, tmp_path, sig):
    bag = tmp_path / "run1"
    command = Command(tmp_path, "rig", "--cycles", "8", "--bag", str(bag))
    try:
        wait_until_recording(command, bag, "the rig to record")
        nodes = command.nodes()
        assert len(nodes) == 3, nodes
        command.signal(sig)
        assert command.wait(60) == 128 + sig
        assert command.error_lines() == [f"sma-rig rig: stopped by {signal.Signals(sig).name}"]
        assert not command.nodes() and command.leftover_temp() == []
        run = read_bag(bag)  # finished: footer, summary and metadata.yaml
        assert (bag / "metadata.yaml").exists() and run.topic("clock").count() > 0
    finally:
        command.reap()


def test_a_signalled_graph_optimisation_stops_cleanly(domain, tmp_path):
    command = Command(tmp_path, "optimise", "--backend", "graph", *FAST, "--starts", "1",
                      "--bag-dir", str(tmp_path / "bags"))
    try:
        wait_for(lambda: command.process.poll() is not None or len(list(
            (tmp_path / "bags").glob("optimise_*/evaluation_*/*.mcap"))) >= 2,
            timeout=180, what="two evaluations")
        assert command.process.poll() is None, command.stderr()
        command.signal(signal.SIGTERM)
        assert command.wait(60) == 143
        assert command.error_lines() == ["sma-rig optimise: stopped by SIGTERM"]
        assert not command.nodes() and command.leftover_temp() == []
        for bag in (tmp_path / "bags").glob("optimise_*/evaluation_*"):
            read_bag(bag)  # every evaluation bag finished, the interrupted one too
    finally:
        command.reap()


def importing_numpy(pid: int) -> bool:
    """The process has begun importing numpy, hence imported ``sma_nodes`` (whose first
    lines take the signals over; before that it is Python's own start-up, ~0.1 s)."""
    try:
        return "_multiarray_umath" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return True  # gone already


def test_a_command_signalled_while_it_starts_exits_cleanly(tmp_path):
    """0-1.5 s into its imports (numpy, numba, rclpy): 130/143, no traceback."""
    rng = random.Random(12)
    for k in range(6):
        sig = (signal.SIGINT, signal.SIGTERM)[k % 2]
        run = tmp_path / f"run{k}"
        run.mkdir()
        command = Command(run, "simulate", "--backend", "graph", *FAST)
        try:
            wait_for(lambda c=command: importing_numpy(c.pid), 60, "the imports")
            delay = rng.uniform(0.0, 1.5)
            let_time_pass(command.process, delay)
            command.signal(sig)
            status = command.wait(60)
            assert status in (128 + sig, 0), (delay, status, command.stderr())
            assert "Traceback" not in command.stderr(), command.stderr()
            assert len(command.error_lines()) <= 1, command.stderr()
            assert not command.nodes()
        finally:
            command.reap()


def let_time_pass(process, delay: float) -> None:
    """Aim a signal ``delay`` s into a process's life (a deadline polled with the process:
    one that ends early ends the wait)."""
    deadline = time.monotonic() + delay
    wait_for(lambda: process.poll() is not None or time.monotonic() > deadline,
             timeout=delay + 5, what="the moment to signal")


def test_a_node_signalled_while_it_starts_exits_cleanly(start_node):
    rng = random.Random(7)
    for k in range(6):
        sig = (signal.SIGINT, signal.SIGTERM)[k % 2]
        node = start_node(("plant", "controller", "reference")[k % 3])
        wait_for(lambda n=node: importing_numpy(n.process.pid), 60, "the imports")
        let_time_pass(node.process, rng.uniform(0.0, 1.5))
        assert node.stop(sig, timeout=30) == 128 + sig, node.text()
        assert "Traceback" not in node.text(), node.text()


def test_subprocess_sample_of_bad_options():
    """The real console script: exit status 2, one line (the rest are tested in process)."""
    one_line_error(sma_rig("optimise", "--start", "1,2", ok=False), "--start = '1,2'")
    one_line_error(sma_rig("optimise", "--workers", "-1", ok=False), "workers = -1")


def test_a_full_disk_ends_the_run_with_one_line(domain, tmp_path):
    """The bag cannot grow past 100 kB (RLIMIT_FSIZE: EFBIG, as ENOSPC on a full disk): the
    recorder stops, the run fails with one line naming the file, no callback stack."""
    bag = tmp_path / "run1"
    code = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            "resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000)); "
            "from sma_nodes.cli import main; sys.exit(main(sys.argv[1:]))")
    command = Command(tmp_path, "rig", "--cycles", "4", "--bag", str(bag),
                      python=[sys.executable, "-c", code])
    try:
        assert command.wait(300) == 2, command.stderr()
        lines = command.error_lines()
        assert len(lines) == 1, lines
        assert f"recording {bag} failed: {bag}/run1_0.mcap: File too large" in lines[0], lines
        assert "FATAL" not in command.stderr() and not command.nodes()
        read_bag(bag, allow_truncated=True)  # what fitted is still readable
    finally:
        command.reap()
