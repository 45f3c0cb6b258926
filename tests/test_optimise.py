"""Optimiser, parallel runs and the study."""

import json

import numpy as np
import pytest
from commands import one_line_error, sma_rig
from scipy import optimize as scipy_optimize

from sma_nodes.app.study import bandwidth, run_study, table_rows
from sma_nodes.core import Gains, RunConfig, SquareWave, simulate
from sma_nodes.core.optimise import (
    BUDGETS,
    GLOBAL_METHODS,
    nelder_mead,
    optimise,
    starting_points,
)
from sma_nodes.core.simulate import RunCost
from sma_nodes.engine.parallel import RunPool
from sma_nodes.errors import ParameterError

CONFIG = RunConfig(SquareWave(0.25, 2), Gains(0.0, 0.0, 0.0))
PID_SPACE = CONFIG.space()  # the controller's declared space (pid: kp, ki, kd)
THESIS = (1.1477, 0.4265, 1.346)


class Counting:
    """x -> cost, remembering every point asked for."""

    def __init__(self, evaluate) -> None:
        self.evaluate, self.points, self.costs = evaluate, [], []

    def __call__(self, x):
        self.points.append(np.array(x, dtype=float))
        self.costs.append(self.evaluate(x))
        return self.costs[-1]


def test_nelder_mead_never_ends_worse_than_its_start_and_stays_in_the_space():
    cost = RunCost(CONFIG, "j1")
    result = nelder_mead(cost, PID_SPACE, THESIS, max_evaluations=80)
    assert result.cost <= cost(np.array(THESIS)) and result.evaluations <= 80
    assert np.all(result.x >= PID_SPACE.low) and np.all(result.x <= PID_SPACE.high)
    assert result.cost == pytest.approx(cost(result.x), rel=1e-12)


def test_nelder_mead_equals_the_thesis_era_search_to_the_bit():
    """The vector API's search equals scipy's bounded Nelder-Mead on the gains with
    fminsearch's tolerances, written out here as the optimiser had it before the space."""
    cost = RunCost(CONFIG, "j1")
    calls = []

    def objective(x):
        calls.append(1)
        return cost(Gains(*np.maximum(x, 0.0)))

    for start in [THESIS, *starting_points(PID_SPACE, 2, seed=1)]:
        calls.clear()
        old = scipy_optimize.minimize(objective, np.asarray(start, dtype=float),
                                      method="Nelder-Mead", bounds=[(0.0, None)] * 3,
                                      options={"xatol": 1e-4, "fatol": 1e-4, "maxfev": 120,
                                               "maxiter": 120})
        new = optimise(cost, PID_SPACE, [np.array(start)], max_evaluations=120)
        assert new.x.tolist() == np.maximum(old.x, 0.0).tolist()
        assert (new.cost, new.evaluations) == (old.fun, len(calls))


def test_seeded_starts_are_reproducible_include_the_given_ones_and_draw_the_old_points():
    a = starting_points(PID_SPACE, 5, seed=3, given=[(1.0, 2.0, 3.0)])
    b = starting_points(PID_SPACE, 5, seed=3, given=[(1.0, 2.0, 3.0)])
    assert [p.tolist() for p in a] == [p.tolist() for p in b]
    assert a[0].tolist() == [1.0, 2.0, 3.0] and len(a) == 5
    assert a[1].tolist() != starting_points(PID_SPACE, 5, seed=4, given=[(1, 2, 3)])[1].tolist()
    rng = np.random.default_rng(3)  # the thesis-era draw: uniform in [0, (20, 12, 12)]
    assert [p.tolist() for p in a[1:]] == [list(rng.uniform(0.0, (20.0, 12.0, 12.0)))
                                           for _ in range(4)]
    with pytest.raises(ParameterError, match="kd"):
        starting_points(PID_SPACE, 1, seed=1, given=[(1.0, 2.0, -3.0)])


