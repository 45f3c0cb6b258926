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

"""Offline evaluation of a bag: pair the reference and contraction samples, recover the
reference wave where the bag has no run record, keep the whole cycles, and compute J1/J2/J3."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sma_nodes import topics
from sma_nodes.bags.metadata import RECOVERED_METADATA
from sma_nodes.bags.reader import Bag, read_bag
from sma_nodes.core import Costs, SquareWave, Step, compute_costs, reference_from_dict
from sma_nodes.core.bench import SCORES
from sma_nodes.core.response import step_response
from sma_nodes.errors import BagError, SmaError


@dataclass(frozen=True)
class Evaluation:
    """Costs of a recorded run, what they were computed from, and what was inferred."""

    costs: Costs
    samples: int
    sim_time_s: float
    config: dict | None
    reference: dict
    inferred: dict
    response: dict | None = None  # step-response metrics (core.response) of the scored samples


def _switch_samples(r: np.ndarray) -> tuple[np.ndarray, float]:
    """Indices of the samples at which a square wave or step switches (the last sample
    before each change, and the first and last samples), and its amplitude."""
    levels = np.unique(r)
    high = levels[levels != 0.0]
    if len(high) != 1 or r[0] != 0.0:
        raise BagError("not a square wave or step from 0 to one amplitude (it takes "
                       f"{len(levels)} value(s), r[0] = {r[0]!r})")
    changes = np.flatnonzero(np.diff(r) != 0.0)
    if changes[0] != 0:
        raise BagError("it does not rise right after its first sample (t = 0): is the start "
                       "of the run missing?")
    return np.concatenate([changes, [len(r) - 1]]), float(high[0])


def _shortest(estimate: float, fits) -> float | None:
    """``estimate`` with the fewest significant digits for which ``fits(value)`` holds."""
    for digits in range(1, 18):
        value = float(f"{estimate:.{digits}g}")
        if fits(value):
            return value
    return None


def _fit_wave(t_rel: np.ndarray, switches: np.ndarray, q: float,
              tolerance: float | None) -> tuple:
    """The square wave (or step) whose switch times are those of the ``switches`` samples,
    its frequency (duration) given with the fewest digits that reproduce them to within
    ``tolerance`` ns (None: the scatter of the switch stamps about a straight line).
    Returns (reference, tolerance used)."""
    times = t_rel[switches].astype(float)
    changes = len(switches) - 1
    if changes == 1:  # a step: one rise, no fall; it lasts until the last sample
        if tolerance is None:
            tolerance = 0.5 * float(np.median(np.diff(t_rel)))
        duration = _shortest(times[-1] * 1e-9,
                             lambda d: abs(round(d * 1e9) - times[-1]) <= tolerance)
        return Step(duration=duration or times[-1] * 1e-9, amplitude=q), tolerance
    if changes % 2:
        raise BagError(f"{changes} level changes: not a whole number of square-wave cycles "
                       "(is the bag complete?)")
    index = np.arange(len(times))
    slope, intercept = np.polyfit(index, times, 1)
    if tolerance is None:
        tolerance = 2.0 * float(np.abs(times - (intercept + slope * index)).max()) + 1000.0
    cycles = changes // 2
    frequency = _shortest(0.5e9 / slope, lambda f: np.abs(SquareWave(
        frequency=f, cycles=cycles, amplitude=q).switch_times_ns() - times).max() <= tolerance)
    if frequency is None:
        raise BagError(f"its switch times are not those of a square wave (nearest: "
                       f"{0.5e9 / slope:.6g} Hz, {cycles} cycles)")
    return SquareWave(frequency=frequency, cycles=cycles, amplitude=q), tolerance


def _recover_wave(t_rel: np.ndarray, r: np.ndarray, grid: bool) -> tuple:
    """(switch samples, recovered reference, tolerance, whether the switch samples sit exactly
    on the switch times). On a grid they do when the rig's scheme lands on every switch time,
    as ours do; a fixed-step rig's grid may miss them by up to a step."""
    switches, q = _switch_samples(r)
    if not grid:
        return (switches, *_fit_wave(t_rel, switches, q, None), False)
    try:
        return (switches, *_fit_wave(t_rel, switches, q, 0.0), True)
    except BagError:
        step = float(np.median(np.diff(t_rel)))  # a fixed-step grid: within a step before
        return (switches, *_fit_wave(t_rel, switches, q, step), False)


