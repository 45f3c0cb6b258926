"""``sma-rig excite`` through the ROS graph (plant, exciter and reference node processes,
recorded), and identification from bags recorded through the graph, open and closed loop."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from commands import one_line_error, sma_rig

from sma_nodes.bags.signals import read_record
from sma_nodes.core import Wire
from sma_nodes.core.excitation import Excitation
from sma_nodes.core.wirefile import WireFile, load_wire, save_wire


def test_excitation_through_the_graph_equals_the_in_process_open_loop(domain, tmp_path):
    """A non-default wire (convection 88.5) excited through the graph: the recorded run is the
    in-process open loop on the seeded currents, and identify recovers the convection from it
    (the data have no noise: to 1e-6) starting from the thesis's 75."""
    wire_file = tmp_path / "wire.yaml"
    save_wire(wire_file, WireFile(wire=replace(Wire(), convection=88.5)))
    bag = tmp_path / "excitation"
    result = sma_rig("excite", "--duration", "20", "--seed", "4", "--bag", str(bag), "--wire",
                     str(wire_file), "--json")
    summary = json.loads(result.stdout)
    assert summary["equals_in_process"] and summary["max_difference_mm"] <= 1e-12
    assert summary["steps"] == 2000 and summary["sim_time_s"] == pytest.approx(20.0)
    record = read_record(bag)
    assert len(record) == 2001 and record.pairing == "index"
    assert np.array_equal(record.current, Excitation(20.0, seed=4).values(record.t_ns))
    fitted = tmp_path / "fitted.yaml"
    ident = json.loads(sma_rig("identify", str(bag), "--fit", "convection", "--out",
                               str(fitted), "--json").stdout)
    assert ident["values"]["convection"] == pytest.approx(88.5, rel=1e-6)
    assert load_wire(fitted).wire.convection == pytest.approx(88.5, rel=1e-6)


def test_closed_loop_run_through_the_graph_identifies(domain, tmp_path):
    """A PID run recorded through the graph (sma-rig rig) on the thesis's wire; identify,
    started from a wire file with convection 60 and heat capacity 520, finds 75 and 460."""
    bag = tmp_path / "pid"
    sma_rig("rig", "--frequency", "0.25", "--cycles", "1", "--bag", str(bag), "--json")
    start = tmp_path / "start.yaml"
    save_wire(start, WireFile(wire=replace(Wire(), convection=60.0, heat_capacity=520.0)))
    ident = json.loads(sma_rig("identify", str(bag), "--wire", str(start), "--fit",
                               "convection,heat_capacity", "--out", str(tmp_path / "w.yaml"),
                               "--json").stdout)
    assert ident["start"] == {"convection": 60.0, "heat_capacity": 520.0}
    assert ident["values"]["convection"] == pytest.approx(75.0, rel=1e-6)
    assert ident["values"]["heat_capacity"] == pytest.approx(460.0, rel=1e-6)


def test_excite_refuses_bad_input_with_one_line(domain, tmp_path, capsys):
    """Checked before any node starts (in process here; one case as the console script)."""
    from sma_nodes import cli

    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep").write_text("x")
    one_line_error(sma_rig("excite", "--bag", str(taken), ok=False), "exists and is not empty")
    for args, fragment in [
        (["--bag", str(tmp_path / "b"), "--duration", "-1"], "duration = -1.0"),
        (["--bag", str(tmp_path / "c"), "--hold-min", "5", "--hold-max", "3"], "hold_max"),
        (["--bag", str(tmp_path / "d"), "--dt", "0"], "dt = 0.0"),
    ]:
        capsys.readouterr()
        status = cli.main(["excite", *args])
        err = capsys.readouterr().err
        assert status == 2 and fragment in err and len(err.strip().splitlines()) == 1, err
    assert (taken / "keep").read_text() == "x"
    assert not any((tmp_path / name).exists() for name in "bcd")
