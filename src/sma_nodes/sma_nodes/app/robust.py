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

"""Robust and band objectives: one controller scored over a band of square-wave frequencies and
over wires drawn from a population (manufacturing tolerances, ambient, a fit's standard errors).

The cost of a parameter vector ``x`` is built from the matrix ``e[w, f]`` of normalised errors
e_n (any cost: j1, j2, j3) of wire ``w`` at frequency ``f``:

1. per wire, ``aggregate`` over the band: ``mean``, ``max`` or ``weighted`` (weights given,
   normalised to sum 1);
2. over the wires, ``risk``: ``mean``, ``worst`` (the largest), or ``cvar:A`` (the mean of the
   worst ceil((1 - A) N) wires: the conditional value at risk at level A).

``BandObjective`` is a frozen dataclass, so it pickles and runs in worker processes and on Dask
workers; it is the same function everywhere, so a search gives the same optimum on every engine.
The coupling to the controller is one adapter, ``configure(config, x)``: by default
``RunConfig.with_vector(x)``, so every registered controller (PID, sliding-mode, inverse-PID,
plug-ins) is searched in its own ``SearchSpace``.

Populations are drawn seeded (``Population.sample(n, seed)``): the thesis's wire with stated
tolerances by default (``DEFAULT_TOLERANCES``), ranges from a population file, or a fitted wire
file's standard errors. The population file (YAML)::

    base: fitted_wire.yaml        # optional: a wire file (relative to this file); default the
                                  # thesis's wire and surface
    standard_errors: true         # optional: add the base file's fit.standard_errors as
                                  # normal tolerances
    tolerances:                   # group.field (or a bare field name of Wire / FodSurface)
      wire.diameter:   {relative: 0.05}    # uniform within +-5 % of the base value
      wire.convection: {relative: 0.20}
      wire.t_ambient:  {range: [20, 30]}   # uniform in [20, 30]
      surface.x2:      {normal: 0.0007}    # normal with this standard deviation, cut at 3 sd
      wire.length:     {choice: [0.1, 0.12]}  # one of the values, each as likely
      bench.current_delay: {choice: [0, 1, 2]}  # a bench parameter (its schema name,
      bench.sensor_delay:  {range: [0, 2]}      # core/bench.py): choice, or range (a whole-
      bench.sensor_noise:  {range: [0.02, 0.08]}  # number parameter: integers LOW..HIGH)

Every bad entry is refused with one line naming the file, the entry and the value. The
population ``nominal`` (``--population nominal``) is the thesis's wire with no tolerances: its
members differ only in their noise seeds (below), so it needs a noisy bench.

The bench (noise, delays: ``core/bench.py``) is the run's (``RunConfig.bench``, the CLI's
``--sensor-noise`` etc.); each member may change it (``Member.bench``: schema name -> value).
``Population.sample(n, seed, bench)`` draws the ``bench.*`` entries of member i from
``default_rng([16, seed])`` and, when the member's bench has sensor noise (``sensor_noise`` or
``temperature_noise`` > 0), its own ``noise_seed``: the i-th of ``default_rng([17, seed,
noise_seed]).integers(0, 2**32, n)`` (``noise_seed``: the run's). So the robust cost is the
expected cost over noise realisations (and delays), drawn the same on every engine; the wires
are drawn as without a bench (``default_rng([15, seed])``), and a perfect bench without
``bench.*`` entries draws nothing: the members, and the search, of before.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from sma_nodes.core.bench import BenchSetup, bench_specs
from sma_nodes.core.controllers import ControllerParams
from sma_nodes.core.costs import COSTS
from sma_nodes.core.optimise import (
    check_budget,
    check_method,
    check_seed,
    initial_points,
    optimise,
)
from sma_nodes.core.params import FodSurface, Wire
from sma_nodes.core.reference import SquareWave
from sma_nodes.core.simulate import RunConfig, run_cost
from sma_nodes.core.wirefile import load_wire, read_yaml
from sma_nodes.errors import ParameterError, SmaError

AGGREGATES = ("mean", "max", "weighted")
RISKS = "mean, worst or cvar:A with 0 < A < 1"
KINDS = ("relative", "range", "normal", "choice")
BENCH_KINDS = ("range", "choice")  # a bench entry's value is drawn, not varied about a base
NORMAL_CUT = 3.0  # normal draws are cut at +-3 standard deviations (a wire stays physical)
GROUPS = {"wire": Wire, "surface": FodSurface}
BENCH = "bench"  # the group of the bench's parameters (by schema name, core/bench.py)
BENCH_SPECS = {spec.name: spec for spec in bench_specs()}
NOMINAL = "nominal"  # --population nominal: the thesis's wire, no tolerances (noise seeds only)
SEED_SPACE = 2**32  # noise seeds drawn in [0, 2**32): Sensors.seed's range
RESAMPLE = 100  # draws that may break a constraint (e.g. a_f > a_s) before giving up
# The population is drawn (and held) whole before the search: 1,000 wires are drawn in ~2 s
# and hold ~0.5 MiB (10,000: 20 s on the 2-core machine under load), and one evaluation is
# then 1,000 runs a frequency (~7 s at the default run); 1e9 grew without bound, silently.
# A band of 100 frequencies is a hundred runs a wire an evaluation.
MAX_SAMPLES = 1_000
MAX_FREQUENCIES = 100


# ---------------------------------------------------------------- the controller adapter

def vector_configure(config: RunConfig, x: Sequence[float]) -> RunConfig:
    """The run of the controller's parameter vector ``x`` (the optimiser's vectors): the one
    place this module knows how parameters reach a run."""
    if isinstance(x, ControllerParams):
        return config.with_controller(x)
    return config.with_vector(np.asarray(x, dtype=float))


# ---------------------------------------------------------------- populations

@dataclass(frozen=True)
class Tolerance:
    """How one field of the wire (``group`` "wire") or surface ("surface") varies."""

    group: str  # wire, surface or bench
    name: str  # the field's name (bench: the parameter's schema name)
    kind: str  # relative: uniform in base*(1 +- a); range: uniform in [a, b]; normal: sd a;
    a: float  # choice: one of values
    b: float = 0.0
    values: tuple = ()  # choice: the values
    whole: bool = False  # range of a whole-number parameter: an integer in a..b

    def draw(self, base: float, rng: np.random.Generator):
        if self.kind == "relative":
            return float(base * (1.0 + rng.uniform(-self.a, self.a)))
        if self.kind == "range":
            if self.whole:
                return int(rng.integers(int(self.a), int(self.b), endpoint=True))
            return float(rng.uniform(self.a, self.b))
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        return float(base + self.a * np.clip(rng.standard_normal(), -NORMAL_CUT, NORMAL_CUT))

    def describe(self) -> str:
        if self.kind == "relative":
            return f"{self.group}.{self.name} +-{100 * self.a:g} %"
        if self.kind == "range":
            return f"{self.group}.{self.name} in [{self.a:g}, {self.b:g}]"
        if self.kind == "choice":
            return f"{self.group}.{self.name} one of {list(self.values)}"
        return f"{self.group}.{self.name} sd {self.a:g}"


DEFAULT_TOLERANCES = (Tolerance("wire", "diameter", "relative", 0.05),
                      Tolerance("wire", "convection", "relative", 0.20),
                      Tolerance("wire", "t_ambient", "range", 20.0, 30.0))


@dataclass(frozen=True)
class Member:
    """One wire of a population: its heating model, its hysteresis surface and what it
    changes of the run's bench (schema name -> value pairs: its noise seed, a delay drawn;
    none: the run's bench)."""

    wire: Wire
    surface: FodSurface
    bench: tuple[tuple[str, object], ...] = ()

    def bench_of(self, bench: BenchSetup) -> BenchSetup:
        """The run's ``bench`` as this member has it."""
        return bench.with_values(**dict(self.bench)) if self.bench else bench


