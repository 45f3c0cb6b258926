"""Robust band objectives over wire populations, the journaled pool and the progress bar
(the Dask engine: test_cluster.py)."""

import io
import json
import math
import pickle
from dataclasses import replace

import numpy as np
import pytest
from commands import one_line_error, sma_rig

from sma_nodes.app.robust import (
    BandObjective,
    Member,
    Population,
    RobustSettings,
    Tolerance,
    load_population,
    robust_study,
    tail_mean,
)
from sma_nodes.core import FodSurface, Gains, RunConfig, SquareWave, Wire, simulate
from sma_nodes.core.bench import Actuator, BenchSetup, Sensors
from sma_nodes.core.optimise import starting_points
from sma_nodes.core.wirefile import WireFile, save_wire
from sma_nodes.engine.parallel import RunPool
from sma_nodes.engine.tracking import ProgressBar, TrackedPool
from sma_nodes.errors import SmaError

CONFIG = RunConfig(SquareWave(0.25, 1), Gains(0.0, 0.0, 0.0))
NOMINAL = Member(Wire(), FodSurface())
TINY = RobustSettings((0.125, 0.25), samples=2, starts=2, max_evaluations=24)


def test_default_population_draws_the_stated_tolerances_seeded():
    wires = Population().sample(1000, seed=3)
    assert wires == Population().sample(1000, seed=3)
    assert wires != Population().sample(1000, seed=4)
    d = np.array([m.wire.diameter for m in wires]) / Wire().diameter
    h = np.array([m.wire.convection for m in wires]) / Wire().convection
    t = np.array([m.wire.t_ambient for m in wires])
    assert 0.95 <= d.min() < 0.951 and 1.049 < d.max() <= 1.05
    assert 0.80 <= h.min() < 0.804 and 1.196 < h.max() <= 1.20
    assert 20.0 <= t.min() < 20.1 and 29.9 < t.max() <= 30.0
    # everything else is the thesis's wire and surface
    assert {m.wire.length for m in wires} == {Wire().length}
    assert {m.surface for m in wires} == {FodSurface()}


def test_the_objective_is_the_aggregate_of_independent_runs():
    members = Population().sample(3, seed=1)
    x = np.array([1.1477, 0.4265, 1.346])
    by_hand = np.array([[simulate(RunConfig(SquareWave(f, 1), Gains(*x), wire=m.wire,
                                            surface=m.surface)).costs.value("j1", True)
                         for f in (0.125, 0.25)] for m in members])
    objective = BandObjective(CONFIG, (0.125, 0.25), members)
    assert np.array_equal(objective.errors(x), by_hand)
    assert objective(x) == pytest.approx(by_hand.mean())
    worst = BandObjective(CONFIG, (0.125, 0.25), members, aggregate="max", risk="worst")
    assert worst(x) == by_hand.max()
    weighted = BandObjective(CONFIG, (0.125, 0.25), members, aggregate="weighted",
                             weights=(1.0, 3.0), risk="cvar:0.5")
    per_wire = by_hand @ np.array([0.25, 0.75])
    assert weighted(x) == pytest.approx(np.sort(per_wire)[-2:].mean())
    assert pickle.loads(pickle.dumps(weighted))(x) == weighted(x)
    # the objective takes vectors and (today's optimiser) Gains alike
    assert objective(Gains(*x)) == objective(x)


def test_cvar_is_the_mean_of_the_worst_tail():
    values = np.arange(10.0)
    assert tail_mean(values, 0.9) == 9.0
    assert tail_mean(values, 0.8) == 8.5
    assert tail_mean(values, 0.5) == 7.0
    assert tail_mean(values, 0.15) == pytest.approx(values[1:].mean())  # ceil(8.5) = 9


