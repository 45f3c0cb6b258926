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

"""Identification: fit the wire's FOD surface and heat parameters to recorded current,
contraction and (when recorded) temperature, by simulating the project's one kernel.

What is fitted (SPEC.md, "Identification data"): by default the FOD surface of eq. 5.4
(``x2``, ``x3``, ``x4``, ``x5``, ``y_sat``) and the convection coefficient ``convection`` (h,
W/m^2 °C); the wire's geometry and everything else are held at the given values (Table 5.2 and
5.3 unless a wire file says otherwise). ``y_max`` (the phase fraction's denominator, eq. 5.5)
follows a fitted ``y_sat``: both are the wire's maximum contraction.

How: the recorded current drives the model open loop on the recorded time grid (sample k's
current held until sample k+1, as the rig's plant holds it; intervals longer than ``max_step``
are split into equal sub-steps) from ambient temperature and full martensite. The residuals are
the differences to the recorded contraction and temperature, each divided by its sensor noise,
so that both signals weigh by their information. ``scipy.optimize.least_squares`` (trust region
reflective, bounded, parameters scaled by their start) minimises them from the given values
(Table 5.1 by default); when that fit is poor - a reduced chi-square above ``POOR_CHI2``, i.e.
residuals more than twice the stated noise - seeded random starts around it follow, and the best
fit is kept. Standard errors come from the Jacobian at the optimum: the covariance is
``(J^T J)^-1 s^2`` with ``s^2`` the residual variance (sum of squares over samples minus
parameters), so they hold whatever the absolute scale of the stated noise; a Jacobian without
full rank names the parameters the data do not determine.

The open-loop run is compiled like the kernel (``kernel.jit``) and calls the kernel's own
``plant_step``: a fitted wire is exactly the model every other command runs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np

from sma_nodes.core import kernel
from sma_nodes.core.kernel import NS
from sma_nodes.core.model import Plant
from sma_nodes.core.optimise import check_budget, check_seed
from sma_nodes.core.params import FodSurface, Wire
from sma_nodes.core.wirefile import WireFile
from sma_nodes.errors import ParameterError, SmaError

# name -> (group, lower bound, upper bound) of every parameter ``--fit`` may name
FITTABLE: dict[str, tuple[str, float, float]] = {
    "x2": ("surface", 1e-4, 5.0), "x3": ("surface", -500.0, 500.0),
    "x4": ("surface", 1e-4, 5.0), "x5": ("surface", -500.0, 500.0),
    "y_sat": ("surface", 1e-2, 1e3), "y_base": ("surface", -1e2, 1e2),
    "convection": ("wire", 1e-2, 1e4), "heat_capacity": ("wire", 1.0, 1e5),
    "r_austenite": ("wire", 1e-3, 1e3), "r_martensite": ("wire", 1e-3, 1e3),
    "a_s": ("wire", -100.0, 500.0), "a_f": ("wire", -100.0, 500.0),
    "m_s": ("wire", -100.0, 500.0), "m_f": ("wire", -100.0, 500.0),
    "latent_heat": ("wire", 0.0, 1e6), "t_ambient": ("wire", -50.0, 100.0),
}
DEFAULT_FIT = ("x2", "x3", "x4", "x5", "y_sat", "convection")
HELD = {  # fields that --fit refuses, and why
    "length": "geometry is measured (and h A, rho c V confound it with convection, "
              "heat_capacity)",
    "diameter": "geometry is measured (and h A, rho c V confound it with convection, "
                "heat_capacity)",
    "density": "measured (rho c V confounds it with heat_capacity)",
    "y_max": "it follows a fitted y_sat (both are the maximum contraction)",
    "u_max": "the Preisach input range is held", "u_min": "the Preisach input range is held",
}
MIN_SAMPLES = 50
POOR_CHI2 = 4.0  # reduced chi-square above this (residuals > 2x the stated noise): more starts
START_SPREAD = 0.3  # random starts: each parameter times 1 +- this
RANK_TOLERANCE = 1e-9  # singular values of the scaled Jacobian below this x the largest: rank lost
BAD_RESIDUAL = 1e6  # residual for parameters outside the model's domain (e.g. a_f <= a_s)


class DataError(SmaError):
    """Recorded data that cannot be identified from (exit status 2)."""


# ---------------------------------------------------------------- the open-loop run

@kernel.jit(cache=True)
def run_open_loop(t_ns, current, substeps, w, p, plant, stairs, meta, y_out, temp_out):
    """Open loop over samples 0..m-1: ``current[j]`` held from ``t_ns[j]`` to ``t_ns[j+1]`` in
    ``substeps[j]`` equal forward-difference steps of the kernel's ``plant_step``. Writes
    y_out[j+1], temp_out[j+1]; returns the number of samples done (fewer than m only when the
    staircase needs room: the caller grows it and calls again from there)."""
    m = len(t_ns) - 1
    capacity = len(stairs)
    for j in range(m):
        n = substeps[j]
        if meta[0] + 2 * n > capacity:
            return j
        dt = (t_ns[j + 1] - t_ns[j]) * NS
        if n > 1:
            dt = dt / n
        y = plant[1]
        for _ in range(n):
            y = kernel.plant_step(current[j], dt, False, w, p, plant, stairs, meta)
        y_out[j + 1] = y
        temp_out[j + 1] = plant[0]
    return m


def substeps_for(t_ns: np.ndarray, max_step: float | None) -> np.ndarray:
    """Sub-steps per sample interval so that no model step exceeds ``max_step`` seconds."""
    intervals = np.diff(np.asarray(t_ns, dtype=np.int64)) * NS
    if max_step is None:
        return np.ones(len(intervals), dtype=np.int64)
    return np.maximum(1, np.ceil(intervals / max_step - 1e-9)).astype(np.int64)


def simulate_open_loop(wire: Wire, surface: FodSurface, t_ns: np.ndarray, current: np.ndarray,
                       max_step: float | None = None,
                       substeps: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Contraction (mm) and temperature (°C) at every sample of ``t_ns`` (ns, increasing) of the
    wire driven open loop by ``current`` (A; ``current[k]`` held until sample k+1), from
    ambient temperature and full martensite."""
    t_ns = np.ascontiguousarray(t_ns, dtype=np.int64)
    current = np.ascontiguousarray(current, dtype=float)
    if substeps is None:
        substeps = substeps_for(t_ns, max_step)
    plant = Plant(wire, surface)
    m = len(t_ns) - 1
    y = np.empty(m + 1)
    temperature = np.empty(m + 1)
    y[0] = plant.contraction
    temperature[0] = plant.temperature
    done = 0
    while done < m:
        pre = plant.preisach
        done += run_open_loop(t_ns[done:], current[done:], substeps[done:], plant.packed,
                              pre.packed, plant.state, pre.stairs, pre.meta, y[done:],
                              temperature[done:])
        if done < m:
            pre.grow()
    return y, temperature


