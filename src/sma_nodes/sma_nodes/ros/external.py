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

"""Foreign controllers in the rig (``--controller external``): the lockstep contract, checked.

A controller is a contract, not an import. The rig starts the plant and the reference under a
namespace NS and waits for a node - written in any language - that subscribes ``NS/contraction``
(and normally ``NS/reference``, and ``NS/clock`` if it wants the sample times) and publishes
``NS/current``: ``std_msgs/msg/Float64``, reliable, keep-all, volatile (``topics.DATA_QOS``).
Sample k is the k-th ``contraction``, paired with the k-th ``reference`` and the k-th clock
tick; its answer is the k-th ``current``, exactly one. Nothing else is asked of the node: no
status topic, no project services; its parameters are tuned through the standard parameter
services, and a fresh state per run is its own business (the rig's sample 0 is at t = 0).

The rig checks the contract as the run goes, from what arrives at it (``AnswerMonitor``): every
answer finite; no sample left unanswered for ``timeout``; never more answers than samples. A
duplicate cannot be told from the next sample's answer by its value (both are plain Float64s,
and the plant takes the duplicate as the next sample's answer, so the run ends one answer early)
- but the count tells: a controller that answers every sample it gets sends one answer more
than there were samples, and that answer arrives within a few answer latencies of the last
sample. The rig waits that long after the run (``settle_s``) and counts, so the detection needs
no clock. To name the sample, it uses the middleware's send stamps: the first answer j sent
before sample j was (an answer cannot precede its sample) follows the sample answered twice.
A controller pre-empted between its two sends can make the stamps name a later sample, so the
name is narrowed to the latest answer at or before j that repeats its predecessor's value bit
for bit (a duplicate is the same message). (Across machines with unsynchronised clocks only
that name can be off, not the detection.)
Any violation ends the run with ``ContractViolation`` (one line); what was measured - the
node's name, its answer latency (p50/p99/max, arrival at the rig of the k-th contraction to
that of the k-th current) and the violations - is returned with the run and stored in the bag
as the metadata record ``sma_nodes.controller``. The same is on ``/diagnostics`` while the rig
runs (the foreign node need publish none itself): a DiagnosticStatus named after the foreign
node, published by the rig's monitor about 1 Hz and at every violation and run's end.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from array import array
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.validate_namespace import validate_namespace
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.bags.evaluate import evaluate_bag
from sma_nodes.core import RunConfig, RunResult
from sma_nodes.core.space import SearchSpace
from sma_nodes.errors import ParameterError, PeerTimeout, SmaError
from sma_nodes.nodes.base import (
    DATA_QOS,
    DIAGNOSTICS_PERIOD_S,
    DIAGNOSTICS_QOS,
    ERROR,
    OK,
    WARN,
    diagnostic_array,
    diagnostic_status,
    float64_of,
    qualified_name,
    reads_of,
)
from sma_nodes.ros.rig import Rig, RigClient

EXTERNAL = "external"  # the --controller name of a foreign controller node
CONTROLLER_RECORD = "sma_nodes.controller"  # the bag's metadata record of the contract check
DEFAULT_NAMESPACE = topics.FOREIGN_NAMESPACE
SETTLE_MIN_S = 0.05  # least wait for a late duplicate after the last sample
LAST_STATUS_S = 2.0  # the monitor's close waits at most this long for its last status's acks
PARAMETER_SERVICES_WAIT_S = 3.0  # a run reads the node's parameters if it offers them by then
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's name of an endpoint whose node is not known yet


class ContractViolation(SmaError):
    """The foreign controller broke the lockstep contract, or never appeared."""


def check_namespace(namespace: str) -> str:
    """An absolute ROS namespace (``/rig1``), or ParameterError."""
    try:
        if not namespace.startswith("/"):
            raise ValueError
        validate_namespace(namespace)
    except Exception:  # rclpy's InvalidNamespaceException, or the check above
        raise ParameterError("namespace", namespace, "must be an absolute ROS namespace, "
                             "e.g. /rig1") from None
    return namespace.rstrip("/") or "/"


# ---------------------------------------------------------------- discovery

@dataclass(frozen=True)
class ForeignController:
    """The node found to speak the contract: its name and the rig topics it subscribes."""

    name: str
    subscribes: frozenset[str]


def _check_endpoint(info, topic: str, side: str) -> None:
    """Type and QoS the contract fixes (history is not visible across the graph)."""
    name = qualified_name(info)
    if info.topic_type != topics.FLOAT64:
        raise ContractViolation(f"{name} {side} {topic} as {info.topic_type}: the contract "
                                f"needs {topics.FLOAT64}")
    qos = info.qos_profile
    if qos.reliability != ReliabilityPolicy.RELIABLE:
        raise ContractViolation(f"{name} {side} {topic} {qos.reliability.name.lower()}: the "
                                "contract needs reliable (a lost sample stalls the lockstep)")
    if qos.durability != DurabilityPolicy.VOLATILE:
        raise ContractViolation(f"{name} {side} {topic} {qos.durability.name.lower()}: the "
                                "contract needs volatile (old samples must not reach a new run)")


def find_controller(node: Node, namespace: str, clock_topic: str) -> ForeignController | None:
    """The node that publishes ``NS/current`` and subscribes ``NS/contraction``, as the graph
    seen from ``node`` knows it; None if there is none yet. ContractViolation if several nodes
    qualify, or if the one found uses another message type or QoS than the contract's."""
    current = topics.resolve(namespace, topics.CURRENT)
    publishers = node.get_publishers_info_by_topic(current)
    if not publishers or any(i.node_name == UNKNOWN_NODE for i in publishers):
        return None  # an endpoint seen before its node's name: the graph is still settling
    inputs = {topics.CONTRACTION: topics.resolve(namespace, topics.CONTRACTION),
              topics.REFERENCE: topics.resolve(namespace, topics.REFERENCE),
              "clock": clock_topic}
    subscriptions = {key: node.get_subscriptions_info_by_topic(topic)
                     for key, topic in inputs.items()}
    if any(i.node_name == UNKNOWN_NODE for infos in subscriptions.values() for i in infos):
        return None
    listening = {qualified_name(i) for i in subscriptions[topics.CONTRACTION]}
    names = sorted({qualified_name(i) for i in publishers} & listening)
    if not names:
        return None
    if len(names) > 1:
        raise ContractViolation(f"several nodes publish {current} and subscribe "
                                f"{inputs[topics.CONTRACTION]} ({', '.join(names)}): one "
                                "controller per rig")
    name = names[0]
    for info in publishers:
        if qualified_name(info) == name:
            _check_endpoint(info, current, "publishes")
    subscribes = set()
    for key, infos in subscriptions.items():
        for info in infos:
            if qualified_name(info) == name:
                subscribes.add(key)
                if key != "clock":
                    _check_endpoint(info, inputs[key], "subscribes")
    return ForeignController(name, frozenset(subscribes))