def test_population_file_ranges_base_and_standard_errors(tmp_path):
    save_wire(tmp_path / "fitted.yaml", WireFile(
        Wire(convection=80.0), FodSurface(x2=0.05),
        {"standard_errors": {"convection": 2.0, "x2": 0.001}}))
    (tmp_path / "pop.yaml").write_text(
        "base: fitted.yaml\nstandard_errors: true\n"
        "tolerances:\n  wire.t_ambient: {range: [15, 35]}\n  r_austenite: {relative: 0.1}\n")
    population = load_population(tmp_path / "pop.yaml")
    assert population.base.wire.convection == 80.0
    assert [t.kind for t in population.tolerances] == ["normal", "normal", "range", "relative"]
    wires = population.sample(400, seed=1)
    h = np.array([m.wire.convection for m in wires])
    assert abs(h.mean() - 80.0) < 0.5 and 1.7 < h.std() < 2.3 and np.ptp(h) <= 12.0 + 1e-9
    x2 = np.array([m.surface.x2 for m in wires])
    assert abs(x2.mean() - 0.05) < 3e-4
    assert all(15.0 <= m.wire.t_ambient <= 35.0 for m in wires)
    # a fitted wire file alone is a population drawn from its standard errors
    alone = load_population(tmp_path / "fitted.yaml")
    assert [(t.name, t.a) for t in alone.tolerances] == [("convection", 2.0), ("x2", 0.001)]


@pytest.mark.parametrize("text, fragment", [
    ("tolerances:\n  wire.colour: {relative: 0.1}\n", "wire.colour: not a field"),
    ("tolerances:\n  diameter: {relative: 1.5}\n", "diameter.relative = 1.5"),
    ("tolerances:\n  t_ambient: {range: [30, 20]}\n", "needs LOW < HIGH"),
    ("tolerances:\n  t_ambient: {uniform: 3}\n", "t_ambient = {'uniform': 3}"),
    ("tolerances:\n  convection: {normal: .nan}\n", "convection.normal = nan"),
    ("tolerances: {}\n", "no tolerances"),
    ("bogus: 1\n", "unknown key(s) ['bogus']"),
    ("standard_errors: true\ntolerances:\n  x2: {normal: 0.1}\n", "needs a fitted 'base'"),
    ("[1, 2]\n", "got list"),
    # bench.* entries (a bench parameter drawn a member) and choice
    ("tolerances:\n  bench.current_delay: {relative: 0.1}\n",
     "bench.current_delay = {'relative': 0.1}: must be {choice"),
    ("tolerances:\n  bench.current_delay: {choice: [0, -1]}\n",
     "current_delay = -1: must be in [0, 100000]"),
    ("tolerances:\n  bench.current_delay: {range: [0, 1.5]}\n",
     "current_delay = 1.5: must be a whole number"),
    ("tolerances:\n  bench.current_delay: {choice: []}\n",
     "bench.current_delay.choice = []: must be a list"),
    ("tolerances:\n  bench.sensor_noise: {range: [0.1, 0.1]}\n",
     "needs LOW < HIGH"),
    ("tolerances:\n  bench.score: {range: [0, 1]}\n",
     "use {choice: [...]}"),
    ("tolerances:\n  bench.colour: {choice: [1]}\n",
     "bench.colour: not a bench parameter"),
    ("tolerances:\n  bench.noise_seed: {choice: [1, 2]}\n",
     "bench.noise_seed: is drawn for every wire"),
    ("tolerances:\n  wire.length: {choice: [0.3, x]}\n",
     "wire.length.choice = 'x': must be a finite number"),
])
def test_bad_population_files_are_refused_with_one_line(tmp_path, text, fragment):
    path = tmp_path / "pop.yaml"
    path.write_text(text)
    with pytest.raises(SmaError) as error:
        load_population(path)
    assert str(error.value).startswith(f"{path}: ") and "\n" not in str(error.value)
    assert fragment in str(error.value)


def test_impossible_tolerances_name_the_constraint():
    population = Population(tolerances=(Tolerance("wire", "a_f", "range", 0.0, 1.0),))
    with pytest.raises(SmaError, match="a_f"):
        population.sample(1, seed=1)