# ---------------------------------------------------------------- recorded data

@dataclass(frozen=True)
class Record:
    """One recorded experiment on the model's grid: ``current[k]`` (A) held from ``t_ns[k]``
    to ``t_ns[k+1]`` (ns from the first sample), contraction (mm) and temperature (°C, NaN
    where not measured; None when not recorded) at ``t_ns[k]``."""

    name: str
    t_ns: np.ndarray
    current: np.ndarray
    contraction: np.ndarray
    temperature: np.ndarray | None = None
    pairing: str = "index"  # how the current was matched to the samples (index or time), and
    # whether the sample times were regularised

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def duration_s(self) -> float:
        return float(self.t_ns[-1]) * NS


Stream = tuple[np.ndarray, np.ndarray]  # (log times in ns, values)


GRIDS = ("auto", "stamps", "uniform")
JITTER = 0.25  # intervals within this fraction of their median: a uniform grid, jittered


def _jittered_uniform(t_ns: np.ndarray) -> bool:
    """Receipt stamps of samples taken on a uniform grid: intervals that scatter (not all
    equal) within ``JITTER`` of their median."""
    intervals = np.diff(t_ns)
    if len(intervals) < 2 or (intervals == intervals[0]).all():
        return False
    median = float(np.median(intervals))
    return bool((np.abs(intervals - median) <= JITTER * median).all())


