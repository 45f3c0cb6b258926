"""Step-response metrics against python-control's ``step_info`` (a library we did not write) and
a hand computation of the integrals, on a step run and on each cycle of a square wave."""

import json

import control
import numpy as np
import pytest
from commands import one_line_error, sma_rig

from sma_nodes.core import Gains, RunConfig, SquareWave, Step, simulate
from sma_nodes.core.optimise import INFEASIBLE, agreement_count
from sma_nodes.core.response import (
    MOST,
    NEVER,
    Requirement,
    ResponseAccumulator,
    cost_text,
    penalised,
    step_response,
)
from sma_nodes.core.simulate import RunCost
from sma_nodes.errors import ParameterError, SmaError


def expected(t_ns, r, y):
    """One response by python-control and numpy: ``t_ns``, ``r``, ``y`` from its first sample
    to its last (the reference constant over them)."""
    t = (t_ns - t_ns[0]) * 1e-9
    x = y - y[0]
    info = control.step_info(x, t, yfinal=r[0] - y[0])
    e = r - y
    return {"rise_s": info["RiseTime"], "settling_s": info["SettlingTime"],
            "overshoot_pct": info["Overshoot"], "steady_state_error": e[-1],
            "iae": np.trapezoid(np.abs(e), t), "ise": np.trapezoid(e * e, t),
            "itae": np.trapezoid(t * np.abs(e), t)}


