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

"""Step-response metrics of a run: rise time, settling time, overshoot, steady-state error, IAE,
ISE and ITAE of every step of the reference to a new target (each cycle's rise of a square wave;
a step's one rise), and their mean and worst over the run.

The definitions are python-control's ``step_info`` (rise 10-90 %, settling within 2 %, overshoot
in percent of the step) applied to each step as its own response: time from the step's first
sample ``t0``, output ``x = y - y0`` from the contraction at that sample, final value the step
``A = r - y0`` (``step_info(x, t - t0, yfinal=A)``). Rise and settling are sample times (no
interpolation), as there. The steady-state error is ``r - y`` at the step's last sample, before
the reference changes again; the integrals (trapezoid on the samples) run over the same samples,
ITAE weighting by ``t - t0``. Steps down to 0 are not responses (the wire cools by itself: the
controllers give no current at a zero reference), so a square wave has one response a cycle.

Fed in chunks, like ``costs.CostAccumulator``: a run is never kept whole for its metrics; a
response's state is a few numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sma_nodes.core.costs import samples
from sma_nodes.core.optimise import INFEASIBLE
from sma_nodes.errors import ParameterError

RISE_LIMITS = (0.1, 0.9)
SETTLING_BAND = 0.02
METRICS = ("rise_s", "settling_s", "overshoot_pct", "steady_state_error", "iae", "ise", "itae")


@dataclass
class _Step:
    """The running state of one step's response."""

    t0: int
    y0: float
    target: float
    lower_t: int | None = None   # first sample at 10 % of the step
    upper_t: int | None = None   # first sample at 90 %
    settled_t: int | None = None  # the sample after the last one outside the band
    settle_next: bool = False    # the last sample fed was outside the band
    peak: float = -math.inf      # the largest sgn * x
    last: tuple[int, float] | None = None  # (t, e) of the last sample fed
    iae: float = 0.0
    ise: float = 0.0
    itae: float = 0.0

    def __post_init__(self) -> None:
        self.settled_t = self.t0  # python-control: settled at the start if never outside

    def feed(self, t: np.ndarray, r: np.ndarray, y: np.ndarray) -> None:
        size = self.target - self.y0
        sign = 1.0 if size >= 0 else -1.0
        x = sign * (y - self.y0)
        if self.settle_next:
            self.settled_t, self.settle_next = int(t[0]), False
        if self.lower_t is None:
            hit = np.flatnonzero(x >= RISE_LIMITS[0] * abs(size))
            self.lower_t = int(t[hit[0]]) if len(hit) else None
        if self.upper_t is None:
            hit = np.flatnonzero(x >= RISE_LIMITS[1] * abs(size))
            self.upper_t = int(t[hit[0]]) if len(hit) else None
        outside = np.flatnonzero(np.abs(y - r) >= SETTLING_BAND * abs(size))
        if len(outside):
            k = int(outside[-1]) + 1
            if k < len(t):
                self.settled_t = int(t[k])
            else:
                self.settled_t, self.settle_next = None, True
        self.peak = max(self.peak, float(x.max()))
        e = r - y
        ts = np.concatenate(([self.last[0]], t)) if self.last else t
        es = np.concatenate(([self.last[1]], e)) if self.last else e
        dt = np.diff(ts) * 1e-9
        rel = (ts - self.t0) * 1e-9
        a = np.abs(es)
        self.iae += 0.5 * float(np.sum((a[1:] + a[:-1]) * dt))
        self.ise += 0.5 * float(np.sum((es[1:] ** 2 + es[:-1] ** 2) * dt))
        self.itae += 0.5 * float(np.sum((rel[1:] * a[1:] + rel[:-1] * a[:-1]) * dt))
        self.last = (int(t[-1]), float(e[-1]))

    def result(self) -> dict:
        size = abs(self.target - self.y0)
        rise = (None if self.lower_t is None or self.upper_t is None
                else (self.upper_t - self.lower_t) * 1e-9)
        settling = None if self.settled_t is None else (self.settled_t - self.t0) * 1e-9
        overshoot = max(0.0, 100.0 * (self.peak - size) / size) if size > 0 else 0.0
        duration = (self.last[0] - self.t0) * 1e-9
        level = abs(self.target)
        return {"t0_s": self.t0 * 1e-9, "rise_s": rise, "settling_s": settling,
                "overshoot_pct": overshoot, "steady_state_error": self.last[1],
                "iae": self.iae, "ise": self.ise, "itae": self.itae,
                # the same integrals of the reference, which normalize them (costs.Costs)
                "iae_reference": level * duration, "ise_reference": level ** 2 * duration,
                "itae_reference": level * duration ** 2 / 2}


