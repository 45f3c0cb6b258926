"""Repeat bench's 1 kHz realtime runs (timing thread, rclpy timer, composed) and print every
result, the best and the spread as JSON: on a shared machine one run says little.

    python benchmarks/realtime_repeats.py --repeats 3 --seconds 10 > realtime.json
"""

import argparse
import json
import os
import platform

from sma_nodes.app.bench import _realtime_figures

parser = argparse.ArgumentParser()
parser.add_argument("--repeats", type=int, default=3)
parser.add_argument("--seconds", type=float, default=10.0)
args = parser.parse_args()
runs = []
for _ in range(args.repeats):
    load = os.getloadavg()[0]
    figures = _realtime_figures(lambda _text: None, args.seconds)
    runs.append({"load_average_1min": load, **figures})
summary = {}
for key in ("realtime_1khz", "realtime_1khz_timer", "realtime_1khz_fifo",
            "realtime_1khz_composed"):
    answered = [run[key]["answered_fraction"] or 0.0 for run in runs]
    error = [run[key]["p99_period_error_ms"] for run in runs]
    summary[key] = {"answered_fraction_best": max(answered), "answered_fraction_worst":
                    min(answered), "p99_period_error_ms_best": min(error),
                    "p99_period_error_ms_worst": max(error)}
print(json.dumps({"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
                  f"{platform.python_version()}", "seconds": args.seconds,
                  "summary": summary, "runs": runs}, indent=1))
