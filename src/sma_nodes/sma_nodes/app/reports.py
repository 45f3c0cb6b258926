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

"""The study's report: tables side by side with the thesis, and PNG plots in the thesis's style
(Fig. 6.5 run, Fig. 6.14 input-output map, Fig. 6.1/6.15/6.22 cross-evaluation, Fig. 6.3 cost
landscape), written to a folder with the numbers as JSON."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sma_nodes.app.robust import RobustOptimum, RobustResult
from sma_nodes.app.study import StudyResult
from sma_nodes.core import FodSurface, RunConfig, SquareWave, Wire, simulate
from sma_nodes.core.identify import Identification, Record
from sma_nodes.errors import SmaError


def pyplot():
    """matplotlib's pyplot on the Agg backend, imported when a plot is drawn: it costs about
    0.5 s at start-up, which the commands that draw nothing do not pay."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    return plt


TITLES = {"j1": "J1 (output tracking, Fig. 6.1)", "j2": "J2 (point tracking, Fig. 6.15)",
          "j3": "J3 (spread tracking, Fig. 6.22)"}
FIGURES = {"j1": "fig_6_1_j1_cross_evaluation.png", "j2": "fig_6_15_j2_cross_evaluation.png",
           "j3": "fig_6_22_j3_cross_evaluation.png"}


COMPARISON_FIGURE = "fig_controllers_comparison.png"


def _label(frequency) -> str:
    return "step" if frequency == "step" else f"{frequency:g} Hz"


def _params(params, digits: int = 4) -> str:
    return ", ".join(f"{name}={value:.{digits}g}" for name, value in params.as_dict().items())


def method_sentence(study: StudyResult) -> str:
    """How each row was searched, as the report states it."""
    if study.method == "nelder-mead":
        starts = len(study.rows[0].starts) if study.rows else 0
        return (f"Each row: {starts} Nelder-Mead starts (fminsearch's coefficients; the "
                "thesis's gains, or another controller's defaults, plus seeded random ones).")
    return (f"Each row: one {study.method} search over the controller's search space (log-scaled "
            "gains with an exact zero; the thesis's gains, or another controller's defaults, "
            "evaluated first), polished by Nelder-Mead from its best point.")


