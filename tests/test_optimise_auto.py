"""The default optimiser, ``auto`` (issue 26): it finds the global optimum where the 8-start
Nelder-Mead does not, says how sure it is (``agreement``), is reproducible and independent of
the pool, and returns its best run on any budget; ``nelder-mead`` is unchanged to the bit."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from commands import sma_rig

from sma_nodes.app.optimise import OptimiseSettings
from sma_nodes.core import Gains, RunConfig, SquareWave, Step, controllers
from sma_nodes.core.optimise import (
    AUTO_AGREE,
    AUTO_LEAN_RUNS,
    BUDGETS,
    agreement_count,
    initial_points,
    optimise,
    simplex_search,
)
from sma_nodes.core.simulate import RunCost, agreement_floor, cost_unit
from sma_nodes.engine.parallel import RunPool
from sma_nodes.errors import SmaError

HARD = RunConfig(SquareWave(0.25, 2), Gains(0.0, 0.0, 0.0))  # the issue's case
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_auto_finds_the_025_hz_2_cycle_j1_optimum_with_agreement(seed):
    """Issue 26's case: 8-start Nelder-Mead ends at e_n 0.7696 for every seed; the optimum is
    0.5232 (Kp 0.1636, Ki = Kd = 0). Done when: e_n <= 0.5284 for seeds 1-5, with agreement."""
    result = optimise(RunCost(HARD, "j1"), HARD.space(), [], method="auto", seed=seed)
    e_n = RunCost(HARD, "j1", normalized=True)(result.x)
    assert e_n <= 0.5284
    agreed, searches = map(int, result.agreement.split("/"))
    assert agreed >= AUTO_AGREE
    assert searches == sum(s.phase == "search" for s in result.starts)
    assert result.starts[-1].phase == "polish"  # the best point, polished in the gains
    assert result.warning is None and result.evaluations <= BUDGETS["auto"]
    assert result.x[1] == result.x[2] == 0.0  # the corner of exact zeros, log0's zero band


def test_auto_is_reproducible_and_the_same_on_a_pool():
    cost = RunCost(RunConfig(SquareWave(0.5, 2), Gains()), "j2")
    space = cost.config.space()
    one = optimise(cost, space, [], method="auto", seed=3)
    again = optimise(cost, space, [], method="auto", seed=3)
    with RunPool(2) as pool:
        two = optimise(cost, space, [], method="auto", seed=3, pool=pool)
    for other in (again, two):
        assert (other.x.tolist(), other.cost, other.evaluations, other.agreement) == (
            one.x.tolist(), one.cost, one.evaluations, one.agreement)
        assert [s.x.tolist() for s in other.starts] == [s.x.tolist() for s in one.starts]
    other_seed = optimise(cost, space, [], method="auto", seed=4)
    assert [s.start.tolist() for s in other_seed.starts] != [s.start.tolist()
                                                            for s in one.starts]


class RecordingPool:
    """A pool of two 'workers' that runs in process and records what each ``map`` got."""

    workers = 2

    def __init__(self):
        self.batches = []

    def map(self, function, items):
        items = list(items)
        self.batches.append([item for item, _ in items])
        return map(function, items)


def test_over_a_pool_the_first_three_searches_start_together_the_longest_first():
    """The three searches agreement needs start at once, differential evolution first (two
    workers: its 600 runs on one, two Nelder-Mead searches on the other); the result, and the
    order the searches are reported in, are those of the search one by one."""
    cost = RunCost(HARD, "j1")
    alone = optimise(cost, HARD.space(), [], method="auto", seed=1)
    pool = RecordingPool()
    over = optimise(cost, HARD.space(), [], method="auto", seed=1, pool=pool)
    assert (over.x.tolist(), over.cost, over.evaluations, over.agreement) == (
        alone.x.tolist(), alone.cost, alone.evaluations, alone.agreement)
    assert [s.x.tolist() for s in over.starts] == [s.x.tolist() for s in alone.starts]
    first, *later = pool.batches
    assert len(first) == AUTO_AGREE and type(first[0]).__name__ == "_Global"
    assert all(isinstance(item, np.random.SeedSequence) for item in first[1:])
    assert alone.agreement.endswith("/4") and [len(b) for b in later] == [2]  # one more pair


def test_auto_refines_a_given_start_and_never_ends_above_it():
    cost = RunCost(HARD, "j3")
    thesis = np.array([1.1477, 0.4265, 1.346])
    result = optimise(cost, HARD.space(), [thesis], method="auto", seed=1)
    first = result.starts[0]
    # searched from the unit cube's image of the start (equal to ~1e-15)
    assert first.start == pytest.approx(thesis, rel=1e-12)
    assert first.cost <= cost(first.start)
    assert result.cost <= first.cost


def test_auto_warns_when_the_budget_runs_out_before_agreement():
    result = optimise(RunCost(HARD, "j1"), HARD.space(), [], method="auto", seed=1,
                      max_evaluations=200)
    assert result.evaluations <= 200
    assert result.warning is not None and "200 runs" in result.warning
    agreed, searches = map(int, result.agreement.split("/"))
    assert agreed < AUTO_AGREE and searches >= 1


def test_agreement_counts_searches_within_one_percent():
    assert agreement_count([1.0, 1.009, 1.02, math.inf]) == 2
    assert agreement_count([0.0, 0.0, 1e-12]) == 2
    assert agreement_count([]) == 0
    # an absolute floor: optima near 0 agree whatever 1 % of them is (J3 at 0.08 Hz: 1e-21)
    assert agreement_count([1e-21, 4e-12, 9e-10, 2e-9], floor=1e-9) == 3
    assert agreement_count([1e-21, 4e-12, 9e-10, 2e-9]) == 1
    assert agreement_count([100.0, 101.0, 103.0], floor=1e-9) == 2  # above it: 1 % as before
    nm = optimise(RunCost(HARD, "j1"), HARD.space(),
                  initial_points(HARD.space(), "nelder-mead", 3, 1), max_evaluations=60)
    assert nm.agreement.endswith("/3")  # Nelder-Mead's starts are its independent searches


# the previous results of `--method nelder-mead` (recorded on main at 75a9484 before auto)
NELDER_MEAD_BEFORE = [
    # controller, cost, frequency, cycles, seed: best x, cost, runs
    ("pid", "j1", 0.25, 2, 1, [7.661613867276958, 0.7946173983657516, 8.949821256508812],
     197.0184071742745, 1599),
    ("pid", "j2", 0.5, 2, 3, None, 46.086049478211294, 1403),
    ("sliding-mode", "j1", 0.25, 1, 1, None, 76.94941316494359, 3281),
]


@pytest.mark.parametrize("case", NELDER_MEAD_BEFORE, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}")
def test_nelder_mead_reproduces_its_previous_results_to_the_bit(case):
    name, cost, frequency, cycles, seed, x, value, runs = case
    config = RunConfig(SquareWave(frequency, cycles), controllers.default_params(name))
    space = config.space()
    result = optimise(RunCost(config, cost), space,
                      initial_points(space, "nelder-mead", 8, seed), method="nelder-mead",
                      seed=seed)
    assert (result.cost, result.evaluations) == (value, runs)
    if x is not None:
        assert result.x.tolist() == x


def test_nelder_mead_command_reproduces_the_issue_figures():
    out = sma_rig("optimise", "--cost", "j1", "--frequency", "0.25", "--cycles", "2",
                  "--seed", "1", "--method", "nelder-mead", "--workers", "1", "--json")
    summary = json.loads(out.stdout)
    assert [summary[k] for k in ("kp", "ki", "kd")] == NELDER_MEAD_BEFORE[0][5]
    assert (summary["cost"], summary["evaluations"]) == (197.0184071742745, 1599)
    assert summary["agreement"] == "4/8"  # 4 starts agree on the wrong valley


def test_the_default_command_is_auto_and_reports_agreement():
    out = sma_rig("optimise", "--cost", "j1", "--frequency", "0.25", "--cycles", "2",
                  "--seed", "1", "--workers", "1", "--json")
    summary = json.loads(out.stdout)
    assert summary["method"] == "auto" and summary["normalized"] <= 0.5284
    assert summary["agreement"].count("/") == 1 and summary["warning"] is None


@pytest.mark.parametrize("budget", [1, 10, 35])
def test_auto_on_a_budget_smaller_than_its_sample_returns_its_best_run(budget):
    """A budget below one Sobol sample (32 runs) still gives a result: the best run made."""
    evaluate = RunCost(HARD, "j1")
    result = optimise(evaluate, HARD.space(), [], method="auto", seed=1,
                      max_evaluations=budget)
    assert result.evaluations <= budget and math.isfinite(result.cost)
    assert result.cost == evaluate(result.x)


def test_simplex_search_in_the_unit_cube_reaches_a_corner():
    def f(u):
        return float(np.sum((np.asarray(u) - np.array([0.0, 1.0, 0.3])) ** 2))

    u, value, converged = simplex_search(f, np.array([0.5, 0.5, 0.5]), 0.1)
    assert converged and value < 1e-6 and u[0] == 0.0 and u[1] == 1.0


def _suite():
    sys.path.insert(0, str(BENCHMARKS))
    import optimiser_suite

    return optimiser_suite


# a sample of the suite's hardest configurations and seeds: where auto needed the most runs or
# the old default missed most (seed 1), and where Nelder-Mead searches alone agreed on a basin
# above the best known (PID J2 0.125 Hz x 5 seed 4, +1.4 %; inverse-PID J3 0.5 Hz x 2 seed 2,
# +1.2 %) or stopped 1.5e-6 above an optimum of ~0 (PID J3 0.08 Hz x 4 seed 5)
HARDEST = [("pid j2 0.25 Hz x3", 1), ("pid j1 0.5 Hz x3", 1), ("sliding-mode j1 0.25 Hz x2", 1),
           ("pid j2 0.125 Hz x5", 4), ("inverse-pid j3 0.5 Hz x2", 2), ("pid j3 0.08 Hz x4", 5)]


@pytest.mark.parametrize("name, seed", HARDEST)
def test_auto_meets_the_best_known_optimum_of_hard_suite_configurations(name, seed):
    suite = _suite()
    best = suite.load_best()[name]
    index = next(k for k, c in enumerate(suite.CASES) if c.name == name)
    found = suite.Search()((index, "auto", seed))
    assert suite.passes(found["e_n"], best["e_n"]), (found["e_n"], best["e_n"])


@pytest.mark.parametrize("cost", ["j1", "j2", "j3"])
@pytest.mark.parametrize("reference", [SquareWave(0.25, 2), SquareWave(0.08, 4), Step(10.0)],
                         ids=str)
def test_the_cost_unit_is_the_raw_cost_whose_normalized_error_is_one(cost, reference):
    """``cost_unit``, the scale of the agreement floor, against the normalized costs of real
    runs (eq. 6.2-6.8 divide by the cost of a contraction that stays 0)."""
    config = RunConfig(reference, Gains(1.3, 0.4, 0.2))
    if reference.targets() is None and cost != "j1":
        with pytest.raises(SmaError):
            cost_unit(config, cost)
        return
    raw, normal = RunCost(config, cost)(Gains(1.3, 0.4, 0.2)), RunCost(
        config, cost, normalized=True)(Gains(1.3, 0.4, 0.2))
    assert cost_unit(config, cost) == pytest.approx(raw / normal, rel=1e-12)
    assert agreement_floor(config, cost) == pytest.approx(1e-6 * raw / normal, rel=1e-12)
    assert cost_unit(config, "iae") is None and agreement_floor(config, "iae") == 0.0


def test_auto_stops_at_agreement_on_an_optimum_near_zero():
    """J3 at 0.08 Hz x 4: the optimum is ~0 (e_n 1e-21 and 1e-9 are the same optimum), so the
    searches agree within the floor and auto stops after a few, where without it 1 % of
    1e-21 keeps them disagreeing until the budget runs out (and auto says so)."""
    config = RunConfig(SquareWave(0.08, 4), Gains())
    cost = RunCost(config, "j3")
    floored = optimise(cost, config.space(), [], method="auto", seed=1,
                       floor=agreement_floor(config, "j3"))
    agreed, searches = map(int, floored.agreement.split("/"))
    assert floored.warning is None and agreed >= AUTO_AGREE and searches <= 4
    assert RunCost(config, "j3", normalized=True)(floored.x) < 1e-6
    bare = optimise(cost, config.space(), [], method="auto", seed=1)
    assert bare.warning is not None and bare.evaluations > floored.evaluations


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_lean_auto_finds_the_issue_optimum_in_a_fraction_of_the_runs(seed):
    """``lean`` (the default through the graph): searches of at most ``AUTO_LEAN_RUNS`` runs,
    a 50-run polish. On the issue's case it still reaches the optimum (e_n 0.5232, Kp 0.1636),
    with agreement, in under half the runs of the full search."""
    cost = RunCost(HARD, "j1")
    lean = optimise(cost, HARD.space(), [], method="auto", seed=seed, lean=True)
    full = optimise(cost, HARD.space(), [], method="auto", seed=seed)
    assert RunCost(HARD, "j1", normalized=True)(lean.x) <= 0.5284
    assert all(s.evaluations <= AUTO_LEAN_RUNS for s in lean.starts if s.phase == "search")
    assert lean.warning is None and int(lean.agreement.split("/")[0]) >= AUTO_AGREE
    assert lean.evaluations < 0.5 * full.evaluations


def test_the_graph_backend_and_a_foreign_controller_search_lean_by_default():
    assert OptimiseSettings(backend="graph").lean_search
    assert not OptimiseSettings().lean_search  # in process: a run costs a millisecond
    assert OptimiseSettings(lean=True).lean_search
    assert not OptimiseSettings(backend="graph", lean=False).lean_search
