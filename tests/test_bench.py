"""``sma-rig bench --quick`` reports every figure (their values are measurements, not asserted)."""

import json

import pytest
from commands import sma_rig


@pytest.mark.timeout(900)  # the bench starts a Dask LocalCluster too; slow on a loaded machine
def test_bench_quick_reports_the_figures(domain):
    out = sma_rig("bench", "--quick", "--json", timeout=900)
    figures = json.loads(out.stdout)
    for key in ("scalar_steps_per_s", "first_call_s", "parallel_runs_per_s",
                "graph_steps_per_s_single", "graph_steps_per_s_events",
                "mcap_write_msgs_per_s", "mcap_read_msgs_per_s", "pool_runs_per_s",
                "cluster_runs_per_s"):
        assert figures[key] > 0, key
    assert figures["scalar_steps"] == 19_000
    assert "study_wall_s" not in figures and "peak_rss_mb_1h" not in figures
