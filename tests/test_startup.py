"""Light start-up: ``sma-rig --help``, a command's ``--help`` and an argument error load none of
the heavy libraries (numba, scipy, rclpy, matplotlib, Dask, optuna, cma); a run loads numba
and compiles only its own controller. Checked on the interpreter's own module table, in a fresh
process each."""

import json

import pytest
from commands import python

HEAVY = ("numba", "scipy", "rclpy", "matplotlib", "dask", "optuna", "cma")

CLI = """
import contextlib, io, json, sys
from sma_nodes.cli import main
status = None
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
    try:
        status = main(sys.argv[1:])
    except SystemExit as stop:
        status = stop.code
heavy = sorted(m for m in HEAVY if m in sys.modules)
print(json.dumps({"status": status, "heavy": heavy, "stderr": err.getvalue()}))
""".replace("HEAVY", repr(HEAVY))


@pytest.mark.quick
@pytest.mark.parametrize("argv, status", [
    (["--help"], 0),
    (["simulate", "--help"], 0),
    (["optimise", "--help"], 0),
    (["identify", "--help"], 0),
    (["rig", "--help"], 0),
    (["bag", "--help"], 0),
    (["simulate", "--kp", "x"], 2),           # argparse refuses the value
    (["optimise", "--method", "bogus"], 2),
    (["no-such-command"], 2),
])
def test_help_and_argument_errors_load_no_heavy_library(argv, status):
    out = json.loads(python(CLI, *argv).stdout)
    assert out["status"] == status, out["stderr"]
    assert out["heavy"] == [], f"{argv} imported {out['heavy']}"


RUN = """
import json, sys
from sma_nodes.core import RunConfig, SquareWave, controllers, kernel, simulate
before = "numba" in sys.modules
simulate(RunConfig(SquareWave(1.0, 1), controllers.default_params("sliding-mode")))
print(json.dumps({"before": before, "compiled": kernel.HAVE_NUMBA,
                  "steps": sorted(step.__name__ for step in kernel._STEPS)}))
"""


@pytest.mark.quick
def test_a_run_loads_the_compiler_and_only_its_controller():
    out = json.loads(python(RUN).stdout)
    assert out["before"] is False  # importing the core loads no numba
    if out["compiled"]:
        assert out["steps"] == ["sliding_mode_step"]
