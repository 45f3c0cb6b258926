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

"""What every rig node shares: QoS (built from the one definition in ``topics``), parameters
declared with descriptors and validated by the core's dataclasses, a JSON status topic that
reports the node's state and its matched endpoints (the rig's internal protocol), its health on
``/diagnostics`` for people and tools (``diagnostic_msgs``, about 1 Hz and at every change of
state), the managed-node life cycle (``rclpy.lifecycle``: configure, activate, deactivate,
cleanup through the standard ``lifecycle_msgs`` services) and a ``main`` that shuts down
cleanly on SIGINT and SIGTERM with either executor."""

from __future__ import annotations

import contextlib
import inspect
import json
import os
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
)
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMessage
from std_msgs.msg import Float64, String

from sma_nodes import topics
from sma_nodes.core import kernel
from sma_nodes.core.schema import Spec
from sma_nodes.errors import ParameterError, SmaError


def qos(profile: dict) -> QoSProfile:
    """rclpy QoS from a profile of ``topics`` (the single definition)."""
    history = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}
    return QoSProfile(
        history=history[profile["history"]], depth=profile["depth"],
        reliability={"reliable": ReliabilityPolicy.RELIABLE,
                     "best_effort": ReliabilityPolicy.BEST_EFFORT}[profile["reliability"]],
        durability={"volatile": DurabilityPolicy.VOLATILE,
                    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}[profile["durability"]])


DATA_QOS = qos(topics.DATA_QOS)
STATUS_QOS = qos(topics.STATUS_QOS)
DIAGNOSTICS_QOS = qos(topics.DIAGNOSTICS_QOS)
DIAGNOSTICS_PERIOD_S = 1.0  # as diagnostic_updater's default period
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
HOLD_BACK_S = 60.0  # a data sample that cannot be sent for this long ends the node's job
DELIVER_S = 30.0  # a node that did its job waits this long at most for its last samples' acks


def float64_of(raw: bytes) -> float:
    """The value of a raw std_msgs/Float64 (rclpy's decoder for any encoding but plain CDR)."""
    try:
        return topics.float64_value(raw)
    except ValueError:
        return deserialize_message(raw, Float64).data


def clock_ns_of(raw: bytes) -> int:
    """The time in ns of a raw rosgraph_msgs/Clock (as ``float64_of``)."""
    try:
        return topics.clock_ns(raw)
    except ValueError:
        clock = deserialize_message(raw, ClockMessage).clock
        return clock.sec * 1_000_000_000 + clock.nanosec


def qualified_name(info) -> str:
    """The fully qualified name of the node of a graph endpoint (``TopicEndpointInfo``), as
    ``Node.get_fully_qualified_name()`` gives it."""
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def rig_subscriptions(node: Node) -> list:
    """A node's subscriptions on the rig's topics (not ``/parameter_events``)."""
    return [s for s in node.subscriptions if not s.topic_name.startswith("/parameter_events")]


def reads_of(node: Node) -> dict[str, int]:
    """How many subscriptions ``node`` has per rig topic, as a status's ``reads`` says it (two
    on /clock with ``use_sim_time``, whose TimeSource subscribes too)."""
    return dict(Counter(s.topic_name for s in rig_subscriptions(node)))


def descriptor_of(spec: Spec, read_only: bool | None = None) -> ParameterDescriptor:
    """The ParameterDescriptor of a run parameter: description with unit, range
    (``FloatingPointRange``/``IntegerRange``), choices, read-only."""
    description = spec.description + (f", {spec.unit}" if spec.unit else "")
    descriptor = ParameterDescriptor(
        description=description, read_only=spec.read_only if read_only is None else read_only)
    if spec.choices:
        descriptor.additional_constraints = f"one of: {', '.join(spec.choices)}"
    if spec.low is not None and spec.high is not None:
        if spec.kind is int:
            descriptor.integer_range = [IntegerRange(from_value=int(spec.low),
                                                     to_value=int(spec.high), step=1)]
        elif spec.kind is float:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    return descriptor


def set_process_priority(priority: int) -> str | None:
    """Every thread of this process (``/proc/self/task``: the executor's and DDS's as well as
    the caller's) to SCHED_FIFO at ``priority``, or back to normal scheduling with 0, so that
    none of them is preempted by the rig's other processes while it holds the GIL or a message
    (a timing thread at a higher priority still waits for the GIL its executor holds); threads
    started later inherit it. Returns why it was refused (no privilege, not Linux), or None."""
    try:
        tids = os.listdir("/proc/self/task")
    except OSError as error:
        return str(error)
    for tid in tids:
        refused = set_thread_priority(priority, int(tid))
        if refused:
            return refused
    return None