# ---------------------------------------------------------------- the contract check

class AnswerMonitor(Node):
    """Counts the samples (``contraction``) and answers (``current``) that arrive at the rig,
    with the middleware's stamps of each: when its sender published it (``source_timestamp``)
    and when the rig received it (``received_timestamp``); 32 bytes a sample.

    It spins its own executor in a thread of the rig: the events executor that runs the rig's
    client and recorder passes no message info to callbacks.

    It also publishes the foreign node's DiagnosticStatus (``diagnosis``): the node publishes
    none of ours, so the rig reports what it checks of it, under the node's name.
    """

    def __init__(self, namespace: str, context, limits: tuple[float, float]) -> None:
        super().__init__("contract_monitor", namespace=namespace, context=context)
        self.limits = limits
        self.create_subscription(Float64, topics.CONTRACTION, self.on_sample, DATA_QOS, raw=True)
        self.create_subscription(Float64, topics.CURRENT, self.on_answer, DATA_QOS, raw=True)
        self.subject: str | None = None  # the foreign node's name, once found
        self.violations: list[str] = []  # the run's (the client's list)
        self.latency_s: dict | None = None  # the last run's percentiles, once it is over
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                     DIAGNOSTICS_QOS)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.reset()
        self.spinner = SingleThreadedExecutor(context=context)
        self.spinner.add_node(self)
        self.running = True
        self.thread = threading.Thread(target=self._spin, name="contract_monitor", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self.running:
            self.spinner.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.running = False
        self.thread.join()
        self.spinner.shutdown()
        # its last status (a violation's ERROR, published as the run ended) reaches every
        # matched subscriber before the writer goes: a sample not yet acknowledged is never
        # repaired once its writer is destroyed (RigNode.deliver; seen under load: a /diagnostics
        # subscriber that never got the ERROR)
        self.diagnostics_pub.wait_for_all_acked(Duration(seconds=LAST_STATUS_S))
        self.destroy_node()

    def reset(self) -> None:
        self.sample_sent, self.sample_received = array("q"), array("q")
        self.answer_sent, self.answer_received = array("q"), array("q")
        self.answer_value = array("d")
        self.last_sample = time.monotonic_ns()  # steady time of the latest sample's arrival
        self.first_bad: tuple[int, float] | None = None  # (sample, value) of a non-finite answer
        self.clamped = 0  # answers outside the current limits (the plant clamps them)
        self.latency_s = None

    @property
    def samples(self) -> int:
        return len(self.sample_sent)

    @property
    def answers(self) -> int:
        return len(self.answer_sent)

    def on_sample(self, _raw: bytes, info: dict) -> None:
        self.last_sample = time.monotonic_ns()
        self.sample_sent.append(info["source_timestamp"])
        self.sample_received.append(info["received_timestamp"])

    def on_answer(self, raw: bytes, info: dict) -> None:
        value = float64_of(raw)
        if not math.isfinite(value):
            if self.first_bad is None:
                self.first_bad = (self.answers, value)
        elif not self.limits[0] <= value <= self.limits[1]:
            self.clamped += 1
        self.answer_value.append(value)
        self.answer_sent.append(info["source_timestamp"])
        self.answer_received.append(info["received_timestamp"])

    def diagnosis(self) -> DiagnosticStatus:
        """The foreign node's status: ERROR once it broke the contract, WARN if the plant
        clamped answers of it, else OK; the samples and answers counted, the violations, the
        answer latency once a run is over (percentiles are not computed while it goes)."""
        clamped = (f"{self.clamped} answers outside [{self.limits[0]:g}, {self.limits[1]:g}] A "
                   "(clamped by the plant)") if self.clamped else None
        if self.violations:
            level, message = ERROR, self.violations[-1]
        else:
            level = WARN if clamped else OK
            message = "; ".join(filter(None, (f"contract kept: {self.answers} answers to "
                                              f"{self.samples} samples", clamped)))
        latency = self.latency_s or {}
        return diagnostic_status(self.subject, self.get_namespace(), level, message, {
            "checked by": self.get_fully_qualified_name(), "samples": self.samples,
            "answers": self.answers, "clamped answers": self.clamped,
            "violations": len(self.violations),
            "violation": self.violations[-1] if self.violations else None,
            **{f"answer latency {part} (ms)": latency[part] * 1e3 for part in latency}})

    def publish_diagnostics(self) -> None:
        if self.subject is not None and self.context.ok():
            self.diagnostics_pub.publish(diagnostic_array(self, [self.diagnosis()]))

    def _pairs(self, answers: array, samples: array) -> tuple[np.ndarray, np.ndarray]:
        n = min(len(answers), len(samples))  # copies: the monitor's thread may append
        return (np.array(answers, dtype=np.int64)[:n], np.array(samples, dtype=np.int64)[:n])

    def latencies(self) -> np.ndarray:
        """Seconds from the arrival of the k-th contraction at the rig to that of the k-th
        current (both stamped by the rig's middleware: one clock, the rig's)."""
        answers, samples = self._pairs(self.answer_received, self.sample_received)
        return (answers - samples) * 1e-9

    def first_unprompted(self) -> int:
        """The duplicate answer: the first answer j that was sent before sample j was (by the
        senders' stamps), or the first answer without a sample (the controller had then sent
        more answers than it had been sent samples); narrowed to the latest answer at or
        before j that repeats the previous answer's value bit for bit, if there is one."""
        answers, samples = self._pairs(self.answer_sent, self.sample_sent)
        early = np.flatnonzero(answers < samples)
        j = int(early[0]) if len(early) else min(self.samples, self.answers)
        bits = np.array(self.answer_value, dtype=np.float64)[:j + 1].view(np.int64)
        repeats = np.flatnonzero(bits[1:] == bits[:-1]) + 1
        return int(repeats[-1]) if len(repeats) else j


@dataclass
class ExternalRunResult(RunResult):
    """A run with a foreign controller, and what the rig measured of the controller."""

    controller: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {**super().summary(), "controller": self.controller}


class ExternalClient(RigClient):
    """The rig's client for a foreign controller: finds it, sets its parameters through the
    standard parameter services, runs the lockstep run and checks the contract."""

    def __init__(self, rig: ExternalRig) -> None:
        super().__init__(rig)
        self.monitor = AnswerMonitor(rig.namespace, rig.context,
                                     (rig.config.limits.low, rig.config.limits.high))
        self.services[("plant", "stop")] = self.node.create_client(Trigger, "plant/stop")
        self.grid_ns = rig.config.scheme.grid(rig.config.reference)[0]
        self.controller: ForeignController | None = None
        self.controller_parameters: AsyncParameterClient | None = None
        self.values: dict[str, float] | None = None  # its doubles (None: no parameter services)
        self.doubles: list[str] | None = None  # the names of its doubles, once asked
        self.violations: list[str] = []
        self.report: dict = {}

    # -- the node and its parameters

    def find(self) -> ForeignController:
        """Wait (``timeout``) for the node that speaks the contract under the namespace."""
        namespace, timeout = self.rig.namespace, self.rig.timeout
        what = (f"a node that publishes {topics.resolve(namespace, topics.CURRENT)} and "
                f"subscribes {topics.resolve(namespace, topics.CONTRACTION)} "
                f"({topics.FLOAT64})")
        found: list[ForeignController | None] = [None]

        def appeared() -> bool:
            found[0] = find_controller(self.node, namespace, self.rig.clock_topic)
            return found[0] is not None

        try:
            self.spin(appeared, what, timeout)
        except PeerTimeout:
            raise ContractViolation(f"no controller appeared within {timeout:g} s: waited for "
                                    f"{what}") from None
        if self.controller is None or found[0].name != self.controller.name:
            self.controller_parameters = AsyncParameterClient(self.node, found[0].name)
            self.doubles = None
        self.controller = found[0]
        self.monitor.subject = self.controller.name
        return self.controller

    def _parameter_call(self, method, *args, what: str):
        client = self.controller_parameters
        self.spin(client.services_are_ready, f"the parameter services of "
                  f"{self.controller.name}", self.rig.timeout)
        return self.await_answer(method(client, *args), f"{self.controller.name} to answer "
                                 f"{what}", self.rig.timeout)

    def has_parameter_services(self) -> bool:
        """Whether the node offers the standard parameter services (a node without them, e.g.
        on a microcontroller, runs all the same; only tuning needs them)."""
        try:
            self.spin(self.controller_parameters.services_are_ready, "parameter services",
                      min(PARAMETER_SERVICES_WAIT_S, self.rig.timeout))
        except PeerTimeout:
            return False
        return True

    def declared(self) -> dict:
        """Name -> ParameterDescriptor of every parameter the node declares."""
        names = list(self._parameter_call(AsyncParameterClient.list_parameters,
                                          what="list_parameters").result.names)
        descriptors = self._parameter_call(AsyncParameterClient.describe_parameters, names,
                                           what="describe_parameters").descriptors
        return {d.name: d for d in descriptors}

    def read_values(self) -> dict[str, float]:
        """The node's double parameters now (what this run uses). Which parameters it declares
        is asked once per node (two calls fewer a run); their values at every run."""
        if self.doubles is None:
            self.doubles = [n for n, d in self.declared().items()
                            if d.type == ParameterType.PARAMETER_DOUBLE]
        values = self._parameter_call(AsyncParameterClient.get_parameters, self.doubles,
                                      what="get_parameters").values
        return {n: parameter_value_to_python(v) for n, v in zip(self.doubles, values)}

    def set_values(self, values: Mapping[str, float]) -> None:
        parameters = [Parameter(n, value=float(v)) for n, v in values.items()]
        results = self._parameter_call(AsyncParameterClient.set_parameters, parameters,
                                       what="set_parameters").results
        for (name, value), result in zip(values.items(), results):
            if not result.successful:
                raise SmaError(f"{self.controller.name} refused {name} = {value!r}: "
                               f"{result.reason}")

    # -- a run (hooks of RigClient.run)

    def run(self, parameters: Mapping[str, float], bag) -> ExternalRunResult:
        for name in ("reference", "plant"):  # (our nodes up first: the wait is for the user's)
            self.call(name, "reset")
        self.find()
        if parameters:
            self.set_values(parameters)
        self.values = self.read_values() if self.has_parameter_services() else None
        self.violations = self.monitor.violations = []
        result = super().run(parameters, bag)
        return ExternalRunResult(result.costs, result.steps, result.sim_time_s,
                                 result.wall_time_s, result.trajectory, result.response,
                                 controller=dict(self.report))

    def describe(self, _parameters) -> dict:
        record = self.rig.config.describe()
        record["controller"] = {"name": EXTERNAL, "node": self.controller.name,
                                "parameters": self.values}
        return record

    def prepare(self, _parameters) -> None:
        self.monitor.reset()

    def peers(self) -> dict:
        """What plant and reference must see before the run (every endpoint of the foreign
        node, as far as the graph shows it, and the rig's recorder and monitor)."""
        subscribes = self.controller.subscribes
        clock = len(self.node.get_subscriptions_info_by_topic(self.rig.clock_topic))
        return {"plant": ({topics.CONTRACTION: 3, topics.TEMPERATURE: 1, "clock": clock},
                          {topics.CURRENT: 1}),
                "reference": ({topics.REFERENCE: 1 + (topics.REFERENCE in subscribes)},
                              {"clock": 1})}

    def connected(self) -> bool:
        return super().connected() and all(
            s.get_publisher_count() >= 1 for s in self.monitor.subscriptions)

    def other_readers(self) -> list[dict]:
        """Also the monitor and the foreign controller (its readers as this node's graph shows
        them): plant and reference must have matched each before step 0. (The other way, the
        foreign controller's ``current`` writer, only the readers' side can be checked: the
        counts of ``peers``.)"""
        topics_in = [topics.resolve(self.rig.namespace, name)
                     for name in (topics.CONTRACTION, topics.REFERENCE)] + [self.rig.clock_topic]
        # those a volatile writer can match (a transient-local reader it never matches)
        foreign = Counter(topic for topic in topics_in
                          for info in self.node.get_subscriptions_info_by_topic(topic)
                          if qualified_name(info) == self.controller.name
                          and info.qos_profile.durability == DurabilityPolicy.VOLATILE)
        return [*super().other_readers(),
                {"node": self.monitor.get_fully_qualified_name(), "reads": reads_of(self.monitor)},
                {"node": self.controller.name, "reads": dict(foreign)}]

    def sample_time(self, k: int) -> str:
        if 0 <= k < len(self.grid_ns):
            return f"sample {k} (t = {self.grid_ns[k] * 1e-9:.3f} s)"
        return "sample 0 (before it was sent)" if k < 0 else f"sample {k}"

    def violate(self, message: str) -> None:
        self.violations.append(message)
        self.monitor.publish_diagnostics()
        with contextlib.suppress(SmaError):  # leave the plant idle, not waiting for an answer
            self.call("plant", "stop")
        raise ContractViolation(message)

    def check_answers(self, total: int) -> None:
        """Violations visible now: a non-finite answer, more answers than the run has samples."""
        monitor, name = self.monitor, self.controller.name
        if monitor.first_bad is not None:
            k, value = monitor.first_bad
            self.violate(f"{name} answered {self.sample_time(k)} with {value!r}: a current "
                         "must be a finite number of A")
        if monitor.answers > max(total, monitor.samples):
            self.violate(self.duplicate())

    def duplicate(self) -> str:
        monitor = self.monitor
        k = monitor.first_unprompted() - 1
        return (f"{self.controller.name} sent {monitor.answers} answers to {monitor.samples} "
                f"samples: a sample was answered twice (the plant takes the second answer as "
                f"the next sample's); the answers first outnumbered the samples at "
                f"{self.sample_time(k)}")

    def settle_s(self) -> float:
        """How long a late duplicate may take after the last sample: a multiple of the
        controller's latency, at least SETTLE_MIN_S, at most ``timeout``."""
        latencies = self.monitor.latencies()
        spread = (max(20.0 * float(np.percentile(latencies, 99)), 2.0 * float(latencies.max()))
                  if len(latencies) else 0.0)
        return min(self.rig.timeout, max(SETTLE_MIN_S, spread))

    def wait_for_end(self) -> None:
        total, monitor, timeout = len(self.grid_ns), self.monitor, self.rig.timeout
        recorder, started = self.recorder, time.monotonic_ns()
        # a violation is one line: the bag's "written" note would be a second one
        recorder.get_logger().set_level(LoggingSeverity.WARN)
        try:
            def finished() -> bool:
                self.check_answers(total)
                state = self.status.get("plant", {}).get("state")
                last = monitor.last_sample if monitor.samples else started
                waited = (time.monotonic_ns() - last) * 1e-9
                if state == "failed" or (monitor.answers < monitor.samples and waited > timeout):
                    self.violate(f"{self.controller.name} did not answer "
                                 f"{self.sample_time(monitor.answers)} within {timeout:g} s")
                if monitor.answers >= monitor.samples and waited > timeout and state != "done":
                    raise PeerTimeout(f"the plant sent no sample for {timeout:g} s after "
                                      f"{monitor.samples} samples: is it stuck?")
                extra = recorder.counts[topics.CURRENT] - total
                return (state == "done" and monitor.samples == total
                        and monitor.answers >= total and recorder.pending() == max(0, extra)
                        and all(recorder.counts[k] >= total for k in topics.RECORDED))

            self.spin_to_end(finished)
            settle = self.settle_s()
            until = monitor.last_sample + int(settle * 1e9)

            def settled() -> bool:
                self.check_answers(total)
                return time.monotonic_ns() >= until

            self.spin(settled, "late answers", timeout=settle + timeout)
        finally:
            self.report = self.contract_report()
            recorder.writer.add_metadata(CONTROLLER_RECORD, {"report": json.dumps(self.report)})
            self.monitor.latency_s = self.report["latency_s"]
            self.monitor.publish_diagnostics()

    def contract_report(self) -> dict:
        monitor = self.monitor
        latencies = monitor.latencies()
        return {"name": EXTERNAL, "node": self.controller.name,
                "subscribes": sorted(self.controller.subscribes), "parameters": self.values,
                "samples": monitor.samples, "answers": monitor.answers,
                "latency_s": ({"p50": float(np.percentile(latencies, 50)),
                               "p99": float(np.percentile(latencies, 99)),
                               "max": float(latencies.max())} if len(latencies) else None),
                "clamped": monitor.clamped, "violations": list(self.violations)}

    def destroy(self) -> None:
        self.monitor.close()
        super().destroy()


class ExternalRig(Rig):
    """Plant and reference under ``namespace`` (started, or attached with ``spawn=False``),
    driven in lockstep by a foreign controller node found there."""

    nodes = ("plant", "reference")

    def __init__(self, config: RunConfig, namespace: str = DEFAULT_NAMESPACE,
                 **options) -> None:
        super().__init__(config, namespace=check_namespace(namespace), **options)

    def make_client(self) -> ExternalClient:
        return ExternalClient(self)

    def run(self, parameters: Mapping[str, float] | None = None,
            bag: str | Path | None = None) -> ExternalRunResult:
        """One lockstep run with the controller's parameters set to ``parameters`` (names it
        declares) first; recorded to ``bag`` if given. ContractViolation if it breaks the
        contract."""
        return self.client.run(dict(parameters or {}), bag)

    def check_tunable(self, space: SearchSpace) -> None:
        """Every dimension of ``space`` must be a writable double parameter of the controller,
        and its bounds inside the range the node declares for it."""
        client = self.client
        node = client.find().name
        declared = client.declared()
        for d in space.dimensions:
            descriptor = declared.get(d.name)
            if descriptor is None:
                doubles = sorted(n for n, x in declared.items()
                                 if x.type == ParameterType.PARAMETER_DOUBLE)
                raise ParameterError("--tune", d.name, f"{node} declares no such parameter "
                                     f"(its doubles: {', '.join(doubles) or 'none'})")
            if descriptor.type != ParameterType.PARAMETER_DOUBLE:
                kind = Parameter.Type(descriptor.type).name.lower()
                raise ParameterError("--tune", d.name, f"{node} declares it as {kind}, "
                                     "not a double")
            if descriptor.read_only:
                raise ParameterError("--tune", d.name, f"{node} declares it read-only")
            for allowed in descriptor.floating_point_range:
                if d.low < allowed.from_value or d.high > allowed.to_value:
                    raise ParameterError("--tune", f"{d.name}:{d.low:g}:{d.high:g}",
                                         f"{node} allows {d.name} in [{allowed.from_value:g}, "
                                         f"{allowed.to_value:g}] only")


class ExternalCost:
    """x -> cost of a run of the foreign controller with the parameters of ``space`` set to x,
    recorded to a bag and scored from the bag: the evaluation of ``optimise --controller
    external``. Keeps the best evaluation's costs."""

    def __init__(self, rig: ExternalRig, space: SearchSpace, cost: str,
                 bag_dir: str | Path, report=lambda text: None) -> None:
        self.rig, self.space, self.cost = rig, space, cost
        self.bag_dir = Path(bag_dir)
        self.report = report
        self.count = 0
        self.best: tuple | None = None  # cost, parameters, Costs, the controller's report

    def __call__(self, x: np.ndarray) -> float:

        self.count += 1
        parameters = dict(zip(self.space.names, (float(v) for v in x)))
        bag = self.bag_dir / f"evaluation_{self.count:05d}"
        run = self.rig.run(parameters, bag=bag)
        costs = evaluate_bag(bag).costs
        value = costs.value(self.cost)
        if self.best is None or value < self.best[0]:
            self.best = (value, parameters, costs, run.controller)
        self.report(f"  evaluation {self.count}: {self.cost} = {value:.6g} at "
                    + " ".join(f"{n}={v:.6g}" for n, v in parameters.items()))
        return value


def run_external(config: RunConfig, namespace: str = DEFAULT_NAMESPACE,
                 bag: str | Path | None = None, executor: str = "events",
                 timeout: float = 10.0, spawn: bool = True,
                 live: dict | None = None) -> ExternalRunResult:
    """One run of the foreign controller under ``namespace``, with plant and reference started
    for it (or already running there: ``spawn=False``), recorded to ``bag`` if given, served
    live if ``live`` (``Rig``)."""
    with ExternalRig(config, namespace, executor=executor, timeout=timeout,
                     spawn=spawn, live=live) as rig:
        return rig.run(bag=bag)