def pair_streams(name: str, current: Stream, contraction: Stream,
                 temperature: Stream | None = None, grid: str = "auto") -> Record:
    """Put recorded streams on one grid: the contraction's samples.

    The k-th current answers (in lockstep) or follows (receipt-stamped recordings) the k-th
    contraction sample, so when the counts agree (to one: the answer to the last sample may
    be missing) they are paired by index whatever their stamps. Otherwise (signals logged at
    different rates) the current is held in time: each sample takes the last current logged at
    or before it (0 A before the first). A temperature stream with the sample count is paired
    by index too, else interpolated in time (NaN outside its span).

    ``grid``: the model steps between the samples' times. ``stamps`` takes the log times as
    they are (a lockstep bag's sim times are exact, on any grid); ``uniform`` replaces them by
    the straight line fitted through them (receipt stamps scatter by the transport's latency,
    while the samples were taken on a regular grid: stepping the model over the scattered
    intervals would bias the fit); ``auto`` (default) is ``uniform`` when the intervals
    scatter within 25 % of their median, else ``stamps``.
    """
    if grid not in GRIDS:
        raise ParameterError("grid", grid, f"must be one of {list(GRIDS)}")
    t_y, y = (np.asarray(a) for a in contraction)
    t_i, i = (np.asarray(a) for a in current)
    for label, values in (("contraction", y), ("current", i)):
        if len(values) == 0:
            raise DataError(f"{name}: no '{label}' messages")
        if not np.isfinite(values).all():
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise DataError(f"{name}: {label} message {bad} = {values[bad]!r}: not finite")
    t_y = t_y.astype(np.int64)
    if (np.diff(t_y) <= 0).any():
        k = int(np.flatnonzero(np.diff(t_y) <= 0)[0]) + 1
        raise DataError(f"{name}: contraction sample {k} is not later than the one before it "
                        f"({t_y[k]} ns after {t_y[k - 1]} ns)")
    n = len(y)
    pairing = "index"
    if n - 1 <= len(i) <= n + 1:
        if len(i) == n - 1:
            n -= 1  # the last sample has no answer: drop it
        held = i[:n].astype(float)
    else:
        pairing = "time"
        index = np.searchsorted(t_i.astype(np.int64), t_y, side="right") - 1
        held = np.where(index >= 0, i[np.clip(index, 0, len(i) - 1)], 0.0)
    t_y, y = t_y[:n], y[:n].astype(float)
    if grid == "auto":
        grid = "uniform" if _jittered_uniform(t_y) else "stamps"
    stamps = t_y
    if grid == "uniform" and n > 1:
        k = np.arange(n)
        slope, offset = np.polyfit(k, (t_y - t_y[0]).astype(float), 1)
        t_y = t_y[0] + np.rint(offset + slope * k).astype(np.int64)
        pairing += ", times regularised"
    if n < MIN_SAMPLES:
        raise DataError(f"{name}: {n} contraction samples: too few to identify from (at least "
                        f"{MIN_SAMPLES})")
    if np.ptp(held[:-1]) == 0.0:
        raise DataError(f"{name}: the current is constant ({held[0]:g} A): it excites no "
                        "hysteresis to identify (record an excitation: sma-rig excite)")
    measured = None
    if temperature is not None and len(temperature[1]):
        t_t, temp = np.asarray(temperature[0]).astype(np.int64), np.asarray(temperature[1], float)
        if len(temp) >= n and len(temp) <= n + 1:
            measured = temp[:n].copy()
        else:
            order = np.argsort(t_t, kind="stable")
            measured = np.interp(stamps, t_t[order], temp[order], left=np.nan, right=np.nan)
        measured[~np.isfinite(measured)] = np.nan
    return Record(name, t_y - t_y[0], held, y, measured, pairing)