@dataclass(frozen=True)
class Population:
    base: Member = field(default_factory=lambda: Member(Wire(), FodSurface()))
    tolerances: tuple[Tolerance, ...] = DEFAULT_TOLERANCES
    source: str = "the thesis's wire"

    @property
    def wire_tolerances(self) -> tuple[Tolerance, ...]:
        return tuple(t for t in self.tolerances if t.group != BENCH)

    @property
    def bench_tolerances(self) -> tuple[Tolerance, ...]:
        return tuple(t for t in self.tolerances if t.group == BENCH)

    def check(self, bench: BenchSetup | None) -> None:
        """Refuse a population whose members would all be the same run."""
        if not self.tolerances and not (bench is not None and bench.noisy):
            raise ParameterError("population", self.source, "has no tolerances, so its "
                                 "members differ only in their noise seeds: the bench needs "
                                 "noise (e.g. --sensor-noise 0.05)")

    def sample(self, count: int, seed: int | None,
               bench: BenchSetup | None = None) -> tuple[Member, ...]:
        """``count`` wires drawn with ``seed`` (the same seed, the same wires); with the run's
        ``bench``, each with its noise seed (if the bench is noisy) and its ``bench.*``
        entries drawn (see the module doc)."""
        check_samples(count)
        self.check(bench)
        seed = 0 if seed is None else int(seed)
        rng = np.random.default_rng([15, seed])
        members = tuple(self._draw(rng) for _ in range(count))
        if bench is None and not self.bench_tolerances:
            return members
        draws = self._draw_benches(count, seed, bench or BenchSetup())
        return tuple(replace(m, bench=d) for m, d in zip(members, draws))

    def _draw_benches(self, count: int, seed: int, bench: BenchSetup) -> list[tuple]:
        rng = np.random.default_rng([16, seed])
        seeds = np.random.default_rng([17, seed, bench.sensors.seed]).integers(
            0, SEED_SPACE, count)
        base = bench.values()
        draws = []
        for k in range(count):
            values = {t.name: t.draw(base[t.name], rng) for t in self.bench_tolerances}
            if bench.with_values(**values).noisy:
                values["noise_seed"] = int(seeds[k])
            draws.append(tuple(values.items()))
        return draws

    def _draw(self, rng: np.random.Generator) -> Member:
        error = None
        for _ in range(RESAMPLE):
            values = {"wire": {}, "surface": {}}
            for t in self.wire_tolerances:
                base = getattr(getattr(self.base, t.group), t.name)
                values[t.group][t.name] = t.draw(base, rng)
            try:
                return Member(replace(self.base.wire, **values["wire"]),
                              replace(self.base.surface, **values["surface"]))
            except ParameterError as bad:
                error = bad
        raise SmaError(f"{self.source}: {RESAMPLE} draws in a row broke a constraint of the "
                       f"wire (last: {error}); narrow the tolerances")

    def describe(self, bench: BenchSetup | None = None) -> str:
        """The population in words (with the run's ``bench``: whether noise seeds are drawn;
        the text of before for a perfect bench)."""
        text = f"{self.source}: " + (", ".join(t.describe() for t in self.tolerances)
                                     or "no tolerances")
        if bench is not None and (bench.noisy or any(
                bench.with_values(**{t.name: v}).noisy for t in self.bench_tolerances
                for v in (t.values or (t.b,)))):
            text += "; a noise seed per wire"
        return text


