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

"""``sma-rig identify``: read the bags, fit the wire (``core.identify``), write the wire file and
the report (``reports.write_identify_report``: per recorded bag, the measured against the
fitted model's contraction and temperature over time, and the temperature-contraction loops,
the input-output map the thesis fits its surface to, §5.1)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sma_nodes.app.reports import check_report_folder, write_identify_report
from sma_nodes.bags.signals import read_record
from sma_nodes.core.identify import Identification, Noise, Record, check_fit_options, identify
from sma_nodes.core.wirefile import WireFile, save_wire
from sma_nodes.errors import SmaError, UsageError
from sma_nodes.files import check_new_folder


def check_distinct_bags(bags: Sequence[str | Path]) -> None:
    """Each bag once: the same folder given twice (by another spelling, or a file of it) would
    count its samples twice and halve the standard errors."""
    seen: dict[Path, str | Path] = {}
    for bag in bags:
        folder = (Path(bag).parent if Path(bag).is_file() else Path(bag)).resolve()
        if folder in seen:
            raise UsageError(f"BAG {bag}: the bag {seen[folder]} again (each bag counts once)")
        seen[folder] = bag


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
    check_fit_options(starts, seed, max_evaluations, max_step)
    out = Path(out) if out is not None else None
    if out is not None and out.exists():
        raise SmaError(f"{out} exists: not overwritten (choose another --out)")
    if out is not None and not out.parent.is_dir():
        raise SmaError(f"--out {out}: the folder {out.parent} does not exist")
    if report is not None:
        if not Path(report).is_dir():
            check_new_folder(report, "--report")  # a file there is refused before any work
        check_report_folder(Path(report), bags)
    check_distinct_bags(bags)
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