# ---------------------------------------------------------------- what is fitted

def parse_fit(spec: str | Sequence[str] | None) -> tuple[str, ...]:
    """The fitted parameters from ``--fit``: an explicit list (``x2,x3,convection``), or
    changes to the default list (``+heat_capacity,-x5``: every item signed). Names are the
    fields of ``sma-rig params`` with or without their group (``wire.convection``)."""
    if spec is None:
        return DEFAULT_FIT
    items = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec)]
    items = [s for s in items if s]
    if not items:
        raise ParameterError("--fit", spec, "names no parameter")
    signed = [s[0] in "+-" for s in items]
    if any(signed) and not all(signed):
        raise ParameterError("--fit", spec, "either list the parameters (x2,convection) or "
                             "change the default list with signed items (+heat_capacity,-x5), "
                             "not both")
    names = list(DEFAULT_FIT) if all(signed) else []
    bare_items = [item.lstrip("+-").rpartition(".")[2] for item in items]
    for bare in bare_items:
        if bare_items.count(bare) > 1:
            raise ParameterError("--fit", spec, f"names {bare} twice")
    for item in items:
        sign, name = (item[0], item[1:]) if item[0] in "+-" else ("+", item)
        group, _, bare = name.rpartition(".")
        if bare in HELD:
            raise ParameterError("--fit", name, f"cannot be fitted: {HELD[bare]}")
        if bare not in FITTABLE or (group and group != FITTABLE[bare][0]):
            raise ParameterError("--fit", item, "unknown parameter (fittable: "
                                 f"{', '.join(FITTABLE)})")
        if sign == "+" and bare not in names:
            names.append(bare)
        elif sign == "-":
            if bare not in names:
                raise ParameterError("--fit", item, f"{bare} is not in the list "
                                     f"({', '.join(names)})")
            names.remove(bare)
    if not names:
        raise ParameterError("--fit", spec, "leaves no parameter to fit")
    return tuple(names)


def values_of(base: WireFile, names: Sequence[str]) -> np.ndarray:
    return np.array([getattr(getattr(base, FITTABLE[n][0]), n) for n in names], dtype=float)


def build(base: WireFile, names: Sequence[str], x: np.ndarray) -> tuple[Wire, FodSurface]:
    """The wire and surface with the fitted parameters set to ``x`` (ParameterError outside the
    model's domain); a fitted ``y_sat`` sets ``y_max`` too."""
    changes: dict[str, dict[str, float]] = {"wire": {}, "surface": {}}
    for name, value in zip(names, x.tolist()):
        changes[FITTABLE[name][0]][name] = value
    if "y_sat" in names:
        changes["wire"]["y_max"] = changes["surface"]["y_sat"]
    return replace(base.wire, **changes["wire"]), replace(base.surface, **changes["surface"])


@dataclass(frozen=True)
class Noise:
    """Sensor noise (one standard deviation) that weighs each signal's residuals."""

    contraction: float = 0.01  # mm (an LVDT)
    temperature: float = 0.1  # °C (a thermocouple)

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"noise.{item.name}", value, "must be > 0")