def test_parallel_runs_equal_serial_runs():
    grid = [Gains(kp, 0.3, 0.1) for kp in np.linspace(0.0, 3.0, 9)]
    cost = RunCost(CONFIG, "j2")
    serial = [cost(g) for g in grid]
    with RunPool(2) as pool:
        parallel = list(pool.map(cost, grid))
    assert parallel == serial
    assert serial == [cost(g.vector()) for g in grid]  # a vector is its parameters
    starts = starting_points(PID_SPACE, 4, seed=1)
    one = optimise(cost, PID_SPACE, starts, max_evaluations=40)
    with RunPool(2) as pool:
        two = optimise(cost, PID_SPACE, starts, max_evaluations=40, pool=pool)
    assert (one.x.tolist(), one.cost, one.evaluations) == (two.x.tolist(), two.cost,
                                                           two.evaluations)


@pytest.mark.parametrize("method", GLOBAL_METHODS)
def test_global_methods_are_seeded_bounded_and_refine_the_given_start(method):
    cost = RunCost(CONFIG, "j1")
    runs = []
    for seed in (2, 2, 3):
        counting = Counting(cost)
        result = optimise(counting, PID_SPACE, [np.array(THESIS)], method=method,
                          max_evaluations=150, seed=seed)
        runs.append((result, counting.points))
        assert result.evaluations == len(counting.points) <= 150
        assert result.cost == min(counting.costs) == cost(result.x)  # the best run is kept
        assert result.cost < cost(np.array(THESIS))
        points = np.array(counting.points)
        assert np.all(points >= 0.0) and np.all(points <= 1000.0)
        assert any(np.allclose(p, THESIS, rtol=1e-12) for p in counting.points)
        assert [r.phase for r in result.starts][:2] == ["global", "polish"]
    (a, pa), (b, pb), (_, pc) = runs
    assert [p.tolist() for p in pa] == [p.tolist() for p in pb]  # same seed: same runs
    assert (a.x.tolist(), a.cost) == (b.x.tolist(), b.cost)
    assert [p.tolist() for p in pa] != [p.tolist() for p in pc]  # another seed: others


@pytest.mark.parametrize("method", GLOBAL_METHODS)
def test_global_methods_find_the_025_hz_j1_optimum_at_their_defaults(method):
    """The issue's bar: default budget, seed 1, within 1 % of the best Nelder-Mead
    multi-start result (e_n 0.474423, Kp 0.175, Ki = Kd = 0) on the 5-cycle 0.25 Hz J1 run."""
    config = RunConfig(SquareWave(0.25, 5), Gains(0.0, 0.0, 0.0))
    result = optimise(RunCost(config, "j1"), PID_SPACE, [], method=method,
                      seed=1)
    assert result.evaluations <= BUDGETS[method]
    e_n = RunCost(config, "j1", normalized=True)(Gains(*result.x))
    assert e_n <= 0.474423 * 1.01


@pytest.mark.parametrize("method", GLOBAL_METHODS)
@pytest.mark.parametrize(("cost", "frequency", "best"), [
    ("j3", 0.125, 0.000455697),  # Kp 13.16, Ki 11.05, Kd 11.01: far out along a flat valley
    ("j2", 0.08, 0.00357251),    # Kp 11.23, Ki 9.62, Kd 9.56: a narrow ridge by the thesis's
])
def test_global_methods_meet_the_hardest_study_rows(method, cost, frequency, best):
    """Two rows of Tables 6.2-6.3 as `sma-rig study --method M --seed 1` runs them (the
    thesis's gains given, default budget, the row's seed 1 + its index), each within 1 % of the
    8-start Nelder-Mead study's e_n. They failed before: CMA-ES's runs from the cube's centre
    never reached the J3 valley (+5.3 %), and TPE's polish skipped the thesis's start when it
    had sampled near it (J2 0.08 Hz: +7.2 %)."""
    index, row = next((k, r) for k, r in enumerate(table_rows())
                      if (r.cost, r.frequency) == (cost, frequency))
    config = RunConfig(SquareWave(frequency, 5), Gains(0.0, 0.0, 0.0))
    result = optimise(RunCost(config, cost), PID_SPACE, [np.array(row.thesis_gains.vector())],
                      method=method, seed=1 + index)  # the study optimises J itself
    assert result.evaluations <= BUDGETS[method]
    assert RunCost(config, cost, normalized=True)(result.x) <= best * 1.01


@pytest.mark.parametrize("method, budget", [("simplex", None), ("cma", 0), ("tpe", 2.5)])
def test_bad_methods_and_budgets_are_refused(method, budget):
    with pytest.raises(ParameterError):
        optimise(RunCost(CONFIG, "j1"), PID_SPACE, [np.array(THESIS)],
                 method=method, max_evaluations=budget)