def set_thread_priority(priority: int, tid: int = 0) -> str | None:
    """Thread ``tid`` (0: the calling one) to SCHED_FIFO at ``priority``, or back to normal
    scheduling with 0; returns why it was refused, or None (a thread that just ended: None)."""
    policy, value = (os.SCHED_FIFO, priority) if priority else (os.SCHED_OTHER, 0)
    try:
        os.sched_setscheduler(tid, policy, os.sched_param(value))
    except ProcessLookupError:
        return None
    except (OSError, AttributeError) as error:
        return str(error)
    return None


def fifo_allowed(priority: int) -> bool:
    """Whether this process may run a thread SCHED_FIFO at ``priority`` (tried on a thread of
    its own that ends at once: nothing of the caller's changes)."""
    refused: list[str | None] = []
    thread = threading.Thread(target=lambda: refused.append(set_thread_priority(priority)))
    thread.start()
    thread.join()
    return refused == [None]


def diagnostic_text(value: Any) -> str:
    """A KeyValue's value (a string): numbers as numbers (reals to 6 significant digits),
    booleans as true/false."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def diagnostic_status(name: str, hardware_id: str, level: bytes, message: str,
                      values: dict[str, Any]) -> DiagnosticStatus:
    """One DiagnosticStatus; a figure that is None (not measured yet) is left out."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=key, value=diagnostic_text(value))
                                    for key, value in values.items() if value is not None])