def _field_group(path: str, key: str) -> tuple[str, str]:
    group, _, name = key.rpartition(".")
    if group == BENCH:
        if name not in BENCH_SPECS:
            raise SmaError(f"{path}: {key}: not a bench parameter (use bench.<name>, a "
                           "parameter of docs/bench.md, e.g. bench.current_delay)")
        if name == "noise_seed":
            raise SmaError(f"{path}: {key}: is drawn for every wire when the bench is noisy "
                           "(from --seed and --noise-seed): not a tolerance")
        return group, name
    if group:
        if group not in GROUPS or name not in {f.name for f in fields(GROUPS[group])}:
            raise SmaError(f"{path}: {key}: not a field (use wire.<field> or surface.<field>)")
        return group, name
    for group, cls in GROUPS.items():
        if key in {f.name for f in fields(cls)}:
            return group, key
    raise SmaError(f"{path}: {key}: not a field of the wire or the surface")


def _number(path: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SmaError(f"{path}: {key} = {value!r}: must be a finite number")
    return float(value)


def _bench_tolerance(path: str, key: str, name: str, kind: str, value: object) -> Tolerance:
    """A ``bench.<name>`` entry, every value it can draw checked against the schema."""
    spec = BENCH_SPECS[name]
    if not isinstance(value, list) or not value or (kind == "range" and len(value) != 2):
        raise SmaError(f"{path}: {key}.{kind} = {value!r}: must be "
                       + ("[LOW, HIGH]" if kind == "range" else "a list [V1, V2, ...]"))
    if kind == "range" and spec.kind is str:
        raise SmaError(f"{path}: {key}.range = {value!r}: {name} is one of "
                       f"{list(spec.choices or ())}: use {{choice: [...]}}")
    try:
        values = tuple(spec.check(v) for v in value)
    except ParameterError as bad:
        raise SmaError(f"{path}: {key}.{kind} = {value!r}: {bad}") from None
    if kind == "choice":
        return Tolerance(BENCH, name, kind, 0.0, values=values)
    if not values[0] < values[1]:
        raise SmaError(f"{path}: {key}.range = {value!r}: needs LOW < HIGH")
    return Tolerance(BENCH, name, kind, float(values[0]), float(values[1]),
                     whole=spec.kind is int)


def _tolerance(path: str, key: str, spec: object) -> Tolerance:
    group, name = _field_group(path, key)
    kinds = BENCH_KINDS if group == BENCH else KINDS
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in kinds:
        raise SmaError(f"{path}: {key} = {spec!r}: must be " + (
            "{choice: [V1, V2, ...]} or {range: [LOW, HIGH]} (a bench parameter)"
            if group == BENCH else "{relative: F}, {range: [LOW, HIGH]}, {normal: SD} or "
            "{choice: [V1, V2, ...]}"))
    kind, value = next(iter(spec.items()))
    if group == BENCH:
        return _bench_tolerance(path, key, name, kind, value)
    if kind == "choice":
        if not isinstance(value, list) or not value:
            raise SmaError(f"{path}: {key}.choice = {value!r}: must be a list [V1, V2, ...]")
        return Tolerance(group, name, kind, 0.0,
                         values=tuple(_number(path, f"{key}.choice", v) for v in value))
    if kind == "range":
        if not isinstance(value, list) or len(value) != 2:
            raise SmaError(f"{path}: {key}.range = {value!r}: must be [LOW, HIGH]")
        low, high = (_number(path, f"{key}.range", v) for v in value)
        if not low < high:
            raise SmaError(f"{path}: {key}.range = {value!r}: needs LOW < HIGH")
        return Tolerance(group, name, kind, low, high)
    number = _number(path, f"{key}.{kind}", value)
    if number < 0.0 or (kind == "relative" and number >= 1.0):
        raise SmaError(f"{path}: {key}.{kind} = {value!r}: must be in "
                       f"{'[0, 1)' if kind == 'relative' else '[0, inf)'}")
    return Tolerance(group, name, kind, number)


def standard_error_tolerances(path: str, errors: object) -> tuple[Tolerance, ...]:
    """A fitted wire file's ``fit.standard_errors`` as normal tolerances."""
    if not isinstance(errors, dict) or not errors:
        raise SmaError(f"{path}: no fit.standard_errors to draw a population from")
    return tuple(_tolerance(path, key, {"normal": value}) for key, value in errors.items())


def load_population(path: str | Path) -> Population:
    """A population file, or a wire file whose fit has standard errors, or ``nominal`` (the
    thesis's wire with no tolerances; see the module doc)."""
    if str(path) == NOMINAL:
        return Population(tolerances=(), source="the thesis's wire (nominal)")
    path = Path(path)
    document = read_yaml(path, "population file")
    if isinstance(document, dict) and set(document) & {"wire", "surface", "fit"}:
        wire_file = load_wire(path)
        return Population(Member(wire_file.wire, wire_file.surface),
                          standard_error_tolerances(str(path),
                                                    wire_file.fit.get("standard_errors")),
                          f"{path} (standard errors)")
    if not isinstance(document, dict):
        raise SmaError(f"{path}: a population file is a mapping with 'tolerances' (and "
                       f"optional 'base', 'standard_errors'), got {type(document).__name__}")
    unknown = set(document) - {"base", "standard_errors", "tolerances"}
    if unknown:
        raise SmaError(f"{path}: unknown key(s) {sorted(unknown)} (known: base, "
                       "standard_errors, tolerances)")
    base, fit = Member(Wire(), FodSurface()), {}
    if document.get("base") is not None:
        wire_file = load_wire(path.parent / str(document["base"]))
        base, fit = Member(wire_file.wire, wire_file.surface), wire_file.fit
    tolerances: list[Tolerance] = []
    use_errors = document.get("standard_errors", False)
    if not isinstance(use_errors, bool):
        raise SmaError(f"{path}: standard_errors = {use_errors!r}: must be true or false")
    if use_errors:
        if document.get("base") is None:
            raise SmaError(f"{path}: standard_errors: true needs a fitted 'base' wire file")
        tolerances += standard_error_tolerances(str(path), fit.get("standard_errors"))
    given = document.get("tolerances") or {}
    if not isinstance(given, dict):
        raise SmaError(f"{path}: tolerances = {given!r}: must be a mapping field -> spec")
    tolerances += [_tolerance(str(path), str(key), spec) for key, spec in given.items()]
    if not tolerances:
        raise SmaError(f"{path}: no tolerances: every wire would be the base wire")
    return Population(base, tuple(tolerances), str(path))


# ---------------------------------------------------------------- aggregation and risk

def parse_risk(text: str) -> tuple[str, float]:
    """("mean", 0), ("worst", 1) or ("cvar", A)."""
    text = str(text).strip()
    if text in ("mean", "worst"):
        return text, 0.0 if text == "mean" else 1.0
    if text.startswith("cvar:"):
        try:
            level = float(text[5:])
        except ValueError:
            level = math.nan
        if 0.0 < level < 1.0:
            return "cvar", level
    raise ParameterError("risk", text, f"must be {RISKS}")


def tail_mean(values: np.ndarray, level: float) -> float:
    """CVaR at ``level``: the mean of the worst ceil((1 - level) N) values."""
    count = max(1, math.ceil((1.0 - level) * len(values) - 1e-9))
    return float(np.mean(np.sort(values)[-count:]))


def check_samples(count: int) -> int:
    """The number of wires drawn: 1 to ``MAX_SAMPLES``."""
    if isinstance(count, bool) or int(count) != count or not 1 <= count <= MAX_SAMPLES:
        raise ParameterError("population-samples", count, f"must be a whole number in [1, "
                             f"{MAX_SAMPLES:,}] (each evaluation runs every wire at every "
                             "frequency)")
    return int(count)


def check_band(frequencies: Sequence[float], aggregate: str,
               weights: Sequence[float] | None) -> tuple[tuple[float, ...], tuple | None]:
    """Validated frequencies and (normalised) weights."""
    band = tuple(float(f) for f in frequencies)
    if not band:
        raise ParameterError("frequencies", list(frequencies), "needs at least one frequency")
    for k, f in enumerate(band):
        if not (math.isfinite(f) and f > 0.0):
            raise ParameterError("frequencies", f, "must be > 0 Hz")
        if f in band[:k]:
            raise ParameterError("frequencies", f, "is listed twice (each frequency counts "
                                 "once in the band)")
    if len(band) > MAX_FREQUENCIES:
        raise ParameterError("frequencies", f"{len(band)} frequencies",
                             f"at most {MAX_FREQUENCIES} (each evaluation runs every one)")
    if aggregate not in AGGREGATES:
        raise ParameterError("aggregate", aggregate, f"must be one of {list(AGGREGATES)}")
    if aggregate != "weighted":
        if weights:
            raise ParameterError("weights", list(weights), "apply to --aggregate weighted only")
        return band, None
    if not weights or len(weights) != len(band):
        raise ParameterError("weights", list(weights or []),
                             f"--aggregate weighted needs {len(band)} weights, one a frequency")
    values = [float(w) for w in weights]
    if any(not (math.isfinite(w) and w >= 0.0) for w in values) or sum(values) <= 0.0:
        raise ParameterError("weights", values, "must be >= 0 with a positive sum")
    return band, tuple(w / sum(values) for w in values)


# ---------------------------------------------------------------- the objective

@dataclass(frozen=True)
class BandObjective:
    """x -> the robust cost of ``x`` over ``frequencies`` and ``members`` (picklable)."""

    config: RunConfig  # scheme, limits, cycles and amplitude of the square wave; x sets the rest
    frequencies: tuple[float, ...]
    members: tuple[Member, ...]
    cost: str = "j1"
    aggregate: str = "mean"
    weights: tuple[float, ...] | None = None
    risk: str = "mean"
    configure: Callable[[RunConfig, Sequence[float]], RunConfig] = vector_configure

    def __post_init__(self) -> None:
        if self.cost not in COSTS:
            raise ParameterError("cost", self.cost, f"must be one of {list(COSTS)}")
        if not isinstance(self.config.reference, SquareWave):
            raise ParameterError("reference", self.config.reference.describe(),
                                 "a frequency band needs a square-wave reference")
        band, weights = check_band(self.frequencies, self.aggregate, self.weights)
        object.__setattr__(self, "frequencies", band)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "members", tuple(self.members))
        if not self.members:
            raise ParameterError("population-samples", 0, "must be >= 1")
        parse_risk(self.risk)

    @property
    def runs_per_evaluation(self) -> int:
        return len(self.members) * len(self.frequencies)

    def run_config(self, x: Sequence[float], member: Member, frequency: float) -> RunConfig:
        square = replace(self.config.reference, frequency=frequency)
        return self.configure(replace(self.config, reference=square, wire=member.wire,
                                      surface=member.surface,
                                      bench=member.bench_of(self.config.bench)), x)

    def errors(self, x: Sequence[float]) -> np.ndarray:
        """e_n[wire, frequency] of ``x``."""
        return np.array([[run_cost(self.run_config(x, m, f), self.cost, True)
                          for f in self.frequencies] for m in self.members])

    def per_wire(self, errors: np.ndarray) -> np.ndarray:
        """The band aggregate of every wire."""
        if self.aggregate == "max":
            return errors.max(axis=1)
        if self.aggregate == "weighted":
            return errors @ np.asarray(self.weights)
        return errors.mean(axis=1)

    def score(self, errors: np.ndarray) -> float:
        per_wire = self.per_wire(errors)
        kind, level = parse_risk(self.risk)
        if kind == "mean":
            return float(per_wire.mean())
        if kind == "worst":
            return float(per_wire.max())
        return tail_mean(per_wire, level)

    def __call__(self, x: Sequence[float]) -> float:
        return self.score(self.errors(x))

    def nominal(self, member: Member) -> BandObjective:
        """The same band on one wire (the nominal controller's objective)."""
        return replace(self, members=(member,))

    def at(self, frequency: float) -> BandObjective:
        """One frequency of the band (a per-frequency optimum's objective)."""
        return replace(self, frequencies=(float(frequency),), aggregate="mean", weights=None)