def test_bandwidth_is_the_highest_frequency_below_e_star():
    assert bandwidth([0.1, 0.2, 0.5, 1.0], np.array([0.1, 0.4, 0.2, 0.6]), 0.3) == 0.5
    assert bandwidth([0.1, 0.2], np.array([0.5, 0.6]), 0.3) is None


def test_study_meets_the_bar_and_cross_evaluates(tmp_path):
    from sma_nodes.app.reports import write_report

    study = run_study(starts=2, seed=1, cycles=2, max_evaluations=40, workers=2,
                      costs=("j3",), landscape_points=4)
    assert study.method == "nelder-mead"
    assert len(study.rows) == 6 and all(r.meets_bar for r in study.rows)
    matrix = study.cross["pid"]["j3"]
    assert matrix.shape == (6, 6)
    for i, row in enumerate(study.rows):  # diagonal = the row's own optimum
        assert matrix[i, i] == pytest.approx(row.normalized, rel=1e-12)
        column = study.frequencies["j3"].index(row.row.frequency)
        again = simulate(row.row.config(2, study_scheme(), row.gains)).costs.j3_normalized
        assert matrix[i, column] == pytest.approx(again, rel=1e-12)
    report = write_report(study, tmp_path, cycles=2)
    assert "Spread tracking" in report.read_text() or "J3" in report.read_text()
    for name in ("fig_6_22_j3_cross_evaluation.png", "fig_6_5_run.png",
                 "fig_6_14_input_output_map.png", "fig_6_3_cost_landscape.png"):
        assert (tmp_path / name).stat().st_size > 5000
    rows = json.loads((tmp_path / "study.json").read_text())["rows"]
    assert rows[0]["meets_bar"]
    # each row's optimum has its step response: that of an independent run of its gains
    again = simulate(study.rows[0].row.config(2, study_scheme(), study.rows[0].gains),
                     response=True).response
    assert rows[0]["response"]["worst"] == again["worst"]
    assert f"{again['worst']['overshoot_pct']:.1f} %" in report.read_text()


def test_study_with_a_global_method_states_it(tmp_path):
    from sma_nodes.app.reports import write_report

    study = run_study(seed=1, cycles=2, max_evaluations=60, workers=2, costs=("j3",),
                      landscape_points=3, method="tpe")
    assert study.method == "tpe" and all(r.meets_bar for r in study.rows)
    assert all(r.evaluations <= 60 for r in study.rows)
    text = write_report(study, tmp_path, cycles=2).read_text()
    assert "Method: tpe" in text
    assert json.loads((tmp_path / "study.json").read_text())["method"] == "tpe"


def study_scheme():
    from sma_nodes.core import Scheme

    return Scheme()


def test_optimise_command_json():
    out = sma_rig("optimise", "--cost", "j1", "--frequency", "0.25", "--cycles", "2",
                  "--starts", "2", "--seed", "1", "--max-evaluations", "40",
                  "--method", "nelder-mead", "--json")
    data = json.loads(out.stdout)
    for key in ("controller", "kp", "ki", "kd", "cost", "normalized", "evaluations",
                "wall_time_s"):
        assert key in data
    assert data["thesis"]["kp"] == 1.1477 and data["method"] == "nelder-mead"


def test_optimise_command_with_a_global_method_and_bounds():
    data = json.loads(sma_rig("optimise", "--cycles", "2", "--method", "cma", "--seed", "4",
                              "--max-evaluations", "80", "--bounds", "kp=0.5:3",
                              "--bounds", "kd=0:0.1", "--json").stdout)
    assert data["method"] == "cma" and data["evaluations"] <= 80
    assert 0.5 <= data["kp"] <= 3.0 and 0.0 <= data["kd"] <= 0.1


