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

"""Real-time stepping: sleeping to absolute deadlines and the period statistics a real-time run
reports (what the plant node's ``mode:=realtime`` tells about itself). ROS-free."""

from __future__ import annotations

import ctypes
import ctypes.util
import time

import numpy as np

TIMINGS = ("thread", "timer")  # what paces a realtime plant: a timing thread, an rclpy timer
_CLOCK_MONOTONIC, _TIMER_ABSTIME = 1, 1  # <time.h> on Linux; time.monotonic_ns's clock


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_clock_nanosleep():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        function = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                         ctypes.POINTER(_Timespec)]
    return function


_clock_nanosleep = _load_clock_nanosleep()
HAVE_CLOCK_NANOSLEEP = _clock_nanosleep is not None


def sleep_until(deadline_ns: int) -> None:
    """Sleep until ``time.monotonic_ns()`` reaches ``deadline_ns``: ``clock_nanosleep`` with an
    absolute deadline where libc has it (no drift from computing a relative sleep, and the GIL
    is released meanwhile), ``time.sleep`` otherwise."""
    if _clock_nanosleep is not None:
        spec = _Timespec(deadline_ns // 1_000_000_000, deadline_ns % 1_000_000_000)
        while _clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(spec), None) == 4:
            pass  # EINTR: a signal woke it early; the deadline stands
        return
    remaining = deadline_ns - time.monotonic_ns()
    if remaining > 0:
        time.sleep(remaining * 1e-9)


def _percentiles(values_ns: list[int]) -> dict:
    if not values_ns:
        return {"p50_ms": None, "p99_ms": None, "max_ms": None}
    array = np.asarray(values_ns, dtype=np.float64) * 1e-6
    p50, p99 = np.percentile(array, [50, 99])
    return {"p50_ms": float(p50), "p99_ms": float(p99), "max_ms": float(array.max())}


class PeriodStats:
    """What a real-time run at a nominal ``period_ns`` did, step by step.

    Step k is due at ``start + k * period`` (an absolute deadline, so one late step does not
    make every later one late). Per step it records the period since the previous step, its
    lateness against its own deadline, and whether the controller answered the previous
    sample before it; ``missed`` counts deadlines that passed with no step at all (a step
    more than one period late), ``late`` steps that started more than ``late_fraction`` of a
    period after their deadline. ``sim_ns`` is the time the plant integrated over, so
    ``drift`` compares it with the wall clock."""

    def __init__(self, period_ns: int, late_fraction: float = 0.1) -> None:
        self.period_ns = int(period_ns)
        self.late_ns = int(period_ns * late_fraction)
        self.periods: list[int] = []
        self.lateness: list[int] = []
        self.latencies: list[int] = []
        self.samples = 0
        self.answered = 0
        self.missed = 0
        self.late = 0
        self.sim_ns = 0
        self.start_ns: int | None = None
        self.last_ns: int | None = None

    def begin(self, now_ns: int) -> None:
        """The run starts (sample 0 goes out) at ``now_ns``; step k is due a k-th period on."""
        self.start_ns = self.last_ns = now_ns

    def deadline(self, k: int) -> int:
        return self.start_ns + k * self.period_ns

    def step(self, now_ns: int, deadline_ns: int, answered: bool) -> int:
        """Record a step taken at ``now_ns`` for the deadline ``deadline_ns`` (``answered``:
        the controller's answer to the sample before it had come); return the number of
        later deadlines that already passed (to be skipped)."""
        self.periods.append(now_ns - self.last_ns)
        self.sim_ns += now_ns - self.last_ns
        self.last_ns = now_ns
        lateness = now_ns - deadline_ns
        self.lateness.append(lateness)
        if lateness > self.late_ns:
            self.late += 1
        skipped = max(0, lateness // self.period_ns)
        self.missed += skipped
        self.samples += 1
        self.answered += bool(answered)
        return skipped

    def answer(self, latency_ns: int) -> None:
        self.latencies.append(latency_ns)

    def summary(self) -> dict:
        """The statistics as JSON-ready numbers (times in ms)."""
        wall_ns = (self.last_ns - self.start_ns) if self.start_ns is not None and \
            self.last_ns is not None else 0
        errors = [abs(p - self.period_ns) for p in self.periods]
        graded = self.samples  # each step grades the answer to the sample before it
        return {
            "period_nominal_ms": self.period_ns * 1e-6,
            "steps": self.samples, "missed": self.missed, "late": self.late,
            "answered": self.answered, "answered_fraction":
                (self.answered / graded) if graded else None,
            "period": _percentiles(self.periods),
            "period_error": _percentiles(errors),
            "lateness": _percentiles(self.lateness),
            "answer_latency": _percentiles(self.latencies),
            "sim_s": self.sim_ns * 1e-9, "wall_s": wall_ns * 1e-9,
            "drift": ((self.sim_ns - wall_ns) / wall_ns) if wall_ns else None,
        }
