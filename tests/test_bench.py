"""``sma-rig bench --quick`` reports every figure (their values are measurements, not asserted)."""

import json
import subprocess
import sys


def test_bench_quick_reports_the_figures(domain):
    out = subprocess.run([sys.executable, "-m", "sma_nodes.cli", "bench", "--quick", "--json"],
                         capture_output=True, text=True, timeout=600, check=True)
    figures = json.loads(out.stdout)
    for key in ("scalar_steps_per_s", "first_call_s", "parallel_runs_per_s",
                "graph_steps_per_s_single", "graph_steps_per_s_events",
                "mcap_write_msgs_per_s", "mcap_read_msgs_per_s"):
        assert figures[key] > 0, key
    assert figures["scalar_steps"] == 19_000
    assert "study_wall_s" not in figures and "peak_rss_mb_1h" not in figures
