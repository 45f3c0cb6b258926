"""The ``sma-rig`` command as a user runs it."""

import csv
import json

import pytest
from commands import one_line_error, sma_rig


@pytest.mark.quick
def test_simulate_json_has_the_costs():
    out = sma_rig("simulate", "--frequency", "0.25", "--cycles", "5", "--kp", "1.1477",
                  "--ki", "0.4265", "--kd", "1.346", "--scheme", "v-fd", "--json")
    data = json.loads(out.stdout)
    for key in ("j1", "j1_normalized", "j2", "j2_normalized", "j3", "j3_normalized", "steps",
                "sim_time_s", "wall_time_s"):
        assert key in data
    assert data["steps"] == 11_000 and data["sim_time_s"] == 20.0
    assert data["j1_normalized"] == pytest.approx(0.7228, rel=0.02)  # Table 6.1


def test_simulate_step_has_null_j2_j3():
    data = json.loads(sma_rig("simulate", "--step", "--duration", "50", "--json").stdout)
    assert data["j2"] is None and data["j3_normalized"] is None and data["steps"] == 5900


def test_simulate_writes_the_trajectory_csv(tmp_path):
    path = tmp_path / "run.csv"
    sma_rig("simulate", "--scheme", "fd", "--dt", "0.002", "--frequency", "0.5",
            "--cycles", "1", "--csv", str(path))
    rows = list(csv.DictReader(path.open()))
    assert list(rows[0]) == ["t", "r", "y", "T", "i"]
    assert len(rows) == 1001 and float(rows[-1]["t"]) == 2.0


@pytest.mark.quick
@pytest.mark.parametrize("args, message", [
    (["--kp", "-1"], "Gains.kp = -1.0"),
    (["--frequency", "nan"], "SquareWave.frequency = nan"),
    (["--frequency", "x"], "invalid float value"),
    (["--dt", "0.01"], "--dt applies to the fixed schemes"),
    (["--scheme", "ode45"], "invalid choice"),
    (["--latent-heat", "-1"], "Wire.latent_heat = -1.0"),
])
def test_bad_arguments_give_one_line_and_status_2(args, message):
    one_line_error(sma_rig("simulate", *args, ok=False), message)


@pytest.mark.parametrize("args, message", [
    (["--timeout", "-5"], "timeout = -5.0: must be in [0.01, 3600] s"),
    (["--timeout", "inf"], "timeout = inf: must be in [0.01, 3600] s"),
    (["--executor", "multi"], "invalid choice"),
])
def test_bad_graph_arguments_end_before_any_node_starts(args, message):
    for command in (["rig"], ["simulate", "--backend", "graph"]):
        one_line_error(sma_rig(*command, *args, ok=False), message)


@pytest.mark.parametrize("command", [["simulate"], ["optimise", "--starts", "1"]])
def test_attach_without_the_graph_backend_is_refused(command):
    one_line_error(sma_rig(*command, "--attach", "/rig1", ok=False),
                   "--attach /rig1 runs through the ROS graph: add --backend graph")