@dataclass(frozen=True)
class Errors:
    """x -> e_n[wire, frequency] of an objective (a picklable task for a pool)."""

    objective: BandObjective

    def __call__(self, x: Sequence[float]) -> np.ndarray:
        return self.objective.errors(x)


# ---------------------------------------------------------------- the robust study

@dataclass(frozen=True)
class RobustSettings:
    """What a robust optimisation searches: the band, the population and the search."""

    frequencies: tuple[float, ...]
    cost: str = "j1"
    aggregate: str = "mean"
    weights: tuple[float, ...] | None = None
    risk: str = "mean"
    samples: int = 16
    seed: int | None = 1
    starts: int = 8
    given: tuple[tuple[float, ...], ...] = ()
    method: str = "nelder-mead"
    max_evaluations: int | None = None  # the method's default (core.optimise.BUDGETS)
    compare: bool = True  # also the nominal and the per-frequency optima

    def __post_init__(self) -> None:
        band, weights = check_band(self.frequencies, self.aggregate, self.weights)
        object.__setattr__(self, "frequencies", band)
        object.__setattr__(self, "weights", weights)
        parse_risk(self.risk)
        if self.cost not in COSTS:
            raise ParameterError("cost", self.cost, f"must be one of {list(COSTS)}")
        check_samples(self.samples)
        check_method(self.method)
        check_budget(self.max_evaluations)
        check_seed(self.seed)
        if self.starts < 1:
            raise ParameterError("starts", self.starts, "must be >= 1")


