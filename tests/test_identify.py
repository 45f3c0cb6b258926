"""Identification (issue 13): a synthetic wire whose FOD surface and convection differ from the
thesis's by 10-20 %, recorded with sensor noise (0.01 mm, 0.1 °C) into bags written by
``rosbags`` (not our writer), open loop and closed loop, is recovered by ``sma-rig identify``:

* every fitted parameter lies within 4 of its stated standard errors of the truth (the
  criterion), the standard errors are small (< 1 % of the value) and the thesis's value lies
  more than 20 of them away (so the criterion could fail, and would for the thesis's wire);
* the fitted wire predicts a held-out excitation (another seed) to <= 0.1 mm RMS, where the
  thesis's wire is off by about 1 mm or more.

Bad input gets one line and status 2; a fit that does not converge says so and writes nothing.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from commands import one_line_error, sma_rig

from sma_nodes import cli
from sma_nodes.core import FodSurface, Gains, RunConfig, SquareWave, Wire, simulate
from sma_nodes.core.excitation import Excitation
from sma_nodes.core.identify import (
    DEFAULT_FIT,
    DataError,
    Noise,
    identify,
    pair_streams,
    parse_fit,
    simulate_open_loop,
)
from sma_nodes.core.model import Plant
from sma_nodes.core.wirefile import load_wire
from sma_nodes.errors import ParameterError

THESIS_SURFACE, THESIS_WIRE = FodSurface(), Wire()
TRUE_SURFACE = replace(THESIS_SURFACE, x2=0.0483 * 1.15, x3=-47.212 * 0.88, x4=0.1041 * 0.85,
                       x5=-23.706 * 1.12, y_sat=12.54 * 0.90)
TRUE_WIRE = replace(THESIS_WIRE, convection=75.0 * 1.18, y_max=TRUE_SURFACE.y_sat)
TRUTH = {"x2": TRUE_SURFACE.x2, "x3": TRUE_SURFACE.x3, "x4": TRUE_SURFACE.x4,
         "x5": TRUE_SURFACE.x5, "y_sat": TRUE_SURFACE.y_sat, "convection": TRUE_WIRE.convection}
NOISE = Noise(contraction=0.01, temperature=0.1)
DT_NS = 10_000_000  # 10 ms samples
SIGMAS = 4.0


def excitation_run(seed: int, duration: float = 120.0):
    """The truth's open-loop response to an excitation: t_ns, current, contraction, temperature."""
    t_ns = np.arange(int(duration * 1e9) // DT_NS + 1, dtype=np.int64) * DT_NS
    current = Excitation(duration, seed).values(t_ns)
    y, temperature = simulate_open_loop(TRUE_WIRE, TRUE_SURFACE, t_ns, current)
    return t_ns, current, y, temperature


def noisy(y, temperature, seed):
    rng = np.random.default_rng(seed)
    return (y + rng.normal(0.0, NOISE.contraction, len(y)),
            temperature + rng.normal(0.0, NOISE.temperature, len(temperature)))


def write_rosbags_bag(path, streams: dict, storage: str = "mcap",
                     compressed: bool = False) -> None:
    """A rosbag2 bag written by ``rosbags``: ``{topic: (log times ns, values)}``, Float64;
    ``compressed``: every message zstd-compressed (rosbag2's message compression mode)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    float64 = store.types["std_msgs/msg/Float64"]
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    messages = []
    writer = Writer(path, version=9, storage_plugin=plugin)
    if compressed:
        writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        for topic, (times, values) in streams.items():
            connection = writer.add_connection(topic, "std_msgs/msg/Float64", typestore=store)
            messages += [(int(t), connection, float(v)) for t, v in zip(times, values)]
        messages.sort(key=lambda m: m[0])
        for t, connection, value in messages:
            writer.write(connection, t, store.serialize_cdr(float64(data=value),
                                                            "std_msgs/msg/Float64"))


def sma_rig_here(capsys, *args: str) -> tuple[int, str, str]:
    """``sma-rig`` in this process (the console script's ``main``): status, stdout, stderr."""
    capsys.readouterr()
    status = cli.main(list(args))
    out, err = capsys.readouterr()
    return status, out, err


def assert_one_line(status: int, err: str, fragment: str) -> None:
    assert status == 2 and fragment in err and len(err.strip().splitlines()) == 1, (status, err)


def check_recovered(summary: dict) -> None:
    values, errors = summary["values"], summary["standard_errors"]
    assert summary["converged"] and set(values) == set(TRUTH)
    for name, truth in TRUTH.items():
        start = getattr(THESIS_SURFACE, name, None) or getattr(THESIS_WIRE, name)
        error = errors[name]
        assert 0 < error < 0.01 * abs(truth), (name, error)
        assert abs(values[name] - truth) <= SIGMAS * error, (name, values[name], truth, error)
        assert abs(start - truth) > 20 * error, (name, start, truth, error)


def held_out_rms(wire: Wire, surface: FodSurface) -> float:
    t_ns, current, y, _ = excitation_run(seed=2)
    predicted, _ = simulate_open_loop(wire, surface, t_ns, current)
    return float(np.sqrt(np.mean((predicted - y) ** 2)))


@pytest.fixture(scope="module")
def open_loop_bag(tmp_path_factory):
    """120 s of excitation, receipt-stamped (jitter; the current logged after the sample it
    answers; wall-clock epoch), under a lab namespace, beside a second rig's topics."""
    folder = tmp_path_factory.mktemp("identify") / "lab_run"
    t_ns, current, y, temperature = excitation_run(seed=1)
    y, temperature = noisy(y, temperature, seed=11)
    rng = np.random.default_rng(5)
    epoch = 1_765_000_000_000_000_000
    stamp = epoch + t_ns
    write_rosbags_bag(folder, {
        "/lab/wire1/contraction": (stamp + rng.integers(100_000, 400_000, len(t_ns)), y),
        "/lab/wire1/temperature": (stamp + rng.integers(100_000, 400_000, len(t_ns)),
                                   temperature),
        "/lab/wire1/current": (stamp + rng.integers(500_000, 2_000_000, len(t_ns)), current),
        "/lab/wire2/current": (stamp[:100], np.zeros(100)),
        "/lab/wire2/contraction": (stamp[:100], np.zeros(100)),
    })
    return folder


def test_open_loop_run_is_the_kernel_step_by_step():
    """The compiled open loop equals the Plant stepped sample by sample (the plant node's way),
    sub-steps included."""
    t_ns, current, _, _ = excitation_run(seed=3, duration=20.0)
    y, temperature = simulate_open_loop(TRUE_WIRE, TRUE_SURFACE, t_ns, current)
    plant = Plant(TRUE_WIRE, TRUE_SURFACE)
    for k in range(len(t_ns) - 1):
        plant.step(float(current[k]), (int(t_ns[k + 1]) - int(t_ns[k])) * 1e-9)
        assert plant.contraction == y[k + 1] and plant.temperature == temperature[k + 1]
    coarse = t_ns[::10]  # 100 ms samples, 10 sub-steps of 10 ms each
    y_sub, _ = simulate_open_loop(TRUE_WIRE, TRUE_SURFACE, coarse, current[::10], max_step=0.01)
    plant = Plant(TRUE_WIRE, TRUE_SURFACE)
    for k in range(len(coarse) - 1):
        for _ in range(10):
            plant.step(float(current[10 * k]), 0.01)
        assert plant.contraction == pytest.approx(y_sub[k + 1], abs=1e-12)


def test_excitation_reaches_full_transformation_cooling_and_minor_loops():
    excitation = Excitation(120.0, seed=1)
    starts, levels = excitation.segments
    holds = np.diff(np.append(starts, int(120e9))) * 1e-9
    assert levels.min() == 0.0 and levels.max() == 1.0 and (levels <= 1.0).all()
    assert (holds[:-1] >= 2.0 - 1e-9).all() and (holds[:-1] <= 12.0 + 1e-9).all()
    assert np.array_equal(Excitation(120.0, seed=1).values(starts), levels)
    assert not np.array_equal(Excitation(120.0, seed=2).segments[1][:10], levels[:10])
    t_ns, current, y, _ = excitation_run(seed=1)
    assert y.max() > 0.99 * TRUE_SURFACE.y_sat and y[t_ns > 10e9].min() < 0.01 * y.max()
    plant = Plant(TRUE_WIRE, TRUE_SURFACE)  # minor loops: memory of more than one extremum pair
    depth = 0
    for k in range(len(t_ns) - 1):
        plant.step(float(current[k]), 0.01)
        depth = max(depth, len(plant.preisach.memory()))
    assert depth >= 4


def test_identify_recovers_the_wire_from_a_receipt_stamped_rosbags_mcap_bag(
        open_loop_bag, tmp_path):
    out = tmp_path / "fitted.yaml"
    result = sma_rig("identify", str(open_loop_bag), "--namespace", "/lab/wire1", "--out",
                     str(out), "--json")
    summary = json.loads(result.stdout)
    check_recovered(summary)
    assert summary["residual_rms"]["contraction"] == pytest.approx(0.01, rel=0.1)
    assert summary["residual_rms"]["temperature"] == pytest.approx(0.1, rel=0.1)
    fitted = load_wire(out)
    assert fitted.fit["bags"] == [str(open_loop_bag)]
    assert fitted.fit["standard_errors"] == summary["standard_errors"]
    assert fitted.wire.convection == summary["values"]["convection"]
    assert fitted.surface.x3 == summary["values"]["x3"]
    assert fitted.wire.y_max == fitted.surface.y_sat  # the maximum contraction, both
    assert held_out_rms(fitted.wire, fitted.surface) <= 0.1
    assert held_out_rms(THESIS_WIRE, THESIS_SURFACE) > 0.8


def test_identify_recovers_the_wire_from_closed_loop_pid_runs_in_sqlite3(tmp_path):
    """PID runs (simulated in process on the true wire, v-fd grid) written by rosbags to
    SQLite3 storage, grid-stamped, the rig's topic names; no temperature in the second, whose
    messages are zstd-compressed."""
    bags = []
    for k, (frequency, amplitude, gains, temperature) in enumerate([
            (0.125, 8.0, (5.3877, 4.577, 5.1752), True),
            (0.05, 11.0, (1.1477, 0.4265, 1.346), False)]):
        config = RunConfig(SquareWave(frequency, 2, amplitude), Gains(*gains), wire=TRUE_WIRE,
                           surface=TRUE_SURFACE)
        run = simulate(config, keep_trajectory=True).trajectory
        y, measured_t = noisy(run.contraction, run.temperature, seed=20 + k)
        streams = {"/current": (run.t_ns, run.current), "/contraction": (run.t_ns, y)}
        if temperature:
            streams["/temperature"] = (run.t_ns, measured_t)
        bags.append(tmp_path / f"pid_{k}")
        write_rosbags_bag(bags[-1], streams, storage="sqlite3", compressed=k == 1)
    out = tmp_path / "fitted.yaml"
    summary = json.loads(sma_rig("identify", *map(str, bags), "--out", str(out),
                                 "--json").stdout)
    check_recovered(summary)
    fitted = load_wire(out)
    assert held_out_rms(fitted.wire, fitted.surface) <= 0.1


def test_report_and_progress(open_loop_bag, tmp_path, capsys):
    report = tmp_path / "report"
    result = sma_rig("identify", str(open_loop_bag), "--namespace", "/lab/wire1", "--fit",
                     "+heat_capacity", "--out", str(tmp_path / "w.yaml"), "--report",
                     str(report))
    assert "times regularised" in result.stderr and "start 1/8" in result.stderr
    assert "heat_capacity" in result.stdout and "residual RMS" in result.stdout
    fitted = load_wire(tmp_path / "w.yaml")
    assert fitted.wire.heat_capacity == pytest.approx(THESIS_WIRE.heat_capacity, rel=0.01)
    pngs = sorted(p.name for p in report.iterdir())
    assert pngs == ["01_lab_run_loops.png", "01_lab_run_time.png"]
    assert all((report / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    status, _, err = sma_rig_here(capsys, "identify", str(open_loop_bag), "--namespace",
                                  "/lab/wire1", "--out", str(tmp_path / "w2.yaml"),
                                  "--report", str(report))
    assert_one_line(status, err, "exists: not overwritten")
    assert not (tmp_path / "w2.yaml").exists()


def test_fit_list_parsing():
    assert parse_fit(None) == DEFAULT_FIT
    assert parse_fit("+heat_capacity,-x5") == ("x2", "x3", "x4", "y_sat", "convection",
                                               "heat_capacity")
    assert parse_fit("wire.convection,surface.x2") == ("convection", "x2")
    for spec, fragment in [("x2,+x3", "not both"), ("wire.x2", "unknown"), ("bogus", "unknown"),
                           ("length", "geometry"), ("-latent_heat", "not in the list"),
                           ("-x2,-x3,-x4,-x5,-y_sat,-convection", "no parameter")]:
        with pytest.raises(ParameterError, match=fragment):
            parse_fit(spec)


def test_pairing_holds_the_current_in_time_when_rates_differ():
    t = np.arange(200, dtype=np.int64) * DT_NS
    current_t = t[::4] + 1  # logged at a quarter of the rate, just after the samples
    record = pair_streams("r", (current_t, np.arange(50.0)), (t, np.zeros(200)))
    assert record.pairing == "time"
    assert record.current[0] == 0.0 and record.current[5] == 1.0 and record.current[8] == 1.0
    assert record.current[9] == 2.0
    lockstep = pair_streams("r", (t[:-1], np.arange(199.0)), (t, np.zeros(200)))
    assert lockstep.pairing == "index" and len(lockstep) == 199
    assert np.array_equal(lockstep.current, np.arange(199.0))


def test_more_starts_when_the_fit_is_poor_and_no_convergence_is_said():
    t_ns, current, y, temperature = excitation_run(seed=1, duration=40.0)
    y, temperature = noisy(y, temperature, seed=3)
    record = pair_streams("r", (t_ns, current), (t_ns, y), (t_ns, temperature))
    messages = []
    poor = identify([record], ("convection",), starts=3, progress=messages.append)
    assert poor.converged and poor.starts_tried == 3 and len(messages) == 3
    assert poor.reduced_chi_square > 100  # the thesis's surface cannot match: all starts ran
    stopped = identify([record], DEFAULT_FIT, starts=2, max_evaluations=2)
    assert not stopped.converged and "did not converge" in stopped.message


def test_a_fit_that_does_not_converge_writes_nothing(open_loop_bag, tmp_path, capsys):
    status, _, err = sma_rig_here(capsys, "identify", str(open_loop_bag), "--namespace",
                                  "/lab/wire1", "--max-evaluations", "2", "--starts", "1",
                                  "--out", str(tmp_path / "w.yaml"), "--report",
                                  str(tmp_path / "report"))
    assert status == 1 and "did not converge" in err and "nothing written" in err
    assert not (tmp_path / "w.yaml").exists() and not (tmp_path / "report").exists()


def test_undetermined_parameters_are_named():
    """A current that is never 0 and never heats the wire into A_s..A_f: the latent heat of
    eq. 5.7-5.8 has no effect on these data, and the fit says so instead of writing it."""
    t_ns = np.arange(3001, dtype=np.int64) * DT_NS
    current = np.where((t_ns // 5_000_000_000) % 2 == 0, 0.3, 0.2)  # T stays below 45 °C
    y, temperature = simulate_open_loop(TRUE_WIRE, TRUE_SURFACE, t_ns, current)
    assert temperature.max() < TRUE_WIRE.a_s
    record = pair_streams("r", (t_ns, current), (t_ns, y), (t_ns, temperature))
    result = identify([record], ("convection", "latent_heat"), starts=1)
    assert not result.converged and "do not determine latent_heat" in result.message


@pytest.mark.parametrize(("streams", "fragment"), [
    ({"/contraction": "y"}, "no topic 'current'"),
    ({"/current": "i", "/temperature": "T"}, "no topic 'contraction'"),
    ({"/current": "const", "/contraction": "y"}, "the current is constant (0.5 A)"),
    ({"/current": "short", "/contraction": "short"}, "too few to identify from"),
    ({"/current": "i", "/contraction": "nan"}, "not finite"),
])
def test_bad_input_gets_one_line_and_status_2(tmp_path, capsys, streams, fragment):
    t_ns, current, y, temperature = excitation_run(seed=1, duration=10.0)
    data = {"y": y, "i": current, "T": temperature, "const": np.full(len(t_ns), 0.5),
            "nan": np.where(t_ns == 5 * DT_NS, np.nan, y)}
    built = {}
    for topic, kind in streams.items():
        if kind == "short":
            built[topic] = (t_ns[:20], current[:20] if topic == "/current" else y[:20])
        else:
            built[topic] = (t_ns, data[kind])
    write_rosbags_bag(tmp_path / "bag", built)
    status, _, err = sma_rig_here(capsys, "identify", str(tmp_path / "bag"), "--out",
                                  str(tmp_path / "w.yaml"))
    assert_one_line(status, err, fragment)
    assert not (tmp_path / "w.yaml").exists()


def test_a_bag_without_current_fails_in_a_fresh_process_without_traceback(tmp_path):
    t_ns, _, y, _ = excitation_run(seed=1, duration=5.0)
    write_rosbags_bag(tmp_path / "bag", {"/rig/contraction": (t_ns, y)})
    one_line_error(sma_rig("identify", str(tmp_path / "bag"), "--out", str(tmp_path / "w.yaml"),
                           ok=False), "no topic 'current'")
    assert not (tmp_path / "w.yaml").exists()


def test_bad_options_and_bags_get_one_line(open_loop_bag, tmp_path, capsys):
    existing = tmp_path / "w.yaml"
    existing.write_text("kept")
    cases = [
        (["identify", str(open_loop_bag), "--out", str(existing)], "exists: not overwritten"),
        (["identify", str(open_loop_bag), "--out", str(tmp_path / "a.yaml")],
         "several 'current' topics"),
        (["identify", str(open_loop_bag), "--namespace", "/nope", "--out",
          str(tmp_path / "b.yaml")], "under namespace '/nope'"),
        (["identify", str(tmp_path / "missing"), "--out", str(tmp_path / "c.yaml")],
         "no such bag"),
        (["identify", str(tmp_path), "--out", str(tmp_path / "d.yaml")],
         "not a readable rosbag2 bag"),
        (["identify", str(open_loop_bag), "--fit", "length"], "geometry is measured"),
        (["identify", str(open_loop_bag), "--noise-contraction", "0"], "must be > 0"),
        (["identify", str(open_loop_bag), "--grid", "wobbly"], "invalid choice"),
    ]
    for args, fragment in cases:
        try:
            status, _, err = sma_rig_here(capsys, *args)
        except SystemExit as exit_:  # argparse's own refusal
            status, err = exit_.code, capsys.readouterr().err
        assert_one_line(status, err, fragment)
    assert existing.read_text() == "kept"
    assert not any((tmp_path / f"{x}.yaml").exists() for x in "abcd")


def test_data_errors_name_the_record():
    t = np.arange(100, dtype=np.int64) * DT_NS
    with pytest.raises(DataError, match="sample 50 is not later"):
        pair_streams("r", (t, np.ones(100)), (np.where(t == 50 * DT_NS, 0, t), np.zeros(100)))


def test_a_parameter_at_its_bound_is_said(monkeypatch):
    from sma_nodes.core import identify as module

    monkeypatch.setitem(module.FITTABLE, "convection", ("wire", 1.0, 80.0))  # truth: 88.5
    t_ns, current, y, temperature = excitation_run(seed=1, duration=30.0)
    record = pair_streams("r", (t_ns, current), (t_ns, y), (t_ns, temperature))
    result = identify([record], ("convection",), starts=1)
    assert result.at_bounds == ["convection"] and "bounds" in result.message
    assert result.values["convection"] == pytest.approx(80.0)
