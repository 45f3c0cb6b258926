"""The robust optimisation's report: a text table of every optimum's e_n over the population
(median and worst per frequency) and the plot of e_n against frequency for the robust and the
nominal controller with the population's band (min..max over the wires), the per-frequency
optima marked at their own frequency."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sma_nodes.core.robust import Controller, RobustResult


def _gains(controller: Controller) -> str:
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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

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
    axes.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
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