class Problem:
    """The weighted residuals of a set of records as a function of the fitted parameters."""

    def __init__(self, records: Sequence[Record], names: Sequence[str], base: WireFile,
                 noise: Noise, max_step: float | None) -> None:
        self.records = list(records)
        self.names = tuple(names)
        self.base = base
        self.noise = noise
        self.substeps = [substeps_for(r.t_ns, max_step) for r in self.records]
        self.masks = [None if r.temperature is None else np.isfinite(r.temperature)
                      for r in self.records]
        self.size = sum(len(r) + (0 if m is None else int(m.sum()))
                        for r, m in zip(self.records, self.masks))
        self.evaluations = 0

    def predict(self, x: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        wire, surface = build(self.base, self.names, x)
        return [simulate_open_loop(wire, surface, r.t_ns, r.current, substeps=s)
                for r, s in zip(self.records, self.substeps)]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        self.evaluations += 1
        try:
            predictions = self.predict(x)
        except ParameterError:
            return np.full(self.size, BAD_RESIDUAL)
        parts = []
        for record, mask, (y, temperature) in zip(self.records, self.masks, predictions):
            parts.append((y - record.contraction) / self.noise.contraction)
            if mask is not None:
                parts.append((temperature[mask] - record.temperature[mask])
                             / self.noise.temperature)
        result = np.concatenate(parts)
        return np.nan_to_num(result, nan=BAD_RESIDUAL, posinf=BAD_RESIDUAL, neginf=-BAD_RESIDUAL)


# ---------------------------------------------------------------- the fit

@dataclass
class Identification:
    """The outcome of a fit (``converged`` False: ``message`` says why; write nothing)."""

    converged: bool
    message: str
    names: tuple[str, ...]
    start: dict[str, float]
    values: dict[str, float]
    standard_errors: dict[str, float]
    residual_rms: dict[str, float]
    reduced_chi_square: float
    samples: int
    evaluations: int
    starts_tried: int
    wall_time_s: float
    wire_file: WireFile
    at_bounds: list[str] = field(default_factory=list)
    predictions: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)

    def summary(self) -> dict:
        return {"converged": self.converged, "message": self.message,
                "fitted": list(self.names), "values": self.values,
                "standard_errors": self.standard_errors, "start": self.start,
                "residual_rms": self.residual_rms,
                "reduced_chi_square": self.reduced_chi_square, "samples": self.samples,
                "evaluations": self.evaluations, "starts": self.starts_tried,
                "at_bounds": self.at_bounds, "wall_time_s": self.wall_time_s}


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else math.nan


def check_fit_options(starts: int, seed: int, max_evaluations: int | None,
                      max_step: float | None) -> None:
    """The fit's options, checked before any bag is read (scipy's own refusals name none)."""
    if isinstance(starts, bool) or int(starts) != starts or starts < 1:
        raise ParameterError("starts", starts, "must be a whole number >= 1")
    check_seed(seed)
    check_budget(max_evaluations)
    if max_step is not None and not (math.isfinite(max_step) and 1e-6 <= max_step <= 10.0):
        raise ParameterError("max_step", max_step, "must be in [1e-06, 10] s")


