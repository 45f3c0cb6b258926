"""``sma-rig identify``: read the bags, fit the wire (``core.identify``), write the wire file and
the report - per recorded bag, PNG plots of the measured against the fitted model's contraction
and temperature over time, and the measured and fitted temperature-contraction loops (the
input-output map the thesis fits its surface to, §5.1)."""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sma_nodes.bags.signals import read_record
from sma_nodes.core.identify import Identification, Noise, Record, identify
from sma_nodes.core.wirefile import WireFile, save_wire
from sma_nodes.errors import SmaError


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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



@dataclass
class IdentifyRun:
    """What ``run_identify`` did: the fit, the records it used, the files it wrote."""

    result: Identification
    records: list[Record]
    wire_path: Path | None = None
    report: list[Path] = field(default_factory=list)


def run_identify(bags: Sequence[str | Path], fit: Sequence[str], base: WireFile | None = None,
                 namespace: str | None = None, noise: Noise | None = None,
                 out: str | Path | None = None, report: str | Path | None = None,
                 starts: int = 8, seed: int = 1, max_evaluations: int | None = None,
                 max_step: float | None = 0.01, grid: str = "auto",
                 progress: Callable[[str], None] = lambda _text: None) -> IdentifyRun:
    """Read ``bags``, fit ``fit``, and - only if the fit converged - write the wire file to
    ``out`` and the plots to ``report``. Existing files are refused before any work."""
    out = Path(out) if out is not None else None
    if out is not None and out.exists():
        raise SmaError(f"{out} exists: not overwritten (choose another --out)")
    if report is not None:
        check_report_folder(Path(report), bags)
    records = []
    for bag in bags:
        record = read_record(bag, namespace, grid)
        measured = "temperature recorded" if record.temperature is not None else \
            "no temperature"
        progress(f"read {bag}: {len(record)} samples over {record.duration_s:.1f} s "
                 f"(current paired by {record.pairing}; {measured})")
        records.append(record)
    progress(f"fitting {', '.join(fit)} ({sum(len(r) for r in records)} samples, "
             f"up to {starts} start(s))")
    result = identify(records, fit, base=base, noise=noise, starts=starts, seed=seed,
                      max_evaluations=max_evaluations, max_step=max_step, progress=progress)
    done = IdentifyRun(result, records)
    if not result.converged:
        return done
    if out is not None:
        done.wire_path = save_wire(out, result.wire_file)
        progress(f"wrote {out}")
    if report is not None:
        done.report = write_identify_report(result, records, Path(report))
        progress(f"wrote {len(done.report)} plot(s) to {report}")
    return done