def test_a_global_method_with_bounds_optimises_any_controller(tmp_path):
    """Not PID only: the search space is the controller's (sliding mode: lam, phi, k, k_eq),
    narrowed by --bounds, and the journal header names method, seed and space."""
    journal = tmp_path / "journal.jsonl"
    data = json.loads(sma_rig("optimise", "--cycles", "1", "--controller", "sliding-mode",
                              "--method", "differential-evolution", "--seed", "3",
                              "--max-evaluations", "60", "--bounds", "k=0.5:2",
                              "--journal", str(journal), "--json").stdout)
    assert data["controller"] == "sliding-mode" and data["method"] == "differential-evolution"
    assert data["evaluations"] <= 60 and 0.5 <= data["k"] <= 2.0
    header = json.loads(journal.read_text().splitlines()[0])["header"]
    assert header["method"] == "differential-evolution" and header["seed"] == 3
    assert [d[0] for d in header["space"]] == ["lam", "phi", "k", "k_eq"]
    assert header["space"][2][1:3] == [0.5, 2.0]


@pytest.mark.parametrize("args, message", [
    (["--method", "simplex"], "invalid choice: 'simplex'"),
    (["--method", "tpe", "--max-evaluations", "0"], "max_evaluations = 0"),
    (["--bounds", "kp=0:2000"], "kp.high = 2000.0: must be in [0, 1000]"),
    (["--bounds", "kp=3:1"], "kp.high = 1.0: must be > low = 3"),
    (["--bounds", "kq=0:1"], "bounds = 'kq'"),
    (["--bounds", "kp=a:b"], "bounds = 'kp=a:b'"),
    (["--start", "1,2,3000"], "start kd = 3000.0"),
    (["--compare", "cma,simplex", "--seeds", "2", "--budget", "10"], "method = 'simplex'"),
    (["--compare", "cma", "--seeds", "0", "--budget", "10"], "seeds = 0"),
    (["--compare", "cma", "--seeds", "1", "--budget", "0"], "budget = 0"),
    (["--compare", "cma"], "--compare needs --seeds N and --budget RUNS"),
])
def test_bad_optimiser_arguments_give_one_line_and_status_2(args, message):
    one_line_error(sma_rig("optimise", "--cycles", "1", *args, ok=False), message)


def test_compare_reports_sample_efficiency_and_plots(tmp_path):
    plot = tmp_path / "compare.png"
    data = json.loads(sma_rig("optimise", "--cycles", "2", "--compare",
                              "nelder-mead,differential-evolution", "--seeds", "2",
                              "--budget", "60", "--starts", "2", "--plot", str(plot),
                              "--workers", "2", "--json").stdout)
    assert plot.stat().st_size > 5000 and data["budget"] == 60
    assert set(data["methods"]) == {"nelder-mead", "differential-evolution"}
    best = min(m["final_min"] for m in data["methods"].values())
    assert data["best_known"] == pytest.approx(best, rel=1e-12)
    for m in data["methods"].values():
        assert len(m["runs_to_within"]) == 2 and m["final_min"] <= m["final_median"]
        assert all(r is None or 1 <= r <= 60 for r in m["runs_to_within"])
    again = sma_rig("optimise", "--cycles", "2", "--compare", "cma", "--seeds", "1",
                    "--budget", "10", "--plot", str(plot), ok=False)
    one_line_error(again, "exists")  # never overwritten


def test_comparison_curves_agree_with_the_search_they_trace():
    from sma_nodes.app.compare import compare

    cost = RunCost(CONFIG, "j1")
    comparison = compare(cost, PID_SPACE, ["nelder-mead", "tpe"], seeds=2, budget=40,
                         starts=1)
    for method in comparison.methods:
        curves = comparison.curves(method)
        assert curves.shape == (2, 40) and np.all(np.diff(curves, axis=1) <= 0)
        for seed, trace in zip(comparison.seeds, comparison.traces[method]):
            result = optimise(cost, PID_SPACE, starting_points(PID_SPACE, 1, seed)
                              if method == "nelder-mead" else [], method=method,
                              max_evaluations=40 if method == "tpe" else 39, seed=seed)
            assert trace.costs.min() <= result.cost + 1e-9 * result.cost
    runs = comparison.runs_to_within("tpe")
    target = comparison.best_known * 1.01
    for r, curve in zip(runs, comparison.curves("tpe")):
        assert r is None or (curve[r - 1] <= target and (r == 1 or curve[r - 2] > target))


def test_printed_values_compare_at_their_printed_precision():
    from sma_nodes.core.thesis import at_most_printed

    assert at_most_printed(1e-8, "0.0000") and at_most_printed(0.000227, "0.0002")
    assert not at_most_printed(0.00026, "0.0002") and not at_most_printed(0.0036, "0.0035252")
