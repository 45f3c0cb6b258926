"""Optimiser, parallel runs and the study."""

import json

import numpy as np
import pytest
from commands import sma_rig

from sma_nodes.core import Gains, RunConfig, SquareWave, simulate
from sma_nodes.core.optimise import nelder_mead, optimise, starting_points
from sma_nodes.core.parallel import RunPool
from sma_nodes.core.simulate import RunCost
from sma_nodes.core.study import bandwidth, run_study

CONFIG = RunConfig(SquareWave(0.25, 2), Gains(0.0, 0.0, 0.0))
SPACE = CONFIG.space()


def test_nelder_mead_never_ends_worse_than_its_start_and_stays_non_negative():
    cost = RunCost(CONFIG, "j1")
    start = (1.1477, 0.4265, 1.346)
    result = nelder_mead(cost, SPACE, start, max_evaluations=80)
    assert result.cost <= cost(Gains(*start))
    assert min(result.x) >= 0.0
    assert result.cost == pytest.approx(cost(result.x), rel=1e-12)


def test_seeded_starts_are_reproducible_and_include_the_given_ones():
    a = starting_points(SPACE, 5, seed=3, given=[(1.0, 2.0, 3.0)])
    b = starting_points(SPACE, 5, seed=3, given=[(1.0, 2.0, 3.0)])
    assert all((x == y).all() for x, y in zip(a, b))
    assert list(a[0]) == [1.0, 2.0, 3.0] and len(a) == 5
    c = starting_points(SPACE, 5, seed=4, given=[(1.0, 2.0, 3.0)])
    assert not all((x == y).all() for x, y in zip(a[1:], c[1:]))
    # the random starts are those drawn before the search space existed (uniform in
    # [0, 20] x [0, 12] x [0, 12], one draw per start)
    rng = np.random.default_rng(3)
    assert all((x == rng.uniform(0.0, (20.0, 12.0, 12.0))).all() for x in a[1:])


def test_parallel_runs_equal_serial_runs():
    grid = [Gains(kp, 0.3, 0.1) for kp in np.linspace(0.0, 3.0, 9)]
    cost = RunCost(CONFIG, "j2")
    serial = [cost(g) for g in grid]
    with RunPool(2) as pool:
        parallel = list(pool.map(cost, grid))
    assert parallel == serial
    assert serial == [cost(g.vector()) for g in grid]  # a vector is its parameters
    starts = starting_points(SPACE, 4, seed=1)
    one = optimise(cost, SPACE, starts, max_evaluations=40)
    with RunPool(2) as pool:
        two = optimise(cost, SPACE, starts, max_evaluations=40, pool=pool)
    assert (list(one.x), one.cost, one.evaluations) == (list(two.x), two.cost, two.evaluations)


def test_differential_evolution_is_selectable():
    result = optimise(RunCost(CONFIG, "j1"), SPACE, [np.array([1.0, 0.5, 0.5])],
                      method="differential-evolution", max_evaluations=90, seed=2)
    assert result.evaluations >= 45 and result.cost < RunCost(CONFIG, "j1")(Gains(1, 0.5, 0.5))


def test_bandwidth_is_the_highest_frequency_below_e_star():
    assert bandwidth([0.1, 0.2, 0.5, 1.0], np.array([0.1, 0.4, 0.2, 0.6]), 0.3) == 0.5
    assert bandwidth([0.1, 0.2], np.array([0.5, 0.6]), 0.3) is None


def test_study_meets_the_bar_and_cross_evaluates(tmp_path):
    from sma_nodes.report import write_report

    study = run_study(starts=2, seed=1, cycles=2, max_evaluations=40, workers=2,
                      costs=("j3",), landscape_points=4)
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
    assert json.loads((tmp_path / "study.json").read_text())["rows"][0]["meets_bar"]


def study_scheme():
    from sma_nodes.core import Scheme

    return Scheme()


def test_optimise_command_json():
    out = sma_rig("optimise", "--cost", "j1", "--frequency", "0.25", "--cycles", "2",
                  "--starts", "2", "--seed", "1", "--max-evaluations", "40", "--json")
    data = json.loads(out.stdout)
    for key in ("controller", "kp", "ki", "kd", "cost", "normalized", "evaluations",
                "wall_time_s"):
        assert key in data
    assert data["thesis"]["kp"] == 1.1477


def test_printed_values_compare_at_their_printed_precision():
    from sma_nodes.core.thesis import at_most_printed

    assert at_most_printed(1e-8, "0.0000") and at_most_printed(0.000227, "0.0002")
    assert not at_most_printed(0.00026, "0.0002") and not at_most_printed(0.0036, "0.0035252")
