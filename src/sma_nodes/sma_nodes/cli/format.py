# Copyright 2026 sma_nodes developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""What the commands print: one JSON object (``--json``) or lines a person reads."""

from __future__ import annotations

import json
import math


def _json_default(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    raise TypeError(f"not JSON serialisable: {value!r}")


def print_json(data: dict) -> None:
    print(json.dumps(data, default=_json_default, sort_keys=False))


def format_costs(summary: dict) -> str:
    lines = [f"{summary['steps']} steps, {summary['sim_time_s']:.3f} s simulated in "
             f"{summary['wall_time_s'] * 1e3:.2f} ms"]
    for name in ("j1", "j2", "j3"):
        value = summary.get(name)
        if value is None:
            lines.append(f"  {name.upper()}: undefined for a step reference")
        else:
            normalized = summary[name + "_normalized"]
            lines.append(f"  {name.upper()} = {value:.6g}   e_n = {normalized:.6g}")
    if summary.get("response"):
        lines.append(format_response(summary["response"]))
    return "\n".join(lines)


def format_response(response: dict) -> str:
    """The step-response metrics as two lines: mean and worst over the responses."""
    def figures(values: dict) -> str:
        def show(name: str, spec: str, unit: str) -> str:
            value = values[name]
            return "never" if value is None else f"{value:{spec}}{unit}"

        return (f"rise {show('rise_s', '.3f', ' s')}, settling {show('settling_s', '.3f', ' s')}"
                f", overshoot {show('overshoot_pct', '.1f', ' %')}, steady-state error "
                f"{show('steady_state_error', '.4f', ' mm')}, IAE {show('iae', '.4g', '')}, "
                f"ITAE {show('itae', '.4g', '')}")

    count = response["responses"]
    if not count:
        return "  step response: none (the reference never steps to a target)"
    unsettled = f", {response['unsettled']} unsettled" if response["unsettled"] else ""
    return (f"  step response, mean of {count}{unsettled}: {figures(response['mean'])}\n"
            f"  step response, worst: {figures(response['worst'])}")


def format_realtime(summary: dict) -> str:
    stats = summary["realtime"]

    def line(name: str, figures: dict) -> str:
        if figures["p50_ms"] is None:
            return f"{name:22s} -"
        return (f"{name:22s} p50 {figures['p50_ms']:.3f} ms, p99 {figures['p99_ms']:.3f} ms, "
                f"max {figures['max_ms']:.3f} ms")

    answered = stats["answered_fraction"]
    return "\n".join([
        f"realtime run at {stats['period_nominal_ms']:g} ms ({summary['timing']}), "
        f"{stats['steps']} steps in {stats['wall_s']:.3f} s wall, {stats['sim_s']:.3f} s sim "
        f"(drift {stats['drift'] or 0:.2e})",
        line("step period", stats["period"]), line("period error", stats["period_error"]),
        line("answer latency", stats["answer_latency"]),
        f"{'answered in time':22s} {stats['answered']} of {stats['steps']} "
        f"({(answered or 0) * 100:.2f} %)",
        f"{'missed deadlines':22s} {stats['missed']}; late steps {stats['late']} "
        f"(> 10 % of a period)",
        f"bag: {summary['bag']}"])


def format_evaluation(summary: dict) -> str:
    inferred = summary["inferred"]
    lines = [format_costs(summary),
             f"  {inferred['samples']} samples of {inferred['topics']['reference']} and "
             f"{inferred['topics']['contraction']}, stamped {inferred['stamping']}; "
             f"reference: {inferred['reference_source']}"]
    if "partial" in inferred:
        lines.append(f"  scored: {inferred['partial']}")
    return "\n".join(lines)


def format_recovered(result: dict) -> str:
    return (f"recovered {result['messages']} messages from {result['chunks']} complete "
            f"chunk(s) into {result['bag']} ({result['lost_bytes']} byte(s) of the torn "
            f"end dropped); {result['source']} is unchanged")


def format_optimum(summary: dict, best) -> str:
    values = " ".join(f"{n}={v:.6g}" for n, v in best.controller.as_dict().items())
    return (f"best {summary['controller']} ({summary['method']}): {values}; "
            f"{summary['cost_function'].upper()} = {summary['cost']:.6g}, "
            f"e_n = {summary['normalized']:.6g} "
            f"({summary['evaluations']} runs, {summary['wall_time_s']:.1f} s, agreement "
            f"{summary['agreement']})" + "".join(
                "\n  require " + format_requirement(r) for r in summary.get("requirements", ())))


def format_requirement(report: dict) -> str:
    """One requirement as the optimum meets it: ``overshoot<=5: 4.97 (met, active)``."""
    value = "never" if report["value"] is None else f"{report['value']:.6g}"
    state = ("met, active" if report["active"] else "met") if report["met"] else "NOT met"
    return f"{report['require']}: {value} ({state})"


def format_tuned(summary: dict) -> str:
    values = " ".join(f"{n}={v:.6g}" for n, v in summary["parameters"].items())
    return (f"best parameters of {summary['controller']['node']}: {values}; "
            f"{summary['cost_function'].upper()} = {summary['cost']:.6g}, "
            f"e_n = {summary['normalized']:.6g} "
            f"({summary['evaluations']} runs, {summary['wall_time_s']:.1f} s)")


def format_runs(summary: dict) -> str:
    return (f"{summary['runs']:,} runs in {summary['wall_time_s']:.1f} s"
            + (f"; plot: {summary['plot']}" if summary.get("plot") else ""))


def format_comparison(summary: dict) -> str:
    seeds = len(summary["seeds"])
    lines = [f"best known e_n {summary['best_known']:.6g}; runs to within "
             f"{100 * summary['tolerance']:g} % of it, median over {seeds} seeds "
             f"(budget {summary['budget']} runs)",
             f"{'method':24s}{'runs to 1 %':>12s}{'reached':>9s}{'final e_n median':>18s}"
             f"{'[min, max]':>22s}{'runs':>7s}{'wall s':>8s}"]
    for method, m in summary["methods"].items():
        runs = "-" if m["runs_to_within_median"] is None else f"{m['runs_to_within_median']:.0f}"
        spread = f"[{m['final_min']:.5g}, {m['final_max']:.5g}]"
        lines.append(f"{method:24s}{runs:>12s}{m['reached']:>9s}{m['final_median']:18.6g}"
                     f"{spread:>22s}{m['runs_median']:7.0f}{m['wall_time_median_s']:8.1f}")
    lines.append(f"plot: {summary['plot']}")
    return "\n".join(lines)


def format_study(summary: dict) -> str:
    text = (f"report: {summary['report']} ({summary['method']}, {summary['runs']} runs in "
            f"{summary['wall_time_s']:.1f} s")
    if summary["pid_rows"]:
        text += (f"; every PID row {'meets' if summary['meets_bar'] else 'does NOT meet'} "
                 f"the bar; {summary['beats_printed']}/{summary['pid_rows']} rows beat the "
                 "printed e_n")
    lines = [text + ")"]
    if len(summary["controllers"]) > 1:
        for cost, widths in summary["bandwidth"].items():
            lines.append(f"  {cost.upper()} bandwidth: " + ", ".join(
                f"{n} {w if w is not None else 'none'} Hz" for n, w in widths.items()))
    return "\n".join(lines)


def format_controllers(described: list[dict]) -> str:
    lines = []
    for spec in described:
        lines.append(f"{spec['name']}: {spec['description']} ({spec['module']})")
        for p in spec["parameters"]:
            unit = f" {p['unit']}" if p["unit"] else ""
            lines.append(f"  {p['name']:8s} default {p['default']:<8g} range [{p['low']:g}, "
                         f"{p['high']:g}]{unit}, search {p['scale']} (starts up to "
                         f"{p['start_high']:g}): {p['description']}")
    return "\n".join(lines)


def format_figures(figures: dict) -> str:
    return "\n".join(f"{key:28s} {value:.6g}" if isinstance(value, float)
                     else f"{key:28s} {value}" for key, value in figures.items())


def format_identification(result, wire_path) -> str:
    lines = [f"{'parameter':14s}{'start':>12s}{'fitted':>14s}{'std. error':>12s}"]
    for name in result.names:
        lines.append(f"{name:14s}{result.start[name]:12.6g}{result.values[name]:14.7g}"
                     f"{result.standard_errors[name]:12.3g}")
    rms = result.residual_rms
    lines.append(f"residual RMS {rms['contraction']:.4g} mm"
                 + (f", {rms['temperature']:.4g} °C" if "temperature" in rms else "")
                 + f" (reduced chi-square {result.reduced_chi_square:.3g}); "
                 f"{result.evaluations} model runs in {result.wall_time_s:.1f} s"
                 + (f"; wrote {wire_path}" if wire_path else ""))
    if result.at_bounds:
        lines.append(f"note: {result.message}")
    return "\n".join(lines)


def format_excitation(summary: dict) -> str:
    return (f"{summary['steps']} steps ({summary['sim_time_s']:.1f} s) through the graph in "
            f"{summary['wall_time_s']:.1f} s, recorded to {summary['bag']}; the run "
            f"{'equals' if summary['equals_in_process'] else 'DIFFERS FROM'} the in-process "
            f"open loop (max difference {summary['max_difference_mm']:.3g} mm)")