def assert_matches(found: dict, want: dict) -> None:
    for name, value in want.items():
        if np.isnan(value):
            assert found[name] is None, name  # python-control: NaN, never settled
        else:
            assert found[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


@pytest.mark.quick
def test_a_step_run_has_python_controls_step_info():
    # a well damped and an overshooting PID: both have a rise, a settling and an overshoot
    for gains in (Gains(4.5, 0.09, 0.001), Gains(5.0, 2.0, 0.1)):
        trj = simulate(RunConfig(Step(10.0), gains), keep_trajectory=True,
                       response=True).trajectory
        found = step_response(trj.t_ns, trj.reference, trj.contraction)
        start = int(np.flatnonzero(trj.reference != 0)[0])
        want = expected(trj.t_ns[start:], trj.reference[start:], trj.contraction[start:])
        assert found["responses"] == 1
        assert_matches(found["by_step"][0], want)
        assert found["worst"]["overshoot_pct"] == found["mean"]["overshoot_pct"]
    assert want["overshoot_pct"] > 5.0  # the second one does overshoot: the metric is tested


@pytest.mark.quick
def test_each_cycle_of_a_square_wave_is_one_response():
    config = RunConfig(SquareWave(0.1, 3), Gains(4.5, 0.09, 0.001))
    result = simulate(config, keep_trajectory=True, response=True)
    trj = result.trajectory
    r = trj.reference
    rises = np.flatnonzero((r != 0) & (np.concatenate(([0.0], r[:-1])) == 0))
    assert len(rises) == 3 == result.response["responses"]
    for k, start in enumerate(rises):
        end = start + int(np.flatnonzero(r[start:] == 0)[0]) if (r[start:] == 0).any() \
            else len(r)
        want = expected(trj.t_ns[start:end], r[start:end], trj.contraction[start:end])
        assert_matches(result.response["by_step"][k], want)
    worst = result.response["worst"]
    for name in ("rise_s", "settling_s", "iae", "itae"):
        assert worst[name] == max(s[name] for s in result.response["by_step"])


def test_chunks_do_not_change_the_metrics():
    """Fed in chunks of any size (a chunk may end anywhere, on a switch too) or at once."""
    trj = simulate(RunConfig(SquareWave(0.25, 2), Gains(5.0, 2.0, 0.1)),
                   keep_trajectory=True).trajectory
    whole = step_response(trj.t_ns, trj.reference, trj.contraction)
    rng = np.random.default_rng(5)
    for _ in range(5):
        cuts = np.sort(rng.choice(np.arange(1, len(trj)), size=40, replace=False))
        accumulator = ResponseAccumulator()
        for a, b in zip([0, *cuts], [*cuts, len(trj)]):
            accumulator.feed(trj.t_ns[a:b], trj.reference[a:b], trj.contraction[a:b])
        chunked = accumulator.result()
        for one, other in zip(chunked["by_step"], whole["by_step"]):
            for name, value in other.items():
                assert one[name] == (value if value is None
                                     else pytest.approx(value, rel=1e-12, abs=1e-15)), name


def test_an_unsettled_response_is_the_worst_and_left_out_of_the_mean():
    """A response that never enters the band: rise and settling None, counted, the worst None;
    a response met at its second sample: rise 0, settled one sample after its start."""
    ms = 1_000_000
    r = np.concatenate((np.ones(500), np.zeros(500), np.ones(500)))
    y = np.concatenate(([0.0], np.full(499, 0.5), np.zeros(501), np.ones(499)))
    t = np.arange(len(r), dtype=np.int64) * ms
    found = step_response(t, r, y)
    assert found["responses"] == 2 and found["unsettled"] == 1
    first, second = found["by_step"]
    assert first["rise_s"] is None and first["settling_s"] is None
    assert first["steady_state_error"] == 0.5 and first["overshoot_pct"] == 0.0
    assert second["rise_s"] == 0.0 and second["settling_s"] == pytest.approx(1e-3)
    assert found["worst"]["settling_s"] is None and found["mean"]["settling_s"] == 1e-3
    assert first["iae"] == pytest.approx(0.5 * 1e-3 * (1.0 + 0.5) + 0.5 * 498e-3)  # trapezoid


@pytest.mark.quick
def test_iae_ise_itae_costs_are_the_sums_over_the_responses():
    """The optimiser's costs: the responses' integrals summed, normalized by the same integral
    of the reference (closed forms: a constant target over the response's duration)."""
    config = RunConfig(SquareWave(0.25, 2), Gains(5.0, 2.0, 0.1))
    result = simulate(config, keep_trajectory=True, response=True)
    steps = result.response["by_step"]
    r, t = result.trajectory.reference, result.trajectory.t_ns * 1e-9
    rises = np.flatnonzero((r != 0) & (np.concatenate(([0.0], r[:-1])) == 0))
    ends = [int(k) for k in np.flatnonzero((r == 0) & (np.concatenate(([0.0], r[:-1])) != 0))]
    durations = [t[e - 1] - t[s] for s, e in zip(rises, [*ends, len(r)])]
    level = r[rises[0]]
    scales = {"iae": level * sum(durations), "ise": level ** 2 * sum(durations),
              "itae": level * sum(d * d for d in durations) / 2}
    for name in ("iae", "ise", "itae"):
        total = sum(s[name] for s in steps)
        assert result.costs.value(name) == pytest.approx(total, rel=1e-12)
        assert result.costs.value(name, True) == pytest.approx(total / scales[name], rel=1e-9)
        assert RunCost(config, name)(config.controller) == pytest.approx(total, rel=1e-12)
    with pytest.raises(SmaError, match="no step response was computed"):
        simulate(config).costs.value("iae")


def test_optimise_minimises_a_response_cost_from_the_command_line(tmp_path):
    out = sma_rig("optimise", "--cost", "iae", "--frequency", "1", "--cycles", "1",
                  "--method", "nelder-mead", "--starts", "1", "--max-evaluations", "20",
                  "--journal", str(tmp_path / "journal"), "--json")
    summary = json.loads(out.stdout)
    assert summary["cost_function"] == "iae"
    best = simulate(RunConfig(SquareWave(1.0, 1), Gains(summary["kp"], summary["ki"],
                                                        summary["kd"])), response=True)
    assert summary["cost"] == pytest.approx(best.costs.iae, rel=1e-12)
    assert summary["normalized"] == pytest.approx(best.costs.iae_normalized, rel=1e-12)


def test_a_requirement_is_parsed_checked_and_penalised():
    response = {"responses": 2, "worst": {"overshoot_pct": 6.0, "settling_s": None,
                                          "steady_state_error": -0.3}}
    over, settle, error = (Requirement.parse(t) for t in
                           ("overshoot<=5", "settling<=2", "steady-state-error <= 0.5"))
    assert (over.name, over.bound, str(over)) == ("overshoot", 5.0, "overshoot<=5")
    assert over.violation(response) == pytest.approx(0.2)  # 6 against 5: 20 % over
    assert settle.violation(response) == NEVER  # never settled: broken, worse than any miss
    tight = Requirement.parse("overshoot<=0.00001")
    assert tight.violation(response) == MOST < NEVER  # a miss is capped below "never"
    assert error.violation(response) == 0.0  # |-0.3| <= 0.5
    assert error.report(response) == {"require": "steady-state-error<=0.5", "value": 0.3,
                                      "met": True, "active": False}
    assert penalised(7.0, response, [error]) == 7.0
    assert penalised(7.0, response, [over, error]) == pytest.approx(INFEASIBLE + 0.2)
    # penalised searches never agree (1 % of 1e9 would make every infeasible one agree)
    assert agreement_count([INFEASIBLE + 0.05, INFEASIBLE + 3.0, INFEASIBLE + 900.0]) == 0
    assert agreement_count([2.0, 2.01, INFEASIBLE + 0.05]) == 2
    # progress lines show the miss, not the penalty
    assert cost_text(penalised(7.0, response, [over, error])) == (
        "infeasible (requirements missed by 0.2)")
    assert cost_text(7.0) == "7"
    for bad in ("overshoot", "overshoot<5", "bogus<=1", "rise<=x", "rise<=-1", "rise<=inf"):
        with pytest.raises(ParameterError, match="require"):
            Requirement.parse(bad)


def test_optimise_meets_a_requirement_the_unconstrained_optimum_breaks(tmp_path):
    """The same Nelder-Mead search from the thesis's gains, with and without a bound on the
    steady-state error: without, its optimum breaks the bound; with, it meets it, leans on it
    (active) and costs more - and an independent run of its gains has the reported value."""
    run = ["optimise", "--frequency", "0.25", "--cycles", "1", "--method", "nelder-mead",
           "--starts", "1", "--start", "1.1477,0.4265,1.346", "--max-evaluations", "150",
           "--json"]
    free = json.loads(sma_rig(*run).stdout)
    bound = json.loads(sma_rig(*run, "--require", "steady-state-error<=0.2").stdout)

    def worst_error(summary):
        gains = Gains(summary["kp"], summary["ki"], summary["kd"])
        return abs(simulate(RunConfig(SquareWave(0.25, 1), gains), response=True)
                   .response["worst"]["steady_state_error"])

    assert worst_error(free) > 0.2
    (report,) = bound["requirements"]
    assert report["met"] and report["value"] <= 0.2
    assert report["value"] == pytest.approx(worst_error(bound), rel=1e-12)
    assert report["active"] is (report["value"] >= 0.99 * 0.2)
    assert bound["cost"] >= free["cost"]


@pytest.mark.parametrize("args, fragment", [
    (["--require", "bogus<=3"], "require = 'bogus<=3'"),
    (["--require", "overshoot<=5", "--frequencies", "0.25,0.5"], "--require overshoot<=5"),
])
def test_a_bad_requirement_is_refused_in_one_line(args, fragment):
    one_line_error(sma_rig("optimise", "--frequency", "0.25", *args, ok=False), fragment)
