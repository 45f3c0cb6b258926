"""``sma-rig bench --quick`` reports every figure (their values are measurements, not asserted)."""

import json

import pytest
from commands import sma_rig


@pytest.mark.timeout(900)  # the bench starts a Dask LocalCluster too, and its figures take
def test_bench_quick_reports_the_figures(domain):  # minutes on a loaded machine (900 s)
    out = sma_rig("bench", "--quick", "--json", timeout=900)
    figures = json.loads(out.stdout)
    for key in ("scalar_steps_per_s", "first_call_s", "parallel_runs_per_s",
                "graph_steps_per_s_single", "graph_steps_per_s_events",
                "mcap_write_msgs_per_s", "mcap_read_msgs_per_s", "pool_runs_per_s",
                "cluster_runs_per_s", "plain_python_steps_per_s",
                "graph_steps_per_s_composed", "pingpong_round_trips_per_s",
                "pingpong_round_trips_per_s_composed", "graph_events_to_pingpong",
                "live_slowdown", "evaluation_s_registered", "evaluation_s_foreign"):
        assert figures[key] > 0, key
    for key in ("registered", "foreign"):  # an evaluation holds its run, and more
        assert figures[f"evaluation_s_{key}"] > figures[f"evaluation_run_s_{key}"] > 0, key
    for key in ("realtime_1khz", "realtime_1khz_timer", "realtime_1khz_fifo",
                "realtime_1khz_composed"):
        realtime = figures[key]
        assert 0.0 <= realtime["answered_fraction"] <= 1.0, key
        assert realtime["p99_period_error_ms"] >= 0.0 and realtime["steps"] > 0, key
        assert abs(realtime["drift"]) < 1e-6, key  # integrates over the wall time that passed
    assert figures["scalar_steps"] == 19_000 and figures["quick"] is True
    from sma_nodes.core.controllers import names
    assert sorted(figures["scalar_by_controller"]) == sorted(names())  # every controller
    for name, kernel in figures["scalar_by_controller"].items():
        assert kernel["steps_per_s"] > kernel["plain_python_steps_per_s"] > 0, name
    for key in ("auto", "nelder_mead"):  # the main job's optimisation with each (issue 26)
        assert figures[f"main_optimise_wall_s_{key}"] > 0, key
        # both find the 0.25 Hz x 5 J1 optimum (docs/optimisation.md: e_n 0.474416-0.474423)
        assert figures[f"main_optimise_runs_{key}"] > 100, key
    assert figures["main_optimise_cost_auto"] <= figures["main_optimise_cost_nelder_mead"] * 1.01
    assert figures["main_optimise_auto_to_nelder_mead"] == pytest.approx(
        figures["main_optimise_wall_s_auto"] / figures["main_optimise_wall_s_nelder_mead"])
    assert "study_wall_s" not in figures and "peak_rss_mb_1h" not in figures