def write_report(study: StudyResult, out: Path, cycles: int = 5) -> Path:
    plt = pyplot()

    out.mkdir(parents=True, exist_ok=True)
    lines = ["# Study: the thesis's Tables 6.1-6.3 re-optimised on this model", "",
             f"{study.runs} runs in {study.wall_time_s:.1f} s. Method: {study.method}. "
             + method_sentence(study) + " e_n of the thesis's gains is evaluated on this model "
             "too. The bar: study e_n <= thesis gains on this model.",
             ""]
    for name in study.controllers:
        for cost in study.cross[name]:
            lines += _cost_section(plt, study, name, cost, out)
    if len(study.controllers) > 1:
        lines += _comparison_section(plt, study, out)
    not_printed = [r for r in study.rows_of("pid") if not r.beats_printed]
    if not_printed:
        lines += ["## Rows where the model cannot reach the printed value", "",
                  "The optimum on this model stays above the thesis's printed e_n for: "
                  + ", ".join(f"{r.row.cost.upper()} {_label(r.row.frequency)} "
                              f"({r.normalized:.4g} vs {r.row.thesis_printed_text})"
                              for r in not_printed)
                  + ". Those rows' printed gains give a higher e_n here too (column 'thesis "
                  "gains, this model'): the difference is in the model details the thesis "
                  "leaves open (sampling of the reference, r(0), number of cycles), not in "
                  "the search.", ""]
    # Fig. 6.5: the lowest-frequency optimum of the first cost (J1 at 0.02 Hz in the full study)
    first = study.controllers[0]
    low = min((r for r in study.rows_of(first) if r.row.frequency != "step"),
              key=lambda r: (list(study.cross[first]).index(r.row.cost), r.row.frequency))
    config = RunConfig(SquareWave(float(low.row.frequency), cycles), low.params)
    run = simulate(config, keep_trajectory=True).trajectory
    _plot_run(plt, run, out / "fig_6_5_run.png", low)
    _plot_io_map(plt, run, out / "fig_6_14_input_output_map.png")
    _plot_landscape(plt, study.landscape, out / "fig_6_3_cost_landscape.png")
    lines += ["## Plots", "", "![run](fig_6_5_run.png)", "",
              "![input-output map](fig_6_14_input_output_map.png)", "",
              "![landscape](fig_6_3_cost_landscape.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    (out / "study.json").write_text(json.dumps(study_json(study), indent=1))
    return out / "report.md"


def _response_cell(response: dict | None) -> str:
    """The worst response's overshoot and settling time, as a table cell."""
    if not response or not response["responses"]:
        return "-"
    worst = response["worst"]
    settling = worst["settling_s"]
    return (f"{worst['overshoot_pct']:.1f} %, "
            + ("not settled" if settling is None else f"{settling:.2f} s"))


def _cost_section(plt, study: StudyResult, name: str, cost: str, out: Path) -> list[str]:
    pid = name == "pid"
    lines = [f"## {name}: {TITLES[cost]}", ""]
    steps = " overshoot, settling (worst response) |"
    if pid:
        lines += ["| frequency | thesis Kp, Ki, Kd | thesis e_n (printed) | thesis gains, this "
                  "model | study Kp, Ki, Kd | study e_n | bar | beats printed (at its precision) | "
                  "agreement |" + steps,
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    else:
        lines += ["| frequency | thesis PID gains, this model | study parameters | study e_n | "
                  "agreement |" + steps,
                  "| --- | --- | --- | --- | --- | --- |"]
    for r in study.rows_of(name, cost):
        if pid:
            t, g = r.row.thesis_gains, r.params
            lines.append(
                f"| {_label(r.row.frequency)} | {t.kp:g}, {t.ki:g}, {t.kd:g} | "
                f"{r.row.thesis_printed_text} | {r.thesis_on_model:.6g} | {g.kp:.4f}, "
                f"{g.ki:.4f}, {g.kd:.4f} | {r.normalized:.6g} | "
                f"{'yes' if r.meets_bar else 'NO'} | {'yes' if r.beats_printed else 'no'} | "
                f"{r.agreement} | {_response_cell(r.response)} |")
        else:
            lines.append(f"| {_label(r.row.frequency)} | {r.thesis_on_model:.6g} | "
                         f"{_params(r.params)} | {r.normalized:.6g} | {r.agreement} | "
                         f"{_response_cell(r.response)} |")
    frequencies = study.frequencies[cost]
    lines += ["", f"Cross-evaluation (e_n of each optimal controller at each frequency) "
              f"and bandwidth at e* = {study.e_star[cost]:g}:", "",
              "| controller | " + " | ".join(_label(f) for f in frequencies) + " | bandwidth |",
              "| --- |" + " --- |" * (len(frequencies) + 1)]
    for r, values, width in zip(study.rows_of(name, cost), study.cross[name][cost],
                                study.bandwidth[name][cost]):
        lines.append(f"| {_label(r.row.frequency)}-optimised | "
                     + " | ".join(f"{v:.4f}" for v in values)
                     + f" | {_label(width) if width is not None else 'none'} |")
    figure = FIGURES[cost] if pid else FIGURES[cost].replace(".png", f"_{name}.png")
    lines += ["", f"![{name} {cost}]({figure})", ""]
    _plot_cross(plt, study, name, cost, out / figure)
    return lines


def _comparison_section(plt, study: StudyResult, out: Path) -> list[str]:
    lines = ["## Controllers compared (thesis section 7.2)", "",
             "Each controller optimised at every frequency of the thesis's tables (same "
             "starts, seed and budget per row). e_n of each frequency's optimum; bandwidth "
             "(Definition 4.1.1) through optimisation: the highest frequency whose optimum has "
             "e_n < e*; 'one controller': the widest bandwidth of a single optimum over all "
             "frequencies (cross-evaluation).", ""]
    for cost in study.frequencies:
        frequencies = study.frequencies[cost]
        comparison = study.comparison(cost)
        lines += [f"### {TITLES[cost]}, e* = {study.e_star[cost]:g}", "",
                  "| controller | " + " | ".join(_label(f) for f in frequencies)
                  + " | bandwidth | one controller |",
                  "| --- |" + " --- |" * (len(frequencies) + 2)]
        for name, data in comparison.items():
            width, fixed = data["bandwidth"], data["fixed_bandwidth"]
            lines.append(f"| {name} | " + " | ".join(f"{v:.4f}" for v in data["e_n"])
                         + f" | {_label(width) if width is not None else 'none'} | "
                         f"{_label(fixed) if fixed is not None else 'none'} |")
        lines.append("")
    lines += [f"![controllers]({COMPARISON_FIGURE})", ""]
    _plot_comparison(plt, study, out / COMPARISON_FIGURE)
    return lines


def study_json(study: StudyResult) -> dict:
    return {
        "wall_time_s": study.wall_time_s, "runs": study.runs, "e_star": study.e_star,
        "controllers": list(study.controllers), "method": study.method,
        "rows": [{"controller": r.controller, "cost": r.row.cost, "frequency": r.row.frequency,
                  "thesis": {"kp": r.row.thesis_gains.kp, "ki": r.row.thesis_gains.ki,
                             "kd": r.row.thesis_gains.kd, "printed": r.row.thesis_printed_text,
                             "on_model": r.thesis_on_model},
                  "parameters": r.params.as_dict(),
                  "normalized": r.normalized, "evaluations": r.evaluations,
                  "meets_bar": r.meets_bar, "beats_printed": r.beats_printed,
                  "agreement": r.agreement,
                  "response": {k: v for k, v in (r.response or {}).items() if k != "by_step"}}
                 for r in study.rows],
        "cross": {name: {cost: {"frequencies": study.frequencies[cost], "e_n": m.tolist(),
                                "bandwidth": study.bandwidth[name][cost]}
                         for cost, m in by_cost.items()}
                  for name, by_cost in study.cross.items()},
        "comparison": {cost: study.comparison(cost) for cost in study.frequencies},
    }


def _plot_comparison(plt, study: StudyResult, path: Path) -> None:
    costs = list(study.frequencies)
    figure, axes = plt.subplots(1, len(costs), figsize=(5 * len(costs), 4.2), squeeze=False)
    for axis, cost in zip(axes[0], costs):
        frequencies = study.frequencies[cost]
        for name, data in study.comparison(cost).items():
            width = data["bandwidth"]
            axis.plot(frequencies, data["e_n"], marker="o",
                      label=f"{name} (bandwidth {_label(width) if width else 'none'})")
        axis.axhline(study.e_star[cost], color="grey", linestyle=":", label="e*")
        axis.set_xscale("log")
        axis.set_xticks(frequencies, [f"{f:g}" for f in frequencies])
        axis.minorticks_off()
        axis.set_xlabel("reference frequency (Hz)")
        axis.set_ylabel("normalized error e_n of the optimum")
        axis.set_title(TITLES[cost])
        axis.legend(fontsize=7)
        axis.grid(True, which="both", alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _plot_cross(plt, study: StudyResult, name: str, cost: str, path: Path) -> None:
    figure, axes = plt.subplots(figsize=(7, 4.5))
    for r, values in zip(study.rows_of(name, cost), study.cross[name][cost]):
        axes.plot(study.frequencies[cost], values, marker="o",
                  label=f"{_label(r.row.frequency)}-optimised")
    axes.axhline(study.e_star[cost], color="grey", linestyle=":", label="e*")
    axes.set_xscale("log")
    axes.set_xticks(study.frequencies[cost], [f"{f:g}" for f in study.frequencies[cost]])
    axes.minorticks_off()
    axes.set_xlabel("reference frequency (Hz)")
    axes.set_ylabel("normalized error e_n")
    axes.set_title(f"Normalized error of every optimal {name} controller, {cost.upper()}")
    axes.legend(fontsize=7)
    axes.grid(True, which="both", alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _plot_run(plt, run, path: Path, result) -> None:
    figure, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axes[0].plot(run.t, run.contraction, ".", markersize=1.5, label="contraction")
    axes[0].plot(run.t, run.reference, "-r", linewidth=0.8, label="reference")
    axes[0].set_ylabel("Wire Contraction (mm)")
    axes[0].legend(fontsize=7)
    axes[1].plot(run.t, run.temperature, ".", markersize=1.5)
    axes[1].set_ylabel("Temperature (°C)")
    axes[2].plot(run.t, run.current, ".", markersize=1.5)
    axes[2].set_ylabel("Current (A)")
    axes[2].set_xlabel("Time (s)")
    axes[0].set_title(f"{_label(result.row.frequency)} reference, "
                      f"{result.row.cost.upper()}-optimised {result.controller} "
                      f"({_params(result.params, 3)})", fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _plot_io_map(plt, run, path: Path) -> None:
    surface, wire = FodSurface(), Wire()
    u = np.linspace(surface.u_min, surface.u_max, 400)
    figure, axes = plt.subplots(figsize=(6, 4.5))
    axes.plot(u + wire.t_ambient, surface.surface(u, u), "k--", linewidth=1,
              label="major loop, heating")
    axes.plot(u + wire.t_ambient, surface.surface(surface.u_max, u), "k:", linewidth=1,
              label="major loop, cooling")
    axes.plot(run.temperature, run.contraction, "b-", linewidth=0.6, label="the run of Fig. 6.5")
    axes.set_xlabel("Temperature (°C)")
    axes.set_ylabel("Wire Contraction (mm)")
    axes.set_title("Input-output map (Fig. 6.14)")
    axes.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _plot_landscape(plt, landscape: dict, path: Path) -> None:
    figure, axes = plt.subplots(figsize=(6, 4.5))
    x, y, values = landscape["x"], landscape["y"], landscape["values"]
    contour = axes.contourf(x, y, values, levels=20, cmap="viridis")
    figure.colorbar(contour, label="normalized error e_n")
    optimum = landscape["optimum"].vector()
    axes.plot([optimum[0]], [optimum[1]], "r*", markersize=12, label="optimum")
    row = landscape["row"]
    names = landscape["names"]
    axes.set_xlabel(names[0])
    axes.set_ylabel(names[1])
    fixed = ", ".join(f"{n} = {v:.3g}" for n, v in landscape["fixed"].items())
    axes.set_title(f"{row.cost.upper()} at {_label(row.frequency)}, {fixed} (Fig. 6.3)")
    axes.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_comparison(comparison, path: Path, title: str = "") -> Path:
    """Best e_n so far against runs spent, per method: the median over seeds as a line, the
    spread (min to max over seeds) shaded, the best known optimum and its tolerance dotted."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    runs = np.arange(1, comparison.budget + 1)
    for method in comparison.methods:
        curves = comparison.curves(method)
        line, = ax.plot(runs, np.median(curves, axis=0), label=f"{method} (median)")
        ax.fill_between(runs, curves.min(axis=0), curves.max(axis=0), alpha=0.2,
                        color=line.get_color(), linewidth=0)
    best = comparison.best_known * comparison.scale
    ax.axhline(best, color="k", linestyle=":", linewidth=1, label=f"best known {best:.4g}")
    ax.axhline(best * (1 + comparison.tolerance), color="grey", linestyle=":", linewidth=1,
               label=f"+{100 * comparison.tolerance:g} %")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("runs spent")
    ax.set_ylabel("best e_n so far")
    ax.set_title(f"{title}: {len(comparison.seeds)} seeds per method (shaded: min-max)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ---------------------------------------------------------------- robust tuning

def _gains(controller: RobustOptimum) -> str:
    return ", ".join(f"{v:.5g}" for v in controller.x)


def format_table(result: RobustResult) -> str:
    """Every optimum's worst e_n over the population at each frequency of the band."""
    objective = result.objective
    band = objective.frequencies
    head = f"{'controller':16s}{'x':>32s}" + "".join(f"{f'{f:g} Hz':>10s}" for f in band)
    lines = [f"e_n on {len(objective.members)} wires ({result.population}); "
             f"worst over the wires (median)", head + f"{'worst':>10s}{'robust cost':>13s}"]
    for c in [result.robust, result.nominal, *result.per_frequency]:
        if c is None or c.errors is None:
            continue
        cells = "".join(f"{column.max():10.4f}" for column in c.errors.T)
        medians = "".join(f"{np.median(column):10.4f}" for column in c.errors.T)
        lines.append(f"{c.name:16s}{_gains(c):>32s}{cells}{c.errors.max():10.4f}"
                     f"{objective.score(c.errors):13.5f}")
        lines.append(f"{'':48s}{medians}")
    own = [(f, c) for f, c in zip(band, result.per_frequency) if c.errors is not None]
    if own:
        lines.append("at its own frequency, worst over the wires: per-frequency optimum vs "
                     "robust: " + ", ".join(
                         f"{f:g} Hz {c.errors[:, i].max():.4f} vs "
                         f"{result.robust.errors[:, i].max():.4f}"
                         for i, (f, c) in enumerate(own)))
    return "\n".join(lines)


def plot_robust(result: RobustResult, path: str | Path) -> Path:
    """PNG: e_n against frequency (log axis), median line and min..max band over the wires."""
    plt = pyplot()

    path = Path(path)
    band = np.asarray(result.objective.frequencies)
    figure, axes = plt.subplots(figsize=(7, 4.5))
    for controller, colour in ((result.robust, "C0"), (result.nominal, "C1")):
        if controller is None or controller.errors is None:
            continue
        errors = controller.errors
        axes.fill_between(band, errors.min(axis=0), errors.max(axis=0), color=colour,
                          alpha=0.2, linewidth=0)
        axes.plot(band, np.median(errors, axis=0), "o-", color=colour,
                  label=f"{controller.name} ({_gains(controller)}): median, min..max")
    for i, controller in enumerate(result.per_frequency):
        if controller.errors is None:
            continue
        column = controller.errors[:, i]
        axes.errorbar([band[i]], [np.median(column)],
                      yerr=[[np.median(column) - column.min()], [column.max() - np.median(column)]],
                      fmt="s", color="C2", capsize=3,
                      label="per-frequency optima, at their frequency" if i == 0 else None)
    axes.set_xscale("log")
    axes.set_xticks(band, [f"{f:g}" for f in band])
    axes.xaxis.set_minor_formatter(plt.matplotlib.ticker.NullFormatter())
    axes.set_xlabel("frequency (Hz)")
    axes.set_ylabel(f"e_n ({result.settings.cost.upper()})")
    axes.set_title(f"{len(result.objective.members)} wires: {result.population}", fontsize=8)
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=7)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


# ---------------------------------------------------------------- identification

def _stem(index: int, bag: str) -> str:
    name = Path(str(bag).rstrip("/")).name or "bag"
    return f"{index + 1:02d}_{re.sub(r'[^A-Za-z0-9_.-]', '_', name)}"


def report_files(bags: Sequence[str | Path]) -> list[Path]:
    """The file names the report writes (relative to its folder)."""
    return [Path(f"{_stem(k, b)}_{kind}.png") for k, b in enumerate(bags)
            for kind in ("time", "loops")]


def check_report_folder(out: Path, bags: Sequence[str | Path]) -> None:
    """Refuse a folder that already holds a file the report would write."""
    taken = [str(out / f) for f in report_files(bags) if (out / f).exists()]
    if taken:
        raise SmaError(f"{taken[0]} exists: not overwritten (choose another --report folder)")


def write_identify_report(result: Identification, records: list[Record], out: Path) -> list[Path]:
    plt = pyplot()

    check_report_folder(out, [r.name for r in records])
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for k, (record, (y, temperature)) in enumerate(zip(records, result.predictions)):
        stem = _stem(k, record.name)
        t = record.t_ns * 1e-9
        rows = 3 if record.temperature is not None else 2
        figure, axes = plt.subplots(rows, 1, figsize=(10, 2.6 * rows), sharex=True)
        axes[0].plot(t, record.contraction, lw=0.6, color="0.55", label="measured")
        axes[0].plot(t, y, lw=0.9, color="C0", label="fitted model")
        axes[0].set_ylabel("contraction (mm)")
        axes[0].legend(loc="upper right", fontsize=8)
        rms = result.residual_rms
        axes[0].set_title(f"{record.name}: residual RMS {rms['contraction']:.4g} mm"
                          + (f", {rms['temperature']:.4g} °C" if "temperature" in rms else ""))
        if record.temperature is not None:
            axes[1].plot(t, record.temperature, lw=0.6, color="0.55", label="measured")
        axes[1].plot(t, temperature, lw=0.9, color="C3", label="fitted model")
        axes[1].set_ylabel("temperature (°C)")
        axes[1].legend(loc="upper right", fontsize=8)
        axes[-1].step(t, record.current, where="post", lw=0.8, color="C2")
        axes[-1].set_ylabel("current (A)")
        axes[-1].set_xlabel("time (s)")
        figure.tight_layout()
        written.append(out / f"{stem}_time.png")
        figure.savefig(written[-1], dpi=110)
        plt.close(figure)

        figure, axis = plt.subplots(figsize=(6, 5))
        measured_t = record.temperature if record.temperature is not None else temperature
        axis.plot(measured_t, record.contraction, lw=0.5, color="0.55",
                  label="measured" if record.temperature is not None
                  else "measured contraction (model temperature)")
        axis.plot(temperature, y, lw=0.9, color="C0", label="fitted model")
        axis.set_xlabel("temperature (°C)")
        axis.set_ylabel("contraction (mm)")
        axis.set_title("temperature-contraction loops")
        axis.legend(loc="upper left", fontsize=8)
        axis.grid(alpha=0.3)
        figure.tight_layout()
        written.append(out / f"{stem}_loops.png")
        figure.savefig(written[-1], dpi=110)
        plt.close(figure)
    return written