def test_robust_study_compares_robust_nominal_and_per_frequency_optima():
    result = robust_study(CONFIG, TINY, pool=RunPool(1))
    robust, nominal = result.robust, result.nominal
    assert [c.name for c in result.per_frequency] == ["0.125 Hz", "0.25 Hz"]
    # the robust optimum is its objective's value there, no worse than its best start
    assert result.objective.score(robust.errors) == robust.cost
    assert robust.cost <= min(result.objective(s) for s in starting_points(CONFIG.space(), 2, 1))
    # the nominal optimum's cost is its e_n on the base wire: recompute it independently
    base = [simulate(RunConfig(SquareWave(f, 1), Gains(*nominal.x))).costs.value("j1", True)
            for f in (0.125, 0.25)]
    assert nominal.cost == pytest.approx(np.mean(base), rel=1e-12)
    summary = json.loads(json.dumps(result.summary()))
    assert summary["wires"] == 2 and len(summary["robust"]["per_frequency"]) == 2
    assert summary["robust"]["worst"] == robust.errors.max()


class _Stop(Exception):
    pass


class _StopAfter(ProgressBar):
    """A progress bar that stops the study after ``tasks`` finished tasks."""

    def __init__(self, tasks: int) -> None:
        super().__init__(io.StringIO())
        self.left = tasks

    def advance(self, runs: int) -> None:
        super().advance(runs)
        self.left -= 1
        if self.left == 0:
            raise _Stop


def test_a_stopped_study_resumes_from_its_journal_with_the_same_result(tmp_path):
    journal = tmp_path / "robust.jsonl"
    header = {"study": "tiny"}
    whole = robust_study(CONFIG, TINY, pool=RunPool(1))
    with pytest.raises(_Stop), TrackedPool(RunPool(1), journal, header, _StopAfter(3)) as pool:
        robust_study(CONFIG, TINY, pool=pool)
    bar = ProgressBar(io.StringIO())
    with TrackedPool(RunPool(1), journal, header, bar) as pool:
        resumed = robust_study(CONFIG, TINY, pool=pool)
        assert pool.reused == 3
    assert np.array_equal(resumed.robust.x, whole.robust.x)
    assert resumed.robust.cost == whole.robust.cost
    for a, b in zip(resumed.per_frequency, whole.per_frequency):
        assert np.array_equal(a.errors, b.errors)
    shown = bar.stream.getvalue()
    assert "(2 from the journal)" in shown and "runs/s" in shown and "ETA" in shown
    with pytest.raises(SmaError, match="journal of another study"):
        TrackedPool(RunPool(1), journal, {"study": "other"})


def test_progress_bar_counts_runs_of_searches():
    bar = ProgressBar(io.StringIO())
    with TrackedPool(RunPool(1), progress=bar) as pool:
        robust_study(CONFIG, RobustSettings((0.25,), samples=3, starts=1, max_evaluations=10,
                                            compare=False), pool=pool)
    lines = bar.stream.getvalue().splitlines()
    assert any(line.startswith("robust [") and "1/1 tasks" in line for line in lines)
    # one search of 10 evaluations, 3 wires x 1 frequency each, then the population check
    assert bar.total_runs == 10 * 3 + 3


def test_cli_robust_optimisation_json_and_plot(tmp_path):
    plot = tmp_path / "robust.png"
    out = sma_rig("optimise", "--frequencies", "0.125,0.25", "--cycles", "1",
                  "--population-samples", "2", "--starts", "1", "--max-evaluations", "12",
                  "--risk", "cvar:0.5", "--workers", "1", "--plot", str(plot), "--json")
    summary = json.loads(out.stdout)
    assert summary["wires"] == 2 and summary["frequencies"] == [0.125, 0.25]
    assert len(summary["per_frequency"]) == 2 and summary["nominal"] is not None
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    x = summary["robust"]["x"]
    again = BandObjective(RunConfig(SquareWave(0.25, 1), Gains(0, 0, 0)), (0.125, 0.25),
                          Population().sample(2, 1), risk="cvar:0.5")
    assert again(np.array(x)) == summary["robust"]["cost"]
    # the plot is never overwritten
    one_line_error(sma_rig("optimise", "--frequencies", "0.25", "--plot", str(plot), ok=False),
                   "exists: not overwritten")


