"""Property-based CLI fuzz (hypothesis) over the options of ``simulate``, ``optimise``
(robust tuning too), ``evaluate``, ``params``, ``identify``, ``excite``, ``bag`` and ``replay``,
with ``--plugin``, ``--wire``, ``--set`` and empty strings among the values: every command line
ends with status 0 or 2 (never 1, never an exception out of ``main``), a 2 says one line and
writes nothing into the working folder, and memory stays bounded.

Each option gets either a value from a small valid range (runs stay short) or one of the bad
values a user types (garbage, nan, ±inf, overflow, negative, zero, empty); the files given
(bags, journals, outputs) are good, missing, cut, garbage, folders or already there.
In process through ``sma_nodes.cli.main`` for speed, with a subprocess sample for the real
console script's exit status.

``SMA_FUZZ_EXAMPLES`` examples per command (default 60; benchmarks/README.md's figures: 300).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import ClassVar

import pytest
from commands import SMA_RIG
from conftest import REPO
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from processes import stats

from sma_nodes import cli

EXAMPLES = int(os.environ.get("SMA_FUZZ_EXAMPLES", "60"))
SAMPLE_BAG = REPO / "bags" / "sample_run"
RSS_GROWTH_BOUND = 300 * 2**20  # the test process over all examples
SUBPROCESS_RSS_BOUND = 1024 * 2**20  # peak of any one command
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=list(HealthCheck))

BAD_NUMBERS = st.sampled_from(["nan", "inf", "-inf", "-1", "0", "-0.0", "1e400", "-1e400",
                               "1e308", "", "x", "1,2", "0x10", "None", "9" * 40, "-" + "9" * 40,
                               "1e-320", " 3"])
BAD_TEXT = st.text(max_size=12)
EMPTY_OR = st.sampled_from(["", " ", "x", "bad ns!", "/clock", "1rig", "-1"])


def mostly(valid: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """A valid value four times in five, else a bad one (so some lines run to the end)."""
    return st.integers(0, 9).flatmap(lambda k: valid if k < 8 else st.one_of(BAD_NUMBERS,
                                                                              BAD_TEXT))


def number(low: float, high: float) -> st.SearchStrategy[str]:
    return mostly(st.floats(low, high).map(repr))


def whole(low: int, high: int) -> st.SearchStrategy[str]:
    return mostly(st.integers(low, high).map(str))


RUN_OPTIONS = {
    "--frequency": number(0.5, 5.0), "--cycles": whole(1, 2), "--amplitude": number(0.5, 10.0),
    "--duration": number(0.1, 2.0), "--dt": number(0.005, 0.05),
    "--latent-heat": number(0.0, 0.1), "--scheme": st.sampled_from(
        ["fd", "rk4", "v-fd", "v-rk4", "v-rkfd", "ode45", "", "FD"]),
}
GAINS = {"--kp": number(0.0, 20.0), "--ki": number(0.0, 12.0), "--kd": number(0.0, 12.0)}
OPTIMISE = {"--cost": st.sampled_from(["j1", "j2", "j3", "j4", ""]),
            "--starts": whole(1, 2), "--start": st.one_of(
                st.tuples(*[st.floats(0, 20)] * 3).map(lambda t: ",".join(map(repr, t))),
                BAD_TEXT, st.sampled_from(["1,2", "1,2,3,4", "-1,0,0", "nan,1,1", ",,"])),
            "--seed": whole(0, 2**31), "--method": st.sampled_from(
                ["nelder-mead", "differential-evolution", "newton"]),
            "--max-evaluations": whole(1, 6), "--workers": st.sampled_from(
                ["1", "0", "-1", "x", "1.5"]), "--attach": st.sampled_from(["/rig1", ""])}
FLAGS = ["--step", "--json"]


@st.composite
def options(draw, table: dict, flags=FLAGS) -> list[str]:
    chosen = draw(st.lists(st.sampled_from(sorted(table)), unique=True,
                           max_size=len(table))) if table else []
    args = []
    for name in chosen:
        args += [name, draw(table[name])]
    for flag in flags:
        if draw(st.booleans()):
            args.append(flag)
    return args


def files(work: Path) -> dict[str, Path]:
    """Paths of every kind a user may give, made fresh in ``work`` for each example."""
    good = work / "good_bag"
    shutil.copytree(SAMPLE_BAG, good)
    cut = work / "cut_bag"
    shutil.copytree(SAMPLE_BAG, cut)
    mcap = next(cut.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 3])
    (work / "garbage").write_bytes(os.urandom(300))
    (work / "empty").write_bytes(b"")
    (work / "existing.txt").write_text("precious\n")
    (work / "folder").mkdir()
    journal = work / "journal.jsonl"
    journal.write_text('{"header": {"cost": "j1"}}\n5\n')
    (work / "wire.yaml").write_text("wire:\n  convection: 80.0\n")
    (work / "bad_wire.yaml").write_text("wire:\n  convection: -5\n")
    (work / "big_wire.yaml").write_text("wire:\n  convection: 80.0\n#" + "x" * (1 << 20))
    for name, source in PLUGINS.items():
        (work / f"{name}.py").write_text(source)
    return {"good_bag": good, "cut_bag": cut, "mcap": next(good.glob("*.mcap")),
            "garbage": work / "garbage", "empty": work / "empty",
            "existing": work / "existing.txt", "folder": work / "folder",
            "missing": work / "missing" / "x", "new": work / "new_output", "journal": journal,
            "wire": work / "wire.yaml", "bad_wire": work / "bad_wire.yaml",
            "big_wire": work / "big_wire.yaml"}


IDENTIFY = {"--starts": whole(1, 1), "--seed": whole(0, 5), "--max-evaluations": whole(1, 3),
            "--max-step": number(0.005, 0.05), "--fit": st.sampled_from(
                ["convection", "+x2", "x2,x2", "", "nope", "-convection,+x2", ","]),
            "--noise-contraction": number(0.001, 1.0), "--noise-temperature": number(0.01, 1.0),
            "--grid": st.sampled_from(["auto", "stamps", "uniform", "", "x"]),
            "--namespace": EMPTY_OR}
EXCITE = {"--duration": number(0.5, 2.0), "--seed": whole(0, 5), "--dt": number(0.005, 0.05),
          "--hold-min": number(0.1, 1.0), "--hold-max": number(1.0, 2.0),
          "--current-max": number(0.1, 1.0), "--timeout": number(1.0, 10.0),
          "--executor": st.sampled_from(["events", "single", ""])}
EXCITE_BAD = {"--duration": BAD_NUMBERS, "--seed": st.sampled_from(["-5", "", "x", "1.5"]),
              "--dt": st.sampled_from(["0", "-1", "nan", ""]), "--hold-min": BAD_NUMBERS,
              "--current-max": st.sampled_from(["0", "-1", "nan", "1e6", ""]),
              "--timeout": st.sampled_from(["0", "-1", "", "nan"]),
              "--executor": st.sampled_from(["", "x"])}
REPLAY_BAD = {"--rate": st.sampled_from(["-1", "nan", "", "x", "1e400"]),
              "--wait-for": st.sampled_from(["-1", "", "x", "1000"]),
              "--timeout": st.sampled_from(["-1", "", "nan", "1e9"]),
              "--topics": st.sampled_from(["", "/bogus", "bad topic!"]),
              "--remap": st.sampled_from(["", "contraction", "a:=bad topic!"]),
              "--namespace": st.sampled_from(["", "bad ns!", "1rig"])}
ROBUST = {"--frequencies": st.sampled_from(["1,2", "2", "", "0.25,0.25", "0", "-1", "x", ",",
                                            "1,,2", "nan"]),
          "--population-samples": st.sampled_from(["1", "2", "0", "-1", "", "1000000000"]),
          "--risk": st.sampled_from(["mean", "worst", "cvar:0.5", "", "cvar:2", "x"]),
          "--aggregate": st.sampled_from(["mean", "max", "weighted", ""]),
          "--weights": st.sampled_from(["1,1", "1", "", "-1,2"]),
          "--cluster": st.sampled_from(["", "local:0", "local:1000000", "tcp://127.0.0.1:1",
                                        "foo"])}


def one_bad(draw, good: dict, bad: dict) -> list[str]:
    """Some good options and exactly one bad one (so that nothing starts)."""
    args = draw(options(good, []))
    name = draw(st.sampled_from(sorted(bad)))
    return [*args, name, draw(bad[name])]


PATH_KINDS = st.sampled_from(["good_bag", "cut_bag", "mcap", "garbage", "empty", "existing",
                              "folder", "missing", "new", "journal"])
WIRE_KINDS = st.sampled_from(["wire", "bad_wire", "big_wire", "garbage", "empty", "folder",
                              "missing", "existing"])
PLUGINS = {"plugin_raises": "raise RuntimeError('boom')\n", "plugin_syntax": "def (:\n",
           "plugin_exits": "import sys\nsys.exit(3)\n",
           "plugin_pid": "from dataclasses import replace\n"
                         "from sma_nodes.core.controllers import get, register\n"
                         "register(replace(get('pid'), module='plugin_pid'))\n"}
SETS = st.one_of(st.sampled_from(["kp=2", "wire.convection=80", "kp=", "kp=x", "=1", "kp",
                                  "nope=1", "kp=nan", "wire.convection=-1", "controller=pid",
                                  "cycles=0", ""]), BAD_TEXT)


@st.composite
def command_lines(draw, command: str) -> list:
    """A command line with ``("path", kind)`` placeholders for files made per example."""
    if command == "evaluate":
        args = draw(options({"--namespace": EMPTY_OR, "--contraction-topic": EMPTY_OR,
                             "--reference-topic": EMPTY_OR}, ["--json"]))
        return ["evaluate", ("path", draw(PATH_KINDS)), *args]
    if command == "identify":
        bags = draw(st.lists(PATH_KINDS, min_size=1, max_size=2))
        args = one_bad(draw, IDENTIFY, {**IDENTIFY, "--starts": st.sampled_from(["0", "-1"]),
                                        "--seed": st.sampled_from(["-5", ""]),
                                        "--max-step": st.sampled_from(["0", "nan", "1e9"]),
                                        "--max-evaluations": st.sampled_from(["0", ""])})
        for option, kinds in (("--wire", WIRE_KINDS), ("--out", PATH_KINDS),
                              ("--report", PATH_KINDS)):
            if draw(st.booleans()):
                args += [option, ("path", draw(kinds))]
        return ["identify", *(("path", b) for b in bags), *args, "--json"]
    if command == "excite":
        args = one_bad(draw, EXCITE, EXCITE_BAD)
        if draw(st.booleans()):
            args += ["--wire", ("path", draw(WIRE_KINDS))]
        return ["excite", "--bag", ("path", draw(PATH_KINDS)), *args]
    if command == "bag":
        if draw(st.booleans()):
            args = ["--out", ("path", draw(PATH_KINDS))] if draw(st.booleans()) else []
            return ["bag", "recover", ("path", draw(PATH_KINDS)), *args]
        args = ["--namespace", draw(EMPTY_OR)] if draw(st.booleans()) else []
        return ["bag", "layout", *args, "--out", ("path", draw(PATH_KINDS))]
    if command == "replay":
        return ["replay", ("path", draw(PATH_KINDS)), *one_bad(draw, {}, REPLAY_BAD)]
    if command == "plugin":
        plugin = draw(st.sampled_from([*PLUGINS, "no_such_module", ""]))
        return ["--plugin", plugin, *draw(st.sampled_from([["controllers"],
                                                            ["simulate", "--cycles", "1"]]))]
    table = dict(RUN_OPTIONS)
    if command == "simulate":
        table.update(GAINS)
        args = draw(options(table))
        for option in ("--csv", "--bag"):
            if draw(st.booleans()):
                args += [option, ("path", draw(PATH_KINDS))]
        args += wire_and_set(draw)
        if draw(st.booleans()):
            args.append("--force")
        return ["simulate", *args]
    if command == "params":
        table.update(GAINS)
        table["--mode"] = st.sampled_from(["lockstep", "realtime", "fast"])
        args = draw(options(table, ["--step", "--force"]))
        if draw(st.booleans()):
            args += ["--out", ("path", draw(PATH_KINDS))]
        return ["params", *args, *wire_and_set(draw)]
    table.update(OPTIMISE)
    # short runs unless an option says otherwise (argparse keeps the last of each)
    args = ["--frequency", "2", "--cycles", "1", "--scheme", "fd", "--dt", "0.01",
            *draw(options(table))]
    if "--workers" not in args:
        args += ["--workers", "1"]  # no worker pool per example: seconds each
    if draw(st.booleans()):
        args += ["--journal", ("path", draw(PATH_KINDS))]
    if command == "robust":  # a short robust search: one start, a few evaluations
        args += ["--starts", "1", "--max-evaluations", "2", "--robust-only",
                 "--population-samples", "1", *draw(options(ROBUST, []))]
        if draw(st.booleans()):
            args += ["--population", ("path", draw(WIRE_KINDS))]
    return ["optimise", *args, *wire_and_set(draw)]


def wire_and_set(draw) -> list:
    args = ["--wire", ("path", draw(WIRE_KINDS))] if draw(st.integers(0, 3)) == 0 else []
    for _ in range(draw(st.integers(0, 2))):
        args += ["--set", draw(SETS)]
    return args


def materialise(line: list, work: Path) -> list[str]:
    made = files(work)
    return [str(made[item[1]]) if isinstance(item, tuple) else item for item in line]


def run_in_process(argv: list[str], capsys) -> tuple[int, list[str]]:
    try:
        status = cli.main(argv)
    except SystemExit as done:  # argparse
        status = done.code
    return status, [line for line in capsys.readouterr().err.splitlines() if line.strip()]


class Tally:
    examples = 0
    by_status: ClassVar[dict] = {}
    start_rss = None
    peak_growth = 0


def listing(work: Path) -> list[tuple[str, int]]:
    return sorted((str(p.relative_to(work)), p.stat().st_size) for p in work.rglob("*")
                  if not p.is_symlink())


def check(command: str, line: list, capsys) -> None:
    if Tally.start_rss is None:
        Tally.start_rss = stats(os.getpid())["rss"]
    work = Path(tempfile.mkdtemp(prefix="sma_fuzz_"))
    here, path = os.getcwd(), list(sys.path)
    try:
        argv = materialise(line, work)
        before = listing(work)
        os.chdir(work)  # a default output (wire.yaml, bags/, report/) lands in work
        sys.path.insert(0, str(work))  # the --plugin modules
        status, lines = run_in_process(argv, capsys)
        after = listing(work)
    finally:
        os.chdir(here)
        sys.path[:] = path
        for name in PLUGINS:
            sys.modules.pop(name, None)
        shutil.rmtree(work)
    assert status in (0, 2), (argv, status, lines)
    if status == 2:
        assert len(lines) == 1 and "Traceback" not in lines[0], (argv, lines)
        assert after == before, (argv, lines, sorted(set(after) ^ set(before)))
    growth = stats(os.getpid())["rss"] - Tally.start_rss
    Tally.peak_growth = max(Tally.peak_growth, growth)
    assert growth < RSS_GROWTH_BOUND, (argv, growth)
    Tally.examples += 1
    Tally.by_status[(command, status)] = Tally.by_status.get((command, status), 0) + 1


COMMANDS = ["simulate", "optimise", "evaluate", "params", "identify", "excite", "bag", "replay",
            "robust", "plugin"]


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.timeout(300 + 6 * EXAMPLES)  # an optimise line takes up to ~3 s under load
@FUZZ
@given(data=st.data())
def test_fuzz_command(command, data, capsys):
    check(command, data.draw(command_lines(command)), capsys)


def test_fuzz_tally():
    """The figures of the run (printed with -s): examples per command and exit status."""
    print(f"\nfuzz: {Tally.examples} command lines, statuses {sorted(Tally.by_status.items())}, "
          f"RSS growth of the test process at most {Tally.peak_growth / 2**20:.0f} MiB")


@pytest.mark.timeout(300 + 3 * EXAMPLES)
@settings(max_examples=max(3, EXAMPLES // 20), deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(line=st.one_of(*(command_lines(c) for c in COMMANDS)))
def test_fuzz_sample_through_the_console_script(line):
    """The real process: status 0 or 2, no traceback, peak RSS bounded."""
    import resource

    work = Path(tempfile.mkdtemp(prefix="sma_fuzz_"))
    try:
        argv = materialise(line, work)
        result = subprocess.run([*SMA_RIG.split(), *argv], capture_output=True, text=True,
                                timeout=300, cwd=work, env={**os.environ, "PYTHONPATH": str(work)})
    finally:
        shutil.rmtree(work)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode in (0, 2), (argv, result.returncode, result.stderr)
    assert "Traceback" not in result.stderr, (argv, result.stderr)
    if result.returncode == 2:
        assert len(lines) == 1, (argv, lines)
    assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024 < SUBPROCESS_RSS_BOUND