@dataclass
class RobustOptimum:
    """One optimum and its e_n over the whole population and band."""

    name: str
    x: np.ndarray
    cost: float  # of its own objective
    evaluations: int
    errors: np.ndarray | None = None  # e_n[wire, frequency] on the population

    def summary(self, objective: BandObjective) -> dict:
        data = {"name": self.name, "x": [float(v) for v in self.x],
                "params": dict(zip(objective.config.space().names, map(float, self.x))),
                "cost": self.cost,
                "evaluations": self.evaluations}
        if self.errors is not None:
            data.update(robust_cost=objective.score(self.errors),
                        **spread(self.errors, objective))
        return data


@dataclass
class RobustResult:
    settings: RobustSettings
    population: str
    objective: BandObjective
    robust: RobustOptimum
    nominal: RobustOptimum | None
    per_frequency: list[RobustOptimum]
    runs: int
    wall_time_s: float

    def summary(self) -> dict:
        data = {"frequencies": list(self.settings.frequencies), "cost": self.settings.cost,
                "aggregate": self.settings.aggregate, "risk": self.settings.risk,
                "population": self.population, "wires": len(self.objective.members),
                "seed": self.settings.seed,
                "robust": self.robust.summary(self.objective),
                "nominal": self.nominal.summary(self.objective) if self.nominal else None,
                "per_frequency": [c.summary(self.objective) for c in self.per_frequency],
                "runs": self.runs, "wall_time_s": self.wall_time_s}
        if any(m.bench for m in self.objective.members):
            # what each wire changes of the run's bench (its noise seed, delays drawn)
            data["bench_draws"] = [dict(m.bench) for m in self.objective.members]
        return data