def diagnostic_array(node: Node, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    """The array to publish, stamped with ``node``'s clock now (sim time under
    ``use_sim_time``, as every other stamp of the rig)."""
    array = DiagnosticArray(status=statuses)
    array.header.stamp = node.get_clock().now().to_msg()
    return array


class RigNode(LifecycleNode):
    """A managed node with validated parameters, warn-once logging, a status topic and
    diagnostics.

    Life cycle (``rclpy.lifecycle``; the standard ``~/change_state``, ``~/get_state``, ...
    services): the node is built unconfigured, with its parameters declared (each checked as it
    is declared or set, the combination by ``validate``: a node whose start-up parameters are
    refused does not come up) and its endpoints made. ``configure`` checks the parameters
    again and loads the step (``on_configure_node``), ``activate`` makes it work
    (``on_activate_node``: inputs are taken, samples answered, runs accepted), ``deactivate``
    stops it (``on_deactivate_node``: a run going is stopped, inputs are ignored) and
    ``cleanup`` resets it (``on_cleanup_node``). ``lifecycle`` is the state it is in, reported
    in every status and diagnostic. Its publishers are plain ones, not lifecycle publishers:
    the status and /diagnostics must go out in every state, and a data sample is never dropped
    on the way out (a lifecycle publisher drops it while inactive): what an inactive node
    does not do, it does not do at its inputs. ``main`` (``run``) configures and activates the
    node at once unless ``autostart`` is false; a rig or a user then drives it through the
    lifecycle services.

    Diagnostics: one DiagnosticStatus on ``/diagnostics`` named after the node's fully
    qualified name (unique in the graph even with several rigs side by side; a node has one
    status, so no ``: task`` part as diagnostic_updater adds per task), the rig's namespace as
    hardware id. Its level is ERROR when the node failed, WARN when ``problems`` names any,
    else OK; the message is ``headline`` and the problems; the figures are ``figures``. It is
    built on a 1 Hz steady timer and at every ``set_state``, never per step."""

    # A node process runs the model interpreted (``kernel.interpret``): one step a message
    # costs it microseconds, numba's import and cache ~1.2 s of start-up. A node that runs
    # whole simulations (the optimiser) compiles; ``SMA_NODES_NODE_NUMBA=1`` makes every one.
    interpreted_kernel = True

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.rig_specs: dict[str, Spec | None] = {}  # declared parameters, in order
        self.rejection: ParameterError | None = None
        self.probing = False
        self.warned: set[str] = set()
        self.state = "idle"
        self.detail = ""
        self.lifecycle = "unconfigured"  # the lifecycle state (as ``~/get_state`` labels it)
        self.extra: dict[str, Any] = {}  # e.g. the finished run's steps: in every status
        self.stopping: rclpy.task.Future | None = None  # completed by SIGINT/SIGTERM (_main)
        self.last_endpoints: dict | None = None  # the endpoints of the last status
        self.held_back = 0  # data writes held back by a subscriber a whole history behind
        self.later: dict[str, str] = {}  # kind -> warning, for the next tick (warn_later)
        self.taps: dict[Any, list[Callable[[bytes], None]]] = {}  # publisher -> readers here
        self.status_pub = self.create_publisher(String, "~/status", STATUS_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                     DIAGNOSTICS_QOS)
        self.add_on_set_parameters_callback(self._check_parameters)
        for service in self.services:
            if service.srv_type is ChangeState:
                service.callback = self._refuse_unregistered(service.callback)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wake = self.create_timer(0.25, self._tick, clock=steady)
        self._diagnose = self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics,
                                           clock=steady)

    # -- parameters

    def declare(self, name: str, default: Any, description: str, low: float | None = None,
                high: float | None = None, choices: Sequence[str] | None = None,
                read_only: bool = False) -> Any:
        """Declare a node parameter that is not a run parameter (the node's own settings)."""
        kind = type(default)
        if kind not in (int, float, str):  # lists: declared as they are
            self.rig_specs[name] = None
            self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=read_only))
            return self.param(name)
        return self.declare_spec(Spec(name, kind, default, low, high, False, "", description,
                                      tuple(choices) if choices else None, read_only))

    def declare_spec(self, spec: Spec, default: Any = None,
                     read_only: bool | None = None) -> Any:
        """Declare a parameter of the run schema with its descriptor; an override the schema
        refuses raises ParameterError ``name = value: must be ...`` (public rclpy API only)."""
        name = spec.name
        default = spec.default if default is None else default
        descriptor = descriptor_of(spec, read_only)
        self.rig_specs[name] = spec
        self.rejection = None
        try:
            self.declare_parameter(name, default, descriptor)
        except (InvalidParameterTypeException, InvalidParameterValueException):
            if self.rejection is not None:  # our check's reason, which names the value
                raise self.rejection from None
            # refused by the descriptor (type or range) before our check: read the override as
            # it was given; a whole number for a real parameter (``-p timeout:=60``) is taken
            value = self._probe(name, default)
            checked = spec.check(value)  # out of range / wrong type: raises, naming the value
            self.declare_parameter(name, checked, descriptor, ignore_override=True)
        return self.param(name)

    def _probe(self, name: str, default: Any) -> Any:
        """The override of ``name`` as given on the command line or in a params file: declared
        untyped and without range, read, undeclared again."""
        self.probing = True
        try:
            self.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
            value = self.get_parameter(name).value
            self.undeclare_parameter(name)
        finally:
            self.probing = False
        return value

    def param(self, name: str) -> Any:
        value = self.get_parameter(name).value
        spec = self.rig_specs.get(name)
        return spec.check(value) if spec is not None and value is not None else value

    def _check_parameters(self, parameters: list) -> SetParametersResult:
        """The schema's check of each value, then the node's cross-parameter check on the
        would-be values."""
        if self.probing:
            return SetParametersResult(successful=True)
        values = {}
        try:
            for p in parameters:
                spec = self.rig_specs.get(p.name)
                values[p.name] = spec.check(p.value) if spec is not None else p.value
            self.validate({**self.current_values(), **values})
        except KeyError:  # still declaring: the node validates once everything is declared
            pass
        except ParameterError as error:
            self.rejection = error
            return SetParametersResult(successful=False, reason=str(error))
        except (SmaError, ValueError) as error:
            self.rejection = ParameterError(parameters[0].name, parameters[0].value, str(error))
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def current_values(self) -> dict:
        """The values of the parameters this node declared (checked and converted)."""
        return {name: self.param(name) for name in self.rig_specs if self.has_parameter(name)}

    def validate(self, values: dict) -> None:
        """Raise ParameterError if this combination of parameter values is invalid."""

    # -- life cycle

    @property
    def active(self) -> bool:
        """Whether the node is in the lifecycle state ``active`` (it does its work)."""
        return self.lifecycle == "active"

    def _transition(self, name: str, work: Callable[[], None],
                    goal: str) -> TransitionCallbackReturn:
        """Run a transition's work; its refusal (an error of this package, a bad value) fails
        the transition, logged and in the status, and the node stays where it was. The new
        lifecycle state is reported at once (status and diagnostics); the node's own state
        and detail are its work's (a plant stopped by deactivate says ``stopped``)."""
        try:
            work()
        except (SmaError, ValueError) as error:
            self.get_logger().error(f"{name} refused: {error}")
            self.set_state(self.state, f"{name} refused: {error}")
            return TransitionCallbackReturn.FAILURE
        self.lifecycle = goal
        self.publish_status()
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def _refuse_unregistered(self, change_state: Callable) -> Callable:
        """``~/change_state`` that answers ``success: false`` to a transition the present state
        does not have (activate before configure), as rclcpp does: this rclpy (Jazzy 7.1)
        raises rcl's "Transition is not registered" out of the service callback instead,
        which ends the node's spin and leaves the caller unanswered (ros2/rclpy#1209, fixed
        upstream by ros2/rclpy#1319 the same way). rcl refuses such a transition before it
        changes any state."""

        def guarded(request, response):
            try:
                return change_state(request, response)
            except RuntimeError as error:  # rclpy's RCLError
                self.get_logger().error(f"transition {request.transition.id} "
                                        f"{request.transition.label!r} refused in state "
                                        f"{self.lifecycle}: {error}")
                response.success = False
                return response

        return guarded

    def on_configure(self, _state: LifecycleState) -> TransitionCallbackReturn:
        """configure: the parameters checked together (``validate``) and the step loaded."""

        def work() -> None:
            self.validate(self.current_values())
            self.on_configure_node()
            # the first caller lookup of rclpy's logger (``warn_later``) here, not in a run
            inspect.getframeinfo(inspect.currentframe())

        return self._transition("configure", work, "inactive")

    def on_activate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("activate", self.on_activate_node, "active")

    def on_deactivate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("deactivate", self.on_deactivate_node, "inactive")

    def on_cleanup(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("cleanup", self.on_cleanup_node, "unconfigured")

    def on_shutdown(self, _state: LifecycleState) -> TransitionCallbackReturn:
        if self.active:
            self.on_deactivate_node()
        self.lifecycle = "finalized"
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, _state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised something unforeseen: back to unconfigured (configure again)."""
        self.lifecycle = "unconfigured"
        self.set_state("failed", "a lifecycle transition failed: configure the node again")
        return TransitionCallbackReturn.SUCCESS

    def on_configure_node(self) -> None:
        """configure: load what the node's work needs (the step, the model); raise
        ParameterError/SmaError to refuse."""

    def on_activate_node(self) -> None:
        """activate: start working."""

    def on_deactivate_node(self) -> None:
        """deactivate: stop (a run going ends)."""

    def on_cleanup_node(self) -> None:
        """cleanup: back to the state of a node just built."""

    def refuse_unless_active(self, response, verb: str):
        """A Trigger response refusing ``verb`` when the node is not active; None if it is."""
        if self.active:
            return None
        response.success = False
        response.message = (f"{verb} refused: the node is {self.lifecycle}; configure and "
                            "activate it first (lifecycle ~/change_state)")
        return response

    def bring_up(self) -> None:
        """configure and activate this node (``autostart``); SmaError naming the reason if a
        transition is refused."""
        for name, trigger in (("configure", self.trigger_configure),
                              ("activate", self.trigger_activate)):
            if trigger() != TransitionCallbackReturn.SUCCESS:
                raise SmaError(self.detail or f"{name} refused")

    # -- data

    def publish_data(self, publisher, payload: bytes) -> None:
        """Publish on a data topic (reliable, keep-all), held back while a subscriber is behind.

        A Fast DDS writer whose history is full of samples a reader has not acknowledged
        (10,000 samples here: a recorder starved of CPU falls that far behind in a long lockstep
        run under load) blocks a write for its max_blocking_time (100 ms), then fails it unsent
        and rclpy raises RuntimeError. The topic contract is to hold the publisher back rather
        than lose or fail a sample, so the write is tried again until it goes: unless the node
        is shutting down, a signal stops it (JobStopped) or nothing could be sent for
        ``HOLD_BACK_S`` (a subscriber that takes nothing: SmaError naming the topic).
        """
        held = None
        while True:
            try:
                publisher.publish(payload)
            except RuntimeError:
                if not self.context.ok():
                    raise
            else:
                for reader in self.taps.get(publisher, ()):  # outside the try: a reader's
                    reader(payload)  # error is its own, never a reason to publish again
                return
            if held is None:
                held = time.monotonic()
                self.held_back += 1
                self.warn_once("held back", f"{publisher.topic_name}: a subscriber is a whole "
                               "history behind; publishing is held back until it catches up")
            if self.stopping is not None and self.stopping.done():
                raise JobStopped(f"stopped while {publisher.topic_name} was held back")
            if time.monotonic() - held > HOLD_BACK_S:
                raise SmaError(f"{publisher.topic_name}: no sample could be sent for "
                               f"{HOLD_BACK_S:.0f} s: a subscriber takes none")

    def tap(self, topic: str, reader: Callable[[bytes], None] | None) -> bool:
        """Hand every payload this node publishes on ``topic`` (a resolved name) to ``reader``
        too, a callable in this process, right after it is published (None: no longer).

        The in-process delivery of a component container (rclcpp's intra-process
        communication, which rclpy lacks): the composed rig's recorder takes the components'
        messages this way, the very bytes each publishes, in the order they are published,
        without a DDS round and an executor callback per message. The topic is still
        published for everyone else. Returns whether this node publishes ``topic``."""
        found = False
        for publisher in self.publishers:
            if publisher.topic_name == topic:
                found = True
                if reader is None:
                    self.taps.pop(publisher, None)
                else:
                    self.taps.setdefault(publisher, []).append(reader)
        return found

    def deliver(self, timeout_s: float = DELIVER_S) -> list[str]:
        """Wait until every matched reliable subscriber has acknowledged all that each
        publisher of this node has published, at most ``timeout_s`` in all and only until a
        signal; return the topics still unacknowledged.

        A node that exits right after publishing (the optimiser's latched result) takes its
        writer with it: a sample that had not yet reached a reader is then never repaired.
        Measured here beside two busy loops: 3 of 30 such last samples never arrived at a
        matched subscriber; 0 of 30 after waiting for their acknowledgement. The wait is in
        slices, so that the Python signal handlers run in between.
        """
        deadline = time.monotonic() + timeout_s
        late = [p for p in self.publishers if not p.wait_for_all_acked(Duration(seconds=0))]
        if late:
            self.get_logger().info(f"waiting up to {timeout_s:.0f} s for every subscriber to "
                                   f"acknowledge {', '.join(p.topic_name for p in late)}")
        while late and time.monotonic() < deadline and not (
                self.stopping is not None and self.stopping.done()):
            late = [p for p in late if not p.wait_for_all_acked(Duration(seconds=0.2))]
        return [p.topic_name for p in late]

    # -- status and logging

    def declare_process_priority(self) -> None:
        self.declare("process_priority", 0, "realtime: SCHED_FIFO priority of every thread of "
                     "this node's process while it works (its executor's and DDS's too; "
                     "1-99, needs the privilege), 0: normal scheduling; for a node in a "
                     "process of its own", 0, 99, read_only=True)

    def apply_process_priority(self, working: bool) -> None:
        """``process_priority`` for the process while working, normal scheduling after."""
        priority = self.param("process_priority")
        if priority:
            refused = set_process_priority(priority if working else 0)
            if refused:
                self.warn_once("process_priority", f"SCHED_FIFO priority {priority} for the "
                               f"process refused ({refused}): normal scheduling")

    def warn_once(self, kind: str, message: str) -> None:
        if kind not in self.warned:
            self.warned.add(kind)
            self.get_logger().warning(f"{message} (reported once)")

    def warn_later(self, kind: str, message: str) -> None:
        """``warn_once`` from a thread that must not wait (the plant's timing thread): logged
        at the executor's next tick. rclpy's logger looks up its caller's source file at every
        message (``inspect``); the first lookup in a process walks every loaded module, 60-75
        ms measured: one overrun warning logged from the timing thread stalled a realtime run
        that long (70 deadlines missed for one)."""
        if kind not in self.warned:  # one entry a kind however often it comes (every step)
            self.later.setdefault(kind, message)

    def set_state(self, state: str, detail: str = "", **extra: Any) -> None:
        """The state and what goes with it (``extra``), repeated in every status until the
        next change: the status topic keeps one message, so a subscriber that misses the
        change still reads it complete from the next one."""
        self.state, self.detail, self.extra = state, detail, extra
        self.publish_status()
        self.publish_diagnostics()

    def endpoints(self) -> dict[str, dict]:
        """This node's rig endpoints as its status reports them: per topic, the matched count of
        each publisher (``publishers``) and the least matched count of its subscriptions
        (``subscriptions``), how many subscriptions it has (``reads``: two on /clock with
        ``use_sim_time``, whose TimeSource subscribes too) and, per publisher, the readers it
        has matched per node (``readers``, see ``matched_readers``)."""
        data = [p for p in self.publishers
                if p is not self.status_pub and p is not self.diagnostics_pub
                and not p.topic_name.startswith(("/rosout", "/parameter_events"))]
        subs = rig_subscriptions(self)
        reads = reads_of(self)
        return {"publishers": {p.topic_name: p.get_subscription_count() for p in data},
                "subscriptions": {topic: min(s.get_publisher_count() for s in subs
                                             if s.topic_name == topic) for topic in reads},
                "reads": reads,
                "readers": {p.topic_name: self.matched_readers(p) for p in data}}

    def matched_readers(self, publisher: Publisher) -> dict[str, int]:
        """Per node (fully qualified name), the readers of ``publisher``'s topic it has matched:
        the readers of its type and a compatible QoS that this node's graph shows, once the
        publisher's matched count covers them all; none before. A sample reaches only the
        readers matched when it is written (volatile), so a rig must know *which* readers are
        matched before its first sample, not how many: a count is met early by a TimeSource's
        /clock reader or a user's tool (rosbag, Foxglove) on the topic.

        The count is read first: Fast DDS (this RMW) puts a remote reader in the graph before
        a writer matches it, and unmatches it before it leaves the graph, so a count read
        earlier that covers the graph read later means every reader shown is matched. (Under
        an RMW that builds its graph otherwise this holds less strictly.)"""
        matched = publisher.get_subscription_count()
        topic = publisher.topic_name
        # its own endpoint as the graph states it: QoS comparable with the readers' (the
        # profile it was made with leaves deadline and lease at "default", which the check
        # takes for incompatible with the readers' "infinite")
        offered = [i for i in self.get_publishers_info_by_topic(topic)
                   if (i.node_name, i.node_namespace) == (self.get_name(), self.get_namespace())]
        if not offered:
            return {}
        infos = [i for i in self.get_subscriptions_info_by_topic(topic)
                 if i.topic_type == offered[0].topic_type
                 and qos_check_compatible(offered[0].qos_profile, i.qos_profile)[0]
                 != QoSCompatibility.ERROR]
        if matched < len(infos):
            return {}
        return dict(Counter(qualified_name(i) for i in infos))

    def publish_status(self, **extra: Any) -> None:
        """The status; while running, with the endpoints of the last one before (the graph is
        not queried on the loop's thread at every tick of a run)."""
        if self.state != "running" or self.last_endpoints is None:
            self.last_endpoints = self.endpoints()
        self.status_pub.publish(String(data=json.dumps(
            {"node": self.get_fully_qualified_name(), "state": self.state,
             "detail": self.detail, "lifecycle": self.lifecycle, **self.last_endpoints,
             **self.extra, **extra})))

    # -- diagnostics

    def headline(self) -> str:
        """The first words of the diagnostic message: the state and its detail (and the
        lifecycle state, unless active)."""
        state = self.state if self.active else f"{self.lifecycle}, {self.state}"
        return f"{state}: {self.detail}" if self.detail else state

    def problems(self) -> list[str]:
        """What makes the status WARN, each in words ("3 currents clamped to the limits");
        subclasses add theirs to these."""
        if self.held_back:
            return [f"{self.held_back} writes held back by a subscriber a whole history behind"]
        return []

    def figures(self) -> dict[str, Any]:
        """The diagnostic key-values (None: not measured yet, left out); subclasses add
        theirs to these."""
        return {"lifecycle": self.lifecycle, "state": self.state, "detail": self.detail,
                "held back writes": self.held_back}

    def failing(self) -> bool:
        """Whether the status is ERROR: the node failed (its state says so)."""
        return self.state == "failed"

    def diagnosis(self) -> DiagnosticStatus:
        """This node's DiagnosticStatus now."""
        problems = self.problems()
        level = ERROR if self.failing() else WARN if problems else OK
        return diagnostic_status(self.get_fully_qualified_name(), self.get_namespace(), level,
                                 "; ".join([self.headline(), *problems]), self.figures())

    def publish_diagnostics(self) -> None:
        if getattr(self, "_destroyed", False) or not self.context.ok():
            return
        self.diagnostics_pub.publish(diagnostic_array(self, [self.diagnosis()]))

    def destroy_node(self) -> None:
        self._destroyed = True
        self.destroy_timer(self._wake)
        self.destroy_timer(self._diagnose)
        super().destroy_node()

    def _tick(self) -> None:
        """Wakes the executor regularly (so Python signal handlers run) and, while idle,
        republishes the status with the current endpoint counts."""
        if getattr(self, "_destroyed", False):
            # a node removed from an events executor and destroyed (the rig's recorder, after
            # each run) may still get one timer event that was already queued
            return
        while self.later:  # popitem: the timing thread may add one meanwhile
            self.warn_once(*self.later.popitem())
        if self.state != "running":
            self.publish_status()
        sweep(self)
        self.on_tick()

    def on_tick(self) -> None:
        """Periodic work of the subclass (watchdogs)."""


EXECUTORS = ("single", "events")
SWEEP_MAX = 10_000  # messages a sweep takes from one subscription, at most


def sweep(node: Node) -> int:
    """Take and handle every message waiting in ``node``'s subscriptions; the count taken.

    rclpy's EventsExecutor takes as many messages as the middleware's new-message event
    announces. With rmw_fastrtps (the event's count is the reader's unread count at that
    moment, ``get_unread_count(true)``) an event is sometimes never announced under load, over
    UDP most of all: the message stays in the reader, takeable, and the subscription stays that
    many messages behind for good; at the end of a run its last messages are never handled.
    Seen in a recorder: 36 of 3,430 ``contraction`` messages handled while 194 more were
    waiting in the reader, taken at once by a plain executor. A node's periodic tick sweeps
    its subscriptions, so a lost event costs at most one tick, not a stalled run. Messages
    are taken in order per subscription (one subscription's backlog after another's: the rig's
    nodes pair samples by count, not by arrival), through the subscription's own callback, in
    the executor's thread (the tick is one of its timers), so none is handled twice; at most
    ``SWEEP_MAX`` a subscription, so a publisher faster than its subscriber cannot hold the
    thread. ``handle.take_message`` is the call rclpy's own executors make (rclpy has no public
    take); every callback swept takes the message alone and is not a coroutine.
    """
    taken = 0
    for subscription in node.subscriptions:
        handle = subscription.handle
        for _ in range(SWEEP_MAX):
            with handle:
                message = handle.take_message(subscription.msg_type, subscription.raw)
            if message is None:
                break
            subscription.callback(message[0])
            taken += 1
    return taken


def declare_autostart(node: RigNode) -> bool:
    """The ``autostart`` parameter of a node's executable: configure and activate at once (as
    an unmanaged node), or wait unconfigured for a lifecycle manager (the rig, a user)."""
    return node.declare("autostart", True, "configure and activate the node as it starts; "
                        "false: it starts unconfigured and waits for its lifecycle services "
                        "(~/change_state: configure, activate)", read_only=True)


def make_executor(kind: str, context=None):
    if kind == "events":
        from rclpy.experimental import EventsExecutor  # deferred: only the events executor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def compose(node_class: Callable[..., RigNode], context, namespace: str,
            parameters: dict[str, Any], remappings: dict[str, str] | None = None,
            log_level: int | None = None) -> RigNode:
    """Build a node in this process as a component container loads a component: under
    ``namespace`` in ``context``, with ``parameters`` as overrides (``-p`` of ``ros2 run``) and
    ``remappings`` (``-r``), blind to this process's own command line."""
    name = node_class.__name__.removesuffix("Node").lower()
    if log_level is not None:
        rclpy.logging.set_logger_level(".".join([*namespace.strip("/").split("/"), name])
                                       .lstrip("."), log_level)
    arguments = ["--ros-args"]
    for source, target in (remappings or {}).items():
        arguments += ["-r", f"{source}:={target}"]
    return node_class(namespace=namespace, context=context, cli_args=arguments,
                      use_global_arguments=False,
                      parameter_overrides=[Parameter(key, value=value)
                                           for key, value in parameters.items()])


def install_signal_handlers() -> rclpy.task.Future:
    """SIGINT and SIGTERM complete the returned future (instead of rclpy's handlers)."""
    done = rclpy.task.Future()

    def on_signal(signum: int, _frame: object) -> None:
        if not done.done():
            done.set_result(signum)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    return done


class JobStopped(SmaError):
    """SIGINT/SIGTERM ended a node's job early (exit status 130)."""


DISCOVERY_PROFILE = Path(__file__).with_name("fastdds.xml")
USER_PROFILES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


@contextlib.contextmanager
def discovery_profile():
    """While the block runs, have the Fast DDS participants this process creates load the
    package's discovery profile (``fastdds.xml``: more initial announcements, then one a
    second instead of every 3 s), unless the user set a profile of their own or chose another
    RMW. Fast DDS reads FASTRTPS_DEFAULT_PROFILES_FILE once, at the process's first
    participant (rmw_fastrtps makes it with the first node of a context), so the block must
    hold that moment; the variable is restored after it, for the processes the caller starts
    later (a node of the rig sets it in its own ``_main``).

    Why: under CPU load a running process often missed a new node's initial announcements and
    saw the node only at its next periodic one, 3 s later (7 of 16 starts beside two busy
    loops; 0 of 32 with the profile): every rig start waited for its slowest node."""
    rmw = os.environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp"
    if not rmw.startswith("rmw_fastrtps") or any(os.environ.get(n) for n in USER_PROFILES):
        yield
        return
    name = USER_PROFILES[0]  # the one Fast DDS 2.14 (Jazzy) reads
    before = os.environ.get(name)
    os.environ[name] = str(DISCOVERY_PROFILE)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(name, None)
        else:  # an empty value the user had
            os.environ[name] = before


def _main(node_class: Callable[..., RigNode], args: Sequence[str] | None,
          body: Callable[[RigNode, rclpy.task.Future], int | None]) -> int:
    """init, build the node, run ``body(node, stop)``, destroy the node, shut down. Errors of
    this package end with one line and status 2."""
    if node_class.interpreted_kernel and not os.environ.get("SMA_NODES_NODE_NUMBA"):
        kernel.interpret()
    with discovery_profile():  # held while the node (this process's participant) is made
        rclpy.init(args=args if args is not None else sys.argv,
                   signal_handler_options=SignalHandlerOptions.NO)
        stop = install_signal_handlers()
        node = None
        label = node_class.__name__.removesuffix("Node").lower()
        try:
            node = node_class()
            node.stopping = stop
            return body(node, stop) or 0
        except (KeyboardInterrupt, ExternalShutdownException):
            return 0
        except JobStopped as error:
            print(f"{label}: {error}", file=sys.stderr)
            return 128 + (stop.result() if stop.done() else signal.SIGINT)
        except SmaError as error:
            print(f"{label}: error: {error}", file=sys.stderr)
            return 2
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()


def run(node_class: Callable[..., RigNode], args: Sequence[str] | None = None) -> int:
    """``main()`` of a node that serves until SIGINT/SIGTERM (exit status 130/143, as a
    command's).

    rclpy's own signal handlers are replaced by Python ones that complete a future: the events
    executor otherwise ignores SIGTERM. The node's steady timer returns control to Python
    regularly, so the handlers run even while the executor waits.
    """

    def spin(node: RigNode, stop: rclpy.task.Future) -> int:
        executor = make_executor(node.declare(
            "executor", "single", "rclpy executor: single (SingleThreadedExecutor) or events "
            "(EventsExecutor, faster)", choices=EXECUTORS, read_only=True))
        if declare_autostart(node):
            node.bring_up()
        executor.add_node(node)
        while not stop.done() and rclpy.ok():
            # with no timeout the events executor never returns (nor serves services)
            executor.spin_until_future_complete(stop, timeout_sec=1.0)
        executor.shutdown()
        return 128 + stop.result() if stop.done() else 0  # 130 / 143, as every command

    return _main(node_class, args, spin)


def run_task(node_class: Callable[..., RigNode],
             task: Callable[[RigNode, rclpy.task.Future], int | None],
             args: Sequence[str] | None = None) -> int:
    """``main()`` of a node that does one job and exits (``task`` checks ``stop``); before it
    exits, what it published is delivered (``RigNode.deliver``) or a warning names the topics."""

    def body(node: RigNode, stop: rclpy.task.Future) -> int | None:
        if declare_autostart(node):
            node.bring_up()
        status = task(node, stop)
        late = [] if stop.done() else node.deliver()
        if stop.done():  # a signal: 130 / 143, as every command
            return 128 + stop.result()
        if late:
            node.get_logger().warning(f"not acknowledged within {DELIVER_S:.0f} s by every "
                                      f"subscriber: {', '.join(late)}")
        return status

    return _main(node_class, args, body)