def _whole_cycles(bag: Bag, topic: str, t_ref, r, t_y, y, what: str) -> tuple:
    """A run cut short (``what``: a recovered bag, a stopped run): its samples up to the end of
    the last whole square-wave cycle (the sample before the next rise, or the bag's last sample
    if its low half lasted as long as the high half), and what that is. A step cannot be cut."""
    changes = np.flatnonzero(np.diff(r) != 0.0)  # the last sample before each level change
    m = len(changes)  # rises at changes[0], [2], ...; cycle k (1-based) ends at changes[2k]
    if m < 2 or len(np.unique(r)) != 2:
        raise BagError(f"{bag.path}: {what}: its {topic} holds no whole square-wave cycle "
                       f"({len(r)} samples): nothing to score")
    cycles, end = (m - 1) // 2, None
    if m % 2 == 0:  # cut (or ended) in a low half: whole if it lasted as long as the high one
        high = t_ref[changes[-1]] - t_ref[changes[-2]]
        if t_ref[-1] - t_ref[changes[-1]] >= high - 0.5 * float(np.median(np.diff(t_ref))):
            cycles, end = m // 2, len(r)
    if cycles == 0:
        raise BagError(f"{bag.path}: {what}: its {topic} ends in its first cycle "
                       f"({len(r)} samples): nothing to score")
    if end is None:
        end = int(changes[2 * cycles]) + 1
    return (t_ref[:end], r[:end], t_y[:end], y[:end],
            f"{what}: its {cycles} whole cycle(s), the first {end} of {len(r)} samples")


def _cut_short(bag: Bag, record: dict | None, t_ref: np.ndarray) -> str | None:
    """Why the bag's run may end before its reference does: a recovered bag (its recorder
    died), or a run stopped early (SIGINT/SIGTERM to the runner or the recorder, the bag
    finished): its run record's square wave lasts longer than the recorded reference."""
    if RECOVERED_METADATA in bag.metadata:
        return "a recovered bag"
    if record is None or "reference" not in record:
        return None
    try:
        reference = reference_from_dict(record["reference"])
    except (KeyError, TypeError, SmaError):
        return None  # refused below, with the record's own error
    recorded = t_ref[-1] - t_ref[0]
    half_step = 0.5 * float(np.median(np.diff(t_ref))) if len(t_ref) > 1 else 0.0
    if isinstance(reference, SquareWave) and recorded < reference.duration_ns - half_step:
        return f"a run stopped at t = {recorded * 1e-9:.3f} s"
    return None


def _recorded_score(record: dict | None) -> str:
    """The run record's ``score`` (``wire`` if it has none: a perfect bench's record)."""
    sensors = ((record or {}).get("bench") or {}).get("sensors") or {}
    return sensors.get("score", "wire")


def _has(bag: Bag, key: str, namespace: str | None) -> bool:
    if namespace is not None:
        channel = bag.channels.get(topics.resolve(namespace, key))
        return channel is not None and channel.count() > 0
    return any(topics.matches(t, key) and c.count() for t, c in bag.channels.items())