def spread(errors: np.ndarray, objective: BandObjective) -> dict:
    """Per-frequency spread over the wires and per-wire spread of the band aggregate."""
    per_wire = objective.per_wire(errors)
    return {"per_frequency": [{"frequency": f, "min": float(column.min()),
                               "median": float(np.median(column)), "mean": float(column.mean()),
                               "worst": float(column.max())}
                              for f, column in zip(objective.frequencies, errors.T)],
            "per_wire": {"min": float(per_wire.min()), "median": float(np.median(per_wire)),
                         "worst": float(per_wire.max())},
            "worst": float(errors.max())}


def _phase(pool, label: str):
    return pool.phase(label) if hasattr(pool, "phase") else pool


def search(objective: BandObjective, settings: RobustSettings, pool=None) -> tuple:
    """(x, cost, evaluations) of the multi-start search (the optimiser's API; the one call
    that depends on its signature)."""
    space = objective.config.space()
    starts = initial_points(space, settings.method, settings.starts, settings.seed,
                            settings.given)
    result = optimise(objective, space, starts, method=settings.method,
                      max_evaluations=settings.max_evaluations, seed=settings.seed, pool=pool)
    return np.asarray(result.x, dtype=float), float(result.cost), int(result.evaluations)


def robust_study(config: RunConfig, settings: RobustSettings,
                 population: Population | None = None, pool=None) -> RobustResult:
    """The robust optimum over the band and ``settings.samples`` wires of ``population``;
    with ``compare`` also the nominal band optimum (the base wire only) and the per-frequency
    optima (base wire, one frequency each), every one evaluated on the whole population."""
    began = time.perf_counter()
    population = population or Population()
    members = population.sample(settings.samples, settings.seed, config.bench)
    objective = BandObjective(config, settings.frequencies, members, settings.cost,
                              settings.aggregate, settings.weights, settings.risk)
    runs = 0

    def optimum(name: str, target: BandObjective) -> RobustOptimum:
        nonlocal runs
        x, cost, evaluations = search(target, settings, _phase(pool, name))
        runs += evaluations * target.runs_per_evaluation
        return RobustOptimum(name, x, cost, evaluations)

    robust = optimum("robust", objective)
    nominal, per_frequency = None, []
    if settings.compare:
        nominal_objective = objective.nominal(population.base)
        nominal = optimum("nominal", nominal_objective)
        per_frequency = [optimum(f"{f:g} Hz", nominal_objective.at(f))
                         for f in objective.frequencies]
    controllers = [robust] + ([nominal] if nominal else []) + per_frequency
    evaluate = Errors(objective)
    tasks = [c.x for c in controllers]
    engine = _phase(pool, "population") if pool else None
    results = engine.map(evaluate, tasks) if engine else map(evaluate, tasks)
    for controller, errors in zip(controllers, results):
        controller.errors = np.asarray(errors)
    runs += len(controllers) * objective.runs_per_evaluation
    return RobustResult(settings, population.describe(config.bench), objective, robust, nominal,
                        per_frequency, runs, time.perf_counter() - began)