class ResponseAccumulator:
    """The step responses of samples fed in time order, in any number of chunks."""

    def __init__(self) -> None:
        self.steps: list[dict] = []
        self._current: _Step | None = None
        self._level: float | None = None  # the reference of the last sample fed

    def feed(self, t_ns: np.ndarray, r: np.ndarray, y: np.ndarray) -> None:
        t_ns, r, y = samples(t_ns, r, y)
        if not len(t_ns):
            return
        previous = np.concatenate(([self._level if self._level is not None else 0.0], r[:-1]))
        starts = np.flatnonzero(r != previous)  # samples where the reference changes
        changes = set(starts.tolist())
        bounds = [0, *starts.tolist(), len(t_ns)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a == b:
                continue
            if a in changes:
                self._close()
                if r[a] != 0.0:
                    self._current = _Step(int(t_ns[a]), float(y[a]), float(r[a]))
            if self._current is not None:
                self._current.feed(t_ns[a:b], r[a:b], y[a:b])
        self._level = float(r[-1])

    def _close(self) -> None:
        if self._current is not None:
            self.steps.append(self._current.result())
            self._current = None

    def result(self) -> dict:
        """Every response so far (the last one as fed up to now), with their mean and worst:
        the largest value of each metric (of the steady-state error: the largest in size);
        a rise or settling that never happened counts as the worst (None) and is left out of
        the mean (``unsettled`` counts them)."""
        steps = [*self.steps, *([self._current.result()] if self._current else [])]
        out: dict = {"responses": len(steps), "unsettled": sum(
            s["settling_s"] is None for s in steps), "mean": {}, "worst": {}}
        for name in METRICS:
            values = [s[name] for s in steps]
            known = [v for v in values if v is not None]
            out["mean"][name] = float(np.mean(known)) if known else None
            if name == "steady_state_error":
                out["worst"][name] = max(known, key=abs) if known else None
            else:
                out["worst"][name] = (None if len(known) < len(values) or not known
                                      else float(max(known)))
        out["by_step"] = steps
        return out


def step_response(t_ns: np.ndarray, r: np.ndarray, y: np.ndarray) -> dict:
    """The step responses of a whole run (``ResponseAccumulator`` fed once)."""
    accumulator = ResponseAccumulator()
    accumulator.feed(t_ns, r, y)
    return accumulator.result()


# ---------------------------------------------------------------- requirements

# the names a requirement takes -> the metric it bounds (the worst response's)
REQUIRABLE = {"rise": "rise_s", "settling": "settling_s", "overshoot": "overshoot_pct",
              "steady-state-error": "steady_state_error", "iae": "iae", "ise": "ise",
              "itae": "itae"}
# INFEASIBLE (core.optimise): the cost of a run that breaks a requirement, plus its violations
NEVER = 1e6  # the violation of a metric that never happened: worse than any finite one ...
MOST = 1e5  # ... which is capped here (a tight bound cannot make a miss look better than never)
ACTIVE = 0.01  # a met requirement within this share of its bound is active at the optimum


@dataclass(frozen=True)
class Requirement:
    """An upper bound on a step-response metric of every response of a run (``--require
    overshoot<=5``: no response overshoots by more than 5 %): the worst response's value
    (the steady-state error's in size) must not exceed it, and a rise or settling that never
    happens breaks it."""

    name: str
    bound: float

    @classmethod
    def parse(cls, text: str) -> Requirement:
        name, sep, bound = str(text).partition("<=")
        name = name.strip()
        if not sep or name not in REQUIRABLE:
            raise ParameterError("require", text, "takes NAME<=BOUND with NAME one of "
                                 f"{list(REQUIRABLE)} (e.g. overshoot<=5, settling<=2.0)")
        try:
            value = float(bound)
        except ValueError:
            raise ParameterError("require", text, "its bound must be a number") from None
        if not math.isfinite(value) or value < 0:
            raise ParameterError("require", text, "its bound must be a finite number >= 0")
        return cls(name, value)

    def __str__(self) -> str:
        return f"{self.name}<={self.bound:g}"

    def value(self, response: dict) -> float | None:
        """The worst response's value of the metric (None: a rise or settling that never
        happened, or no response at all)."""
        if not response["responses"]:
            return None
        value = response["worst"][REQUIRABLE[self.name]]
        return None if value is None else abs(value)

    def violation(self, response: dict) -> float:
        """0 when met; else by how much it is broken, relative to the bound (at most ``MOST``),
        and ``NEVER`` when the metric never happened: a run that never rises or settles is
        worse than any run that does, however late."""
        value = self.value(response)
        if value is None:
            return NEVER
        return min(MOST, max(0.0, (value - self.bound) / max(self.bound, 1e-12)))

    def report(self, response: dict) -> dict:
        """How the run meets it: its value, met or not, and whether it is active (met within
        ``ACTIVE`` of the bound: the optimum leans on it)."""
        value = self.value(response)
        met = self.violation(response) == 0.0
        return {"require": str(self), "value": value, "met": met,
                "active": bool(met and value is not None
                               and value >= (1.0 - ACTIVE) * self.bound)}


def penalised(cost: float, response: dict, requirements) -> float:
    """``cost`` if the run meets every requirement; else ``INFEASIBLE`` plus the sum of the
    relative violations, so that every feasible run is better than any infeasible one, and of
    two infeasible ones the less infeasible is better (the search is led back to the
    feasible region)."""
    broken = sum(r.violation(response) for r in requirements)
    return cost if broken == 0.0 else INFEASIBLE + broken


def cost_text(cost: float) -> str:
    """A search's cost as a progress line shows it: the value, or for a run that breaks a
    requirement (``penalised``) the sum of its relative violations, not the raw penalty."""
    if cost >= INFEASIBLE:
        return f"infeasible (requirements missed by {cost - INFEASIBLE:.3g})"
    return f"{cost:.6g}"