def evaluate_bag(path: str | Path, namespace: str | None = None,
                 reference_topic: str | None = None, contraction_topic: str | None = None,
                 frequency: float | None = None, cycles: int | None = None,
                 amplitude: float | None = None, score: str | None = None) -> Evaluation:
    """J1, J2, J3 of a recorded run, from the bag alone - any rig's bag.

    Topics are found under any namespace (or the given one). The reference is, in this order,
    the given frequency/cycles/amplitude (overriding or filling in), the run record
    ``sma_nodes.run``, or the square wave recovered from the recorded ``reference``; whichever it
    is, it is checked against the recorded reference. Bags stamped on the step grid (the
    ``reference`` and ``contraction`` log times equal: sim time) are scored exactly; bags
    stamped at receipt (jitter, an epoch offset, no /clock) pair the k-th message of each topic
    and are scored on the reference's stamps from its first one, re-timed piecewise linearly so
    that each switch sample falls on its switch time.

    The contraction scored is the wire's true one (``wire/contraction``) when the bag has it,
    unless ``score`` (else the run record's ``score``) is ``measured``: then what the sensor
    gave (``contraction``); a bag without ``wire/contraction`` is scored on ``contraction``."""
    bag = read_bag(path)
    record = bag.run_record()
    if RECOVERED_METADATA in bag.metadata and not any(c.count() for c in bag.channels.values()):
        raise BagError(f"{bag.path}: the recovered bag holds no message (its recorder died "
                       "before it completed a chunk): nothing to score")
    target = bag.find(topics.REFERENCE, namespace, reference_topic)
    if score is None:
        score = _recorded_score(record)
    if score not in SCORES:
        raise BagError(f"score = {score!r}: must be one of {list(SCORES)}")
    key = topics.CONTRACTION
    if contraction_topic is None and score == "wire" and _has(bag, topics.WIRE_CONTRACTION,
                                                              namespace):
        key = topics.WIRE_CONTRACTION
    measured = bag.find(key, namespace, contraction_topic)
    t_ref, r = target.times(), target.values()
    t_y, y = measured.times(), measured.values()
    if not len(t_ref) or not len(t_y):
        raise BagError(f"{bag.path}: {target.topic} or {measured.topic} has no messages")
    cut = _cut_short(bag, record, t_ref)
    if cut:  # the stop (or the torn chunk) may have cut a step's messages: its pair is missing
        t_ref, r, t_y, y = (a[:min(len(t_ref), len(t_y))] for a in (t_ref, r, t_y, y))
    if len(t_ref) != len(t_y):
        raise BagError(f"{bag.path}: {len(t_ref)} {target.topic} but {len(t_y)} "
                       f"{measured.topic} messages: the k-th messages cannot be paired")
    grid = bool((t_ref == t_y).all())
    partial = None
    if cut:
        t_ref, r, t_y, y, partial = _whole_cycles(bag, target.topic, t_ref, r, t_y, y, cut)
    t_rel = t_ref - t_ref[0]
    if (np.diff(t_rel) <= 0).any():
        raise BagError(f"{bag.path}: {target.topic} log times are not increasing")
    try:
        switches, recovered, tolerance, exact = _recover_wave(t_rel, r, grid)
    except BagError as error:
        raise BagError(f"{bag.path}: the recorded {target.topic}: {error}") from None
    q = recovered.amplitude
    source = "recovered from the recorded reference"
    reference = recovered
    if record is not None and "reference" in record:
        try:
            reference, source = reference_from_dict(record["reference"]), "run record"
        except (KeyError, TypeError, SmaError) as error:
            raise BagError(f"{bag.path}: the run record's reference {record['reference']!r} "
                           f"is not one ({error})") from None
        if partial is not None and isinstance(reference, SquareWave):
            partial = f"{partial} (the run record's run had {reference.cycles})"
            reference = replace(reference, cycles=recovered.cycles)
    given = {k: v for k, v in (("frequency", frequency), ("cycles", cycles),
                               ("amplitude", amplitude)) if v is not None}
    if given:
        base = reference.describe()
        if base["kind"] != "square":
            base = recovered.describe() if isinstance(recovered, SquareWave) else {
                "kind": "square", "frequency": 1.0, "cycles": 1, "amplitude": q}
        reference = reference_from_dict({**base, **given})
        source = f"options ({', '.join(given)}) over the {source}"
    expected = reference.switch_times_ns()
    if (isinstance(reference, SquareWave) and len(expected) != len(switches)) or (
            np.abs(expected[-1] - t_rel[switches[-1]]) > tolerance):
        raise BagError(f"{bag.path}: the reference ({source}: {reference.describe()}) does "
                       f"not match the recorded one ({recovered.describe()}): is the bag "
                       "complete, and the record right?")
    if isinstance(reference, SquareWave) and (
            np.abs(expected - t_rel[switches]).max() > tolerance or reference.amplitude != q):
        raise BagError(f"{bag.path}: the reference ({source}: {reference.describe()}) "
                       f"does not match the recorded one ({recovered.describe()})")
    if exact:
        t_ns = t_rel
    else:
        anchors = switches if isinstance(reference, SquareWave) else switches[[0, -1]]
        marks = expected if isinstance(reference, SquareWave) else expected[[0, -1]]
        t_ns = np.rint(np.interp(t_rel, t_rel[anchors], marks)).astype(np.int64)
        if (np.diff(t_ns) <= 0).any():
            raise BagError(f"{bag.path}: the receipt stamps are too coarse to score")
    if grid and record is not None and "reference" in record:
        wanted = reference.values(t_ns)
        if not np.array_equal(wanted, r):
            first = int(np.flatnonzero(wanted != r)[0])
            raise BagError(f"{bag.path}: the recorded reference differs from the run record's "
                           f"at sample {first} (t = {t_ns[first] * 1e-9:.6f} s)")
    response = step_response(t_ns, r, y)
    costs = compute_costs(reference, t_ns, r, y).with_response(response)
    clock = [c for t, c in bag.channels.items() if t.rstrip("/").split("/")[-1] == "clock"
             and c.count()]
    inferred = {
        "topics": {"reference": target.topic, "contraction": measured.topic,
                   "clock": clock[0].topic if len(clock) == 1 else None},
        "samples": len(t_ns), "storage": bag.storage, "files": len(bag.files),
        "stamping": "grid" if grid else "receipt",
        "pairing": "equal log times" if grid else "k-th message of each topic",
        "time_origin_ns": int(t_ref[0]),
        "reference_source": source,
        "recovered_reference": recovered.describe(),
        "run_record": record is not None,
        "switch_samples": "on the switch times" if exact else "re-timed onto the switch times",
    }
    if key == topics.WIRE_CONTRACTION:
        inferred["scored"] = "the wire's true contraction"
    elif score == "measured":
        inferred["scored"] = "the measured contraction"
    if partial is not None:
        inferred["partial"] = partial
    if not exact:
        inferred["scored_on"] = (f"{target.topic} log times from the first, re-timed "
                                 "piecewise linearly onto the switch times")
        inferred["switch_time_tolerance_ns"] = float(tolerance)
    return Evaluation(costs, len(t_ns), float(t_ns[-1]) * 1e-9, record, reference.describe(),
                      inferred, response)