@pytest.mark.parametrize("args, fragment", [
    (["--frequencies", "0.1,x"], "--frequencies takes comma-separated numbers"),
    (["--frequencies", "0.1,-2"], "frequencies = -2.0"),
    (["--frequencies", "0.1", "--risk", "cvar:1.5"], "risk = 'cvar:1.5'"),
    (["--frequencies", "0.1,0.2", "--aggregate", "weighted"], "needs 2 weights"),
    (["--frequencies", "0.1", "--weights", "1"], "apply to --aggregate weighted only"),
    (["--population-samples", "0"], "population-samples = 0"),
    (["--population", "/nonexistent/pop.yaml"], "cannot read the population file"),
    (["--frequencies", "0.1", "--step"], "need a square wave"),
    (["--frequencies", "0.1", "--cluster", "local:two"], "cluster = 'local:two'"),
    (["--cluster", "udp://x:1"], "cluster = 'udp://x:1'"),
])
def test_bad_robust_arguments_give_one_line_and_status_2(args, fragment):
    one_line_error(sma_rig("optimise", *args, ok=False), fragment)


def test_frequencies_must_be_finite():
    with pytest.raises(SmaError):
        RobustSettings((math.inf,))


def test_progress_bar_beats_while_a_long_task_runs():
    import time

    bar = ProgressBar(io.StringIO(), heartbeat_s=0.05)
    bar.begin("robust", 2, 0)
    deadline = time.monotonic() + 60
    while len(bar.stream.getvalue().splitlines()) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    bar.close()
    lines = bar.stream.getvalue().splitlines()
    assert len(lines) >= 3 and all("0/2 tasks" in line and "elapsed" in line for line in lines)


# ---------------------------------------------------------------- tuning against noise

NOISY = BenchSetup(Sensors(noise=0.05, seed=0))
NOISY_CONFIG = RunConfig(SquareWave(0.25, 1), Gains(0.0, 0.0, 0.0), bench=NOISY)
PID = np.array([1.1477, 0.4265, 1.346])


def _noise_seeds(members) -> list[int]:
    return [dict(m.bench)["noise_seed"] for m in members]


def test_noisy_robust_cost_is_the_mean_over_the_drawn_noise_seeds():
    members = load_population("nominal").sample(3, seed=1, bench=NOISY)
    seeds = _noise_seeds(members)
    # the documented draw: the i-th of default_rng([17, seed, noise_seed]) over [0, 2**32)
    assert seeds == np.random.default_rng([17, 1, 0]).integers(0, 2**32, 3).tolist()
    by_hand = [simulate(RunConfig(SquareWave(0.25, 1), Gains(*PID),
                                  bench=BenchSetup(Sensors(noise=0.05, seed=s))))
               .costs.value("j1", True) for s in seeds]
    assert len(set(by_hand)) == 3  # the seeds reach the runs: three noise realisations
    objective = BandObjective(NOISY_CONFIG, (0.25,), members)
    assert objective(PID) == pytest.approx(np.mean(by_hand), rel=1e-12)
    assert pickle.loads(pickle.dumps(objective))(PID) == objective(PID)  # any engine