def identify(records: Sequence[Record], fit: Sequence[str] = DEFAULT_FIT,
             base: WireFile | None = None, noise: Noise | None = None, starts: int = 8,
             seed: int = 1, max_evaluations: int | None = None, max_step: float | None = 0.01,
             progress: Callable[[str], None] | None = None) -> Identification:
    """Fit ``fit`` (names of ``FITTABLE``) to ``records``; the rest of ``base`` (Table 5.1-5.3
    by default) is held, and ``base`` gives the first start."""
    began = time.perf_counter()
    base = base or WireFile()
    noise = noise or Noise()
    say = progress or (lambda _text: None)
    names = tuple(fit)
    if not records:
        raise DataError("no recorded data to identify from")
    check_fit_options(starts, seed, max_evaluations, max_step)
    problem = Problem(records, names, base, noise, max_step)
    n = len(names)
    if problem.size <= n:
        raise DataError(f"{problem.size} residuals for {n} parameters: too few samples")
    lower = np.array([FITTABLE[name][1] for name in names])
    upper = np.array([FITTABLE[name][2] for name in names])
    x0 = values_of(base, names)
    outside = [f"{name} = {v:g}" for name, v, lo, hi in zip(names, x0, lower, upper)
               if not lo < v < hi]
    if outside:
        raise ParameterError("start", ", ".join(outside), "outside the fit's bounds")
    scale = np.where(np.abs(x0) > 0, np.abs(x0), 1.0)
    rng = np.random.default_rng(seed)
    degrees = problem.size - n
    best = None
    tried = 0
    from scipy.optimize import least_squares  # deferred: 0.7 s, for an identification only

    for k in range(starts):
        if k == 0:
            start = x0
        else:
            start = np.clip(x0 + START_SPREAD * scale * rng.uniform(-1.0, 1.0, n),
                            lower + 1e-9 * scale, upper - 1e-9 * scale)
        tried += 1
        result = least_squares(problem.residuals, start, jac="3-point", bounds=(lower, upper),
                               x_scale=scale, method="trf", max_nfev=max_evaluations)
        chi2 = 2.0 * result.cost / degrees
        say(f"  start {k + 1}/{starts} ({'given values' if k == 0 else 'random'}): reduced "
            f"chi-square {chi2:.4g} after {result.nfev} evaluations"
            f"{'' if result.success else ' (not converged)'}")
        if best is None or (result.success, -result.cost) > (best.success, -best.cost):
            best = result
        if best.success and 2.0 * best.cost / degrees <= POOR_CHI2:
            break
    chi2 = 2.0 * best.cost / degrees
    x = best.x
    wire, surface = build(base, names, x)
    predictions = problem.predict(x)
    rms_y = _rms(np.concatenate([p[0] - r.contraction for p, r in zip(predictions, records)]))
    with_t = [(p[1] - r.temperature)[m] for p, r, m in zip(predictions, records, problem.masks)
              if m is not None]
    residual_rms = {"contraction": rms_y}
    if with_t:
        residual_rms["temperature"] = _rms(np.concatenate(with_t))
    # covariance (J^T J)^-1 s^2 from the SVD of the Jacobian scaled to unit parameters
    jacobian = np.asarray(best.jac) * scale
    _, singular, vt = np.linalg.svd(jacobian, full_matrices=False)
    converged, message = bool(best.success), best.message
    errors = np.full(n, math.inf)
    if not converged:
        message = (f"the fit did not converge ({best.message.rstrip('.')}; best of {tried} "
                   f"start(s), {problem.evaluations} evaluations, reduced chi-square "
                   f"{chi2:.4g})")
    elif singular[-1] <= RANK_TOLERANCE * singular[0]:
        null = vt[-1]
        loose = [name for name, v in zip(names, null) if abs(v) > 0.3]
        converged = False
        message = (f"the data do not determine {', '.join(loose)} (the Jacobian has no full "
                   "rank): record an excitation that reaches them, or hold them (--fit -NAME)")
    else:
        covariance = (vt.T / singular**2) @ vt * chi2
        errors = np.sqrt(np.diag(covariance)) * scale
    at_bounds = [name for name, active in zip(names, best.active_mask) if active]
    if converged and at_bounds:
        message = (f"{', '.join(at_bounds)} ended at the fit's bounds: their standard errors "
                   "do not describe the fit there")
    values = dict(zip(names, (float(v) for v in x)))
    standard_errors = dict(zip(names, (float(e) for e in errors)))
    wire_file = WireFile(wire, surface, {
        "residual_rms": residual_rms,
        "standard_errors": standard_errors,
        "bags": [r.name for r in records],
        "fitted": list(names),
        "noise": {"contraction": noise.contraction, "temperature": noise.temperature},
        "samples": int(problem.size),
        "reduced_chi_square": float(chi2),
    })
    return Identification(
        converged=converged, message=message, names=names,
        start=dict(zip(names, (float(v) for v in x0))), values=values,
        standard_errors=standard_errors, residual_rms=residual_rms,
        reduced_chi_square=float(chi2), samples=int(problem.size),
        evaluations=problem.evaluations, starts_tried=tried,
        wall_time_s=time.perf_counter() - began, wire_file=wire_file, predictions=predictions,
        at_bounds=at_bounds)