def test_noise_seeds_are_one_a_member_reproducible_and_leave_the_wires_alone():
    members = Population().sample(8, seed=1, bench=NOISY)
    assert members == Population().sample(8, seed=1, bench=NOISY)
    seeds = _noise_seeds(members)
    assert len(set(seeds)) == 8
    assert seeds != _noise_seeds(Population().sample(8, seed=2, bench=NOISY))
    other = Population().sample(8, seed=1, bench=BenchSetup(Sensors(noise=0.05, seed=5)))
    assert set(_noise_seeds(other)).isdisjoint(seeds)  # --noise-seed: other realisations
    # the same wires as drawn without a bench; a perfect bench draws nothing at all
    plain = Population().sample(8, seed=1)
    assert [(m.wire, m.surface) for m in members] == [(m.wire, m.surface) for m in plain]
    assert Population().sample(8, seed=1, bench=BenchSetup()) == plain
    assert all(m.bench == () for m in plain)
    assert Population().describe(BenchSetup()) == Population().describe()
    assert Population().describe(NOISY).endswith("; a noise seed per wire")


def test_drawn_delays_reach_each_members_run(tmp_path):
    (tmp_path / "pop.yaml").write_text(
        "tolerances:\n  bench.current_delay: {choice: [0, 2]}\n"
        "  bench.sensor_delay: {range: [0, 3]}\n")
    population = load_population(tmp_path / "pop.yaml")
    members = population.sample(40, seed=1, bench=BenchSetup())
    objective = BandObjective(CONFIG, (0.25,), members)
    current = [objective.run_config(PID, m, 0.25).bench.actuator.delay for m in members]
    sensor = [objective.run_config(PID, m, 0.25).bench.sensors.delay for m in members]
    assert current == [dict(m.bench)["current_delay"] for m in members]
    assert set(current) == {0, 2} and set(sensor) == {0, 1, 2, 3}
    assert all(isinstance(d, int) for d in sensor)
    assert all("noise_seed" not in dict(m.bench) for m in members)  # no noise: no seed
    assert {m.wire for m in members} == {Wire()}
    # a member's cost is the run with its delays, built by hand
    member = next(m for m in members if dict(m.bench) == {"current_delay": 2, "sensor_delay": 3})
    by_hand = simulate(RunConfig(SquareWave(0.25, 1), Gains(*PID), bench=BenchSetup(
        Sensors(delay=3), Actuator(delay=2)))).costs.value("j1", True)
    assert objective.nominal(member)(PID) == by_hand


def test_cli_bad_bench_entry_or_noiseless_nominal_is_refused_before_any_work(tmp_path):
    path, journal = tmp_path / "pop.yaml", tmp_path / "robust.jsonl"
    path.write_text("tolerances:\n  bench.current_delay: {choice: [0, -1]}\n")
    one_line_error(sma_rig("optimise", "--population", str(path), "--journal", str(journal),
                           ok=False), f"{path}: bench.current_delay.choice = [0, -1]")
    one_line_error(sma_rig("optimise", "--population", "nominal", "--journal", str(journal),
                           ok=False), "members differ only in their noise seeds")
    assert not journal.exists()  # nothing written


def test_cli_robust_tuning_on_a_noisy_bench_draws_a_noise_seed_a_member():
    out = sma_rig("optimise", "--population", "nominal", "--population-samples", "2",
                  "--sensor-noise", "0.05", "--noise-seed", "4", "--cycles", "1",
                  "--starts", "1", "--max-evaluations", "4", "--robust-only",
                  "--workers", "1", "--json")
    summary = json.loads(out.stdout)
    seeds = [d["noise_seed"] for d in summary["bench_draws"]]
    assert seeds == np.random.default_rng([17, 1, 4]).integers(0, 2**32, 2).tolist()
    assert summary["population"].endswith("no tolerances; a noise seed per wire")
    again = BandObjective(replace(NOISY_CONFIG, bench=BenchSetup(Sensors(noise=0.05, seed=4))),
                          (0.25,), load_population("nominal").sample(
                              2, 1, BenchSetup(Sensors(noise=0.05, seed=4))))
    assert again(np.array(summary["robust"]["x"])) == summary["robust"]["cost"]
