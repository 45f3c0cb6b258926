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

"""The rig runner: starts the plant, controller and reference nodes as separate processes
(without ``ros2 launch``), records every run in process, and runs the closed loop through the
ROS graph in lockstep. A ``Rig`` stays up between runs, so runs can repeat with new controller
parameters."""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from std_msgs.msg import String
from std_srvs.srv import Trigger

from sma_nodes import lifetime, topics
from sma_nodes.bags.live import LiveView
from sma_nodes.bags.writer import BagWriter
from sma_nodes.core import ControllerParams, CostAccumulator, RunConfig, RunResult, Trajectory
from sma_nodes.core.response import step_response
from sma_nodes.core.timing import TIMINGS
from sma_nodes.errors import BagError, ParameterError, PeerTimeout, SmaError
from sma_nodes.files import check_new_folder, remove_if_empty
from sma_nodes.nodes.base import (
    EXECUTORS,
    STATUS_QOS,
    discovery_profile,
    fifo_allowed,
    make_executor,
    reads_of,
    rig_subscriptions,
    sweep,
)
from sma_nodes.nodes.config import MODES, PEER_TIMEOUT_S, node_parameters
from sma_nodes.nodes.recorder import RecorderNode

NODES = ("plant", "controller", "reference")
PUBLICATION_MODE = "RMW_FASTRTPS_PUBLICATION_MODE"  # rmw_fastrtps: publish sends, or queues
_counter = itertools.count()


def _ros_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


class Rig:
    """Three node processes under a private namespace plus an in-process client/recorder.

    Subclasses change which nodes it starts (``nodes``) and how it drives a run
    (``make_client``): ``sma_nodes.ros.external.ExternalRig`` runs a foreign controller."""

    nodes: tuple[str, ...] = NODES  # the node processes it starts (and resets, and watches)

    client_executor = "events"  # what the in-process client and recorder spin
    live: LiveView | None = None  # the live view, if the rig serves one (``__init__``)

    composed = False  # the nodes are processes of their own (``ComposedRig``: this one)

    def __init__(self, config: RunConfig, executor: str = "events", timeout: float = 10.0,
                 namespace: str | None = None, log_dir: Path | None = None,
                 spawn: bool = True, startup_timeout: float = 60.0,
                 controller: tuple[str, dict] | None = None, mode: str = "lockstep",
                 timing: str = "thread", priority: int = 0,
                 live: dict | None = None) -> None:
        """``executor`` is the rclpy executor the node processes spin (``events`` or
        ``single``). ``spawn=False`` attaches to plant/controller/reference nodes already
        running under ``namespace`` (started with ``ros2 run``) instead of starting them.
        ``controller`` = (node module, its parameters) starts another node of
        ``sma_nodes.nodes`` in the PID controller's place (renamed ``controller``; e.g. the
        ``exciter`` of ``sma-rig excite``); the rig then sets no gains.

        ``live`` (``{"port": 8765, "rate": 50.0}``, ``bags.live.LiveView``'s arguments)
        serves every run over the Foxglove WebSocket protocol while it goes, from the
        recorder (which reads every sample anyway: no reader more on the rig's topics).

        ``timeout`` bounds every wait on a peer once the nodes are up; spawned processes get
        ``startup_timeout`` to come up first (imports and the kernel's first compilation take
        seconds on a cold machine), and a process that dies meanwhile is reported at once.
        """
        low, high = PEER_TIMEOUT_S
        for name, value in (("timeout", timeout), ("startup_timeout", startup_timeout)):
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and low <= value <= high):
                raise ParameterError(name, value, f"must be in [{low:g}, {high:g}] s")
        if executor not in EXECUTORS:
            raise ParameterError("executor", executor, f"must be one of {list(EXECUTORS)}")
        for name, value, choices in (("mode", mode, MODES), ("timing", timing, TIMINGS),
                                     ("priority", priority, range(100))):
            if value not in choices:
                raise ParameterError(name, value, f"must be one of {list(choices)}"
                                     if name != "priority" else "must be in [0, 99]")
        self.config = config
        # realtime: what paces the plant (its ``timing``), at which SCHED_FIFO ``priority``
        self.mode, self.timing, self.priority = mode, timing, priority
        self.attached = not spawn
        self.timeout = float(timeout)
        self.ready_timeout = float(startup_timeout if spawn else timeout)
        self.namespace = namespace or (f"/sma_rig_{os.getpid()}_{next(_counter)}" if spawn
                                       else "/")
        # a spawned rig gets a /clock of its own; attached nodes keep theirs
        self.clock_topic = topics.resolve(self.namespace, "clock") if spawn else topics.CLOCK
        # node logs: a folder of the rig's own is removed after a clean close, kept (and
        # named in the error) after a failure; a folder given by the caller is left alone
        self.own_log_dir = spawn and log_dir is None
        self.log_dir = (Path(tempfile.mkdtemp(prefix="sma_rig_logs_")) if self.own_log_dir
                        else Path(log_dir) if log_dir else None)
        self.processes: dict[str, subprocess.Popen] = {}
        self.node_env: dict[str, dict] = {}  # a node process's environment, where not ours
        self.controller = controller
        # the nodes stop when this process ends, however it ends (kill -9 included)
        self.lifeline = lifetime.Lifeline() if spawn else None
        self.context = rclpy.Context()
        self.client = None
        # held while this process's participant is made (rmw_fastrtps makes it with a
        # context's first node: the client's, or a composed rig's); the nodes set it themselves
        with discovery_profile():
            rclpy.init(context=self.context, signal_handler_options=rclpy.signals.
                       SignalHandlerOptions.NO)
            try:
                parameters = node_parameters(config, mode)
                parameters["plant"]["timeout"] = self.timeout
                if controller is not None:
                    parameters["controller"] = controller[1]
                if mode == "realtime":
                    parameters["plant"].update(timing=timing, priority=priority)
                    if priority and not self.composed:
                        self.prioritise(parameters, priority, controller is None)
                if live is not None:  # first: a port that is taken fails before any node starts
                    self.live = LiveView(**live)
                if spawn:
                    self.start_nodes(parameters, executor,
                                     controller[0] if controller is not None else None)
                self.client = self.make_client()
            except BaseException as error:
                self.__exit__(type(error), error, None)
                raise

    def start_nodes(self, parameters: dict[str, dict], executor: str,
                    controller_module: str | None = None) -> None:
        """Start plant, controller and reference (as processes; a ``ComposedRig`` builds them
        in this process instead); ``controller_module`` plays the controller."""
        for name in self.nodes:
            module = controller_module if controller_module and name == "controller" else name
            # unconfigured: the client configures and activates it (lifecycle services)
            self._spawn(name, {**parameters[name], "executor": executor, "autostart": False},
                        module)

    def records_in_process(self) -> bool:
        """Whether the recorder takes the nodes' messages in process (``RigNode.tap``) rather
        than through DDS: only where the nodes are components of this process."""
        return False

    def attach_recorder(self, recorder: RecorderNode) -> None:
        """Connect a new recorder to the nodes (in process: ``ComposedRig``)."""

    def detach_recorder(self, recorder: RecorderNode) -> None:
        """Undo ``attach_recorder`` before the recorder goes."""

    def prioritise(self, parameters: dict[str, dict], priority: int, pid: bool) -> None:
        """Realtime node processes at ``priority``: every thread of the plant's (and the PID
        controller's, ``pid``) process just below the plant's timing thread, and their
        messages sent by Fast DDS's own thread (which inherits it) rather than inside
        ``publish`` (``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS`` unless set): at 1 kHz,
        97-98.5 % -> 99.3-99.98 % of the samples answered in time (benchmarks/README.md).
        Where SCHED_FIFO is refused the publication mode stays (asynchronous alone is worse:
        87-91 %); the nodes then warn in their logs."""
        fifo = fifo_allowed(priority)
        for name in ("plant", "controller") if pid else ("plant",):
            parameters[name]["process_priority"] = max(1, priority - 1)
            if fifo:
                self.node_env[name] = {**os.environ, PUBLICATION_MODE: os.environ.get(
                    PUBLICATION_MODE, "ASYNCHRONOUS")}

    def _spawn(self, name: str, parameters: dict, module: str | None = None) -> None:
        command = [sys.executable, "-m", "sma_nodes", module or name, "--ros-args",
                   "-r", f"__ns:={self.namespace}", "-r", f"{topics.CLOCK}:={self.clock_topic}",
                   "--log-level", "warn"]
        if module not in (None, name):
            command += ["-r", f"__node:={name}"]  # plays the role of ``name`` in the rig
        for key, value in parameters.items():
            command += ["-p", f"{key}:={_ros_value(value)}"]
        with open(self.log_dir / f"{name}.log", "wb") as log:  # the child keeps its copy
            # a session of its own: a terminal's Ctrl-C reaches the runner, which stops the
            # nodes after finishing the bag, not the nodes first
            self.processes[name] = subprocess.Popen(
                command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=True, **self.lifeline.child_options(self.node_env.get(name)))

    def make_client(self) -> RigClient:
        """The in-process node that drives this rig's runs."""
        return RigClient(self)

    def check_processes(self) -> None:
        for name, process in self.processes.items():
            code = process.poll()
            if code is not None:
                how = (f"was killed by {signal.Signals(-code).name}" if code < 0
                       else f"exited with status {code}")
                tail = (self.log_dir / f"{name}.log").read_text(errors="replace")[-400:]
                tail = " ".join(line for line in tail.strip().splitlines()
                                if "RTPS_TRANSPORT_SHM" not in line)
                raise SmaError(f"the {name} node {how}" + (f": {tail}" if tail else ""))

    def run(self, params: ControllerParams | None = None,
            bag: str | Path | None = None) -> RunResult:
        """One lockstep run (with new controller parameters if given, of the rig's
        controller); recorded to ``bag`` if given."""
        if self.mode != "lockstep":
            raise SmaError("run() is a lockstep run: a realtime rig runs run_realtime()")
        return self.client.run(params or self.config.controller, bag)

    def run_realtime(self, params: ControllerParams | None = None,
                     bag: str | Path | None = None) -> dict:
        """One realtime run (a rig made with ``mode="realtime"``), recorded to ``bag`` (a
        scratch folder if none): its period statistics."""
        if bag is None:
            with tempfile.TemporaryDirectory(prefix="sma_rig_bag_") as scratch:
                return self.run_realtime(params, Path(scratch) / "run")
        if self.mode != "realtime":
            raise SmaError("run_realtime needs a rig made with mode='realtime'")
        return self.client.run_realtime(params or self.config.controller, bag)

    def close(self, failed: bool = False) -> None:
        """SIGINT every node, wait, kill what is left; shut the client down. The rig's log
        folder is removed unless ``failed`` with a node's log in it (then ``self.log_dir``
        names what is kept). A signal meanwhile is raised once everything is closed."""
        with lifetime.deferred():
            for process in self.processes.values():
                if process.poll() is None:
                    process.send_signal(signal.SIGINT)
            deadline = time.monotonic() + 5.0
            for process in self.processes.values():
                try:
                    process.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
            if self.lifeline is not None:
                self.lifeline.close()
            if self.live is not None:
                self.live.close()
            if self.client is not None:
                self.client.destroy()
                self.client = None
            rclpy.try_shutdown(context=self.context)
            if self.own_log_dir and self.log_dir.is_dir() and (
                    not failed or not any(self.log_dir.iterdir())):  # nothing to keep
                shutil.rmtree(self.log_dir, ignore_errors=True)

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, kind: type | None, error: BaseException | None, _tb: object) -> None:
        failed = error is not None and not isinstance(error, KeyboardInterrupt)
        self.close(failed=failed)
        if (failed and self.own_log_dir and isinstance(error, SmaError) and error.args
                and self.log_dir.is_dir()):
            error.args = (f"{error.args[0]} (node logs kept in {self.log_dir})",
                          *error.args[1:])


# Per node of the rig: (publishers, subscriptions) -> the endpoint count it must see from its
# own side before a run starts. A reliable, volatile reader not yet matched to its writer never
# gets the samples written before the match, so step 0 could be lost otherwise. Counts are a
# floor (the nodes they name exist and are matched from this side): which readers each writer
# has matched is checked by ``readers_matched``. Topics are keyed by their last name segment
# ("clock" for /clock, which realtime runs do not have).
PEERS = {"plant": ({topics.CONTRACTION: 2, topics.TEMPERATURE: 1, "clock": 3},
                   {topics.CURRENT: 1}),
         "controller": ({topics.CURRENT: 2},
                        {topics.REFERENCE: 1, topics.CONTRACTION: 1, "clock": 1}),
         "reference": ({topics.REFERENCE: 2}, {"clock": 1})}


def sees_peers(status: dict | None, need: tuple[dict, dict]) -> bool:
    """Whether a node's status (its endpoint counts per topic) shows at least the
    (publishers, subscriptions) counts of ``need``; False while it has reported none."""
    if status is None:
        return False
    for side, wanted in zip(("publishers", "subscriptions"), need, strict=True):
        counts = {topics.rig_key(topic): n for topic, n in status[side].items()}
        if any(counts.get(topic, 0) < n for topic, n in wanted.items()):
            return False
    return True


def unmatched_reader(statuses) -> str | None:
    """The first reader that a writer has not matched yet, in words; None once every writer
    whose status names its matched readers (``RigNode.endpoints``) has matched every reader
    that each other node reports having on that topic (``reads``; a node whose status is not
    at hand, such as the runner's recorder, is given as ``{"node": ..., "reads": ...}``)."""
    statuses = [s for s in statuses if s]
    for writer in statuses:
        for topic, seen in writer.get("readers", {}).items():
            for reader in statuses:
                wanted = reader.get("reads", {}).get(topic, 0)
                if reader is not writer and seen.get(reader["node"], 0) < wanted:
                    return (f"{writer['node']} has matched {seen.get(reader['node'], 0)} of the "
                            f"{wanted} readers of {topic} of {reader['node']}")
    return None


def readers_matched(statuses) -> bool:
    """Whether every writer has matched every reader of the rig (``unmatched_reader``).
    Without it step 0 was lost: the plant's clock writer counted 3 matched readers
    (controller, reference, recorder), but with use_sim_time each node has a second
    (TimeSource) reader on /clock, so 3 were matched while the reference's own reader was
    not; it never got tick 0."""
    return unmatched_reader(statuses) is None


RESEND_S = 5.0  # a service request of an idempotent verb unanswered this long is sent again
IDEMPOTENT_VERBS = ("reset", "stop")
# the transitions that bring a node up: (transition, the state it starts from, its goal)
BRING_UP = ((Transition.TRANSITION_CONFIGURE, "unconfigured", "inactive"),
            (Transition.TRANSITION_ACTIVATE, "inactive", "active"))


class RigClient:
    """In-process node that sets the controller's parameters, resets and starts runs, and
    records them."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.node = Node("rig_client", namespace=rig.namespace, context=rig.context)
        # the events executor whatever the nodes spin: the recorder must keep up with the run
        # (keep-all QoS makes a lagging recorder hold the plant back), and the plain executor
        # costs it ~1.4 ms a step against the events executor's ~0.25 ms
        self.executor = make_executor(rig.client_executor, rig.context)
        self.status: dict[str, dict] = {}
        self.wake = Future()
        for name in rig.nodes:
            self.node.create_subscription(
                String, f"{name}/status", lambda message, name=name: self.on_status(name, message),
                STATUS_QOS)
        self.services = {(name, verb): self.node.create_client(Trigger, f"{name}/{verb}")
                         for name in rig.nodes for verb in ("reset", "start")
                         if verb == "reset" or name != "controller"}
        # the standard lifecycle services of every node the rig runs (``bring_up``)
        self.lifecycle = {name: (self.node.create_client(ChangeState, f"{name}/change_state"),
                                 self.node.create_client(GetState, f"{name}/get_state"))
                          for name in rig.nodes}
        self.up: set[str] = set()  # the nodes known to be active
        if rig.live is not None:  # /diagnostics, if anything publishes it
            self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                          rig.live.write_diagnostics, 10, raw=True)
            self.node.get_logger().info(f"live view on {rig.live.url} (Foxglove WebSocket)")
        self.parameters = AsyncParameterClient(self.node, f"{rig.namespace}/controller")
        self.executor.add_node(self.node)
        self.recorder: RecorderNode | None = None
        self.checked = not rig.attached

    def check_attached(self) -> None:
        """Nodes started elsewhere must be set up for this rig's run: their run parameters
        (mode, reference, scheme, wire, surface, limits, the controller plug-in; those they
        declare) are compared with the config's, since a mismatch would record and score
        another run than the one asked."""
        expected = node_parameters(self.rig.config)
        mismatches = []
        expected["controller"] = {"controller": expected["controller"]["controller"]}
        for name in self.rig.nodes:
            wanted = {k: v for k, v in expected[name].items() if k != "use_sim_time"}
            client = AsyncParameterClient(self.node, f"{self.rig.namespace}/{name}")
            self.spin(client.services_are_ready, f"the {name} node's parameter services",
                      self.rig.ready_timeout)
            answer = self.await_answer(client.get_parameters(list(wanted)),
                                       f"the {name} node's parameters", self.rig.timeout)
            for (key, want), value in zip(wanted.items(), answer.values):
                have = parameter_value_to_python(value)
                if have is not None and have != want:
                    mismatches.append(f"{name} {key} = {have!r} (the run: {want!r})")
        if mismatches:
            raise SmaError(f"the nodes under {self.rig.namespace} are set up for another run: "
                           f"{'; '.join(mismatches)}")
        self.checked = True

    def spin(self, until, what: str, timeout: float, poll: float = 0.02,
             future: Future | None = None) -> None:
        """Spin until ``until()`` holds; PeerTimeout naming ``what`` after ``timeout`` s.

        The executor runs uninterrupted for ``poll`` seconds between checks (the recorder's
        callbacks must not wait on Python checks); a finished run wakes it early, and so does
        the answer to ``future`` (the request ``until`` waits for: a service call returns the
        moment it is answered, not at the next check).
        """
        deadline = time.monotonic() + timeout
        # a dead node is named first, before any timeout it causes
        while not (self.rig.check_processes() or until()):
            if time.monotonic() > deadline:
                raise PeerTimeout(f"timed out after {timeout:g} s waiting for {what}")
            if self.wake.done():
                self.wake = Future()
            with lifetime.deferred():  # a signal is raised here, not inside a callback
                self.executor.spin_until_future_complete(
                    self.wake if future is None or future.done() else future,
                    timeout_sec=poll)
                sweep(self.node)  # a status whose event the events executor lost

    def await_answer(self, future: Future, what: str, timeout: float):
        """The result of the request ``future`` stands for, once answered (``spin``)."""
        self.spin(future.done, what, timeout, future=future)
        return future.result()

    def on_status(self, name: str, message) -> None:
        self.status[name] = json.loads(message.data)
        if self.status[name]["state"] in ("done", "failed") and not self.wake.done():
            self.wake.set_result(True)

    def lifecycle_state(self, name: str) -> str:
        """The lifecycle state of node ``name`` (``~/get_state``), e.g. ``unconfigured``."""
        get = self.lifecycle[name][1]
        self.spin(get.service_is_ready, f"the {name} node's lifecycle services",
                  self.rig.ready_timeout)
        return self.answered(lambda: get.call_async(GetState.Request()),
                             f"the {name} node's lifecycle state", True).current_state.label

    def bring_up(self) -> None:
        """Configure, then activate, every node of the rig not active yet, through the standard
        lifecycle services (``lifecycle_msgs``): nodes this rig started come up unconfigured
        (``autostart:=false``), nodes started by hand (attached) in whatever state they are.
        The requests of a phase go to every node before any answer is awaited: the nodes
        load their steps side by side. A request unanswered for RESEND_S is checked against
        the node's state and sent again only if the node has not made the transition (a
        response can be lost while the service has not matched this client's reader)."""
        names = [name for name in self.rig.nodes if name not in self.up]
        states = {name: self.lifecycle_state(name) for name in names}
        for transition, start, goal in BRING_UP:
            pending = {name: self.request(name, transition)
                       for name in names if states[name] == start}
            for name, future in pending.items():
                states[name] = self.transition(name, transition, start, goal, future)
        for name in names:
            if states[name] != "active":
                raise SmaError(f"the {name} node is {states[name]}: it cannot be activated "
                               "(lifecycle: shut down nodes are not brought back)")
            self.up.add(name)

    def request(self, name: str, transition: int):
        change = self.lifecycle[name][0]
        self.spin(change.service_is_ready, f"the {name} node's lifecycle services",
                  self.rig.ready_timeout)
        return change.call_async(ChangeState.Request(transition=Transition(id=transition)))

    def transition(self, name: str, transition: int, start: str, goal: str, future) -> str:
        """Wait for the answer to ``future`` (a ChangeState request); the goal state, or
        SmaError with the reason the node's status gives for a refusal."""
        deadline = time.monotonic() + self.rig.ready_timeout
        label = {Transition.TRANSITION_CONFIGURE: "configure",
                 Transition.TRANSITION_ACTIVATE: "activate"}[transition]
        while True:
            try:
                self.spin(future.done, f"the {name} node to {label}",
                          max(min(deadline - time.monotonic(), RESEND_S), 0.0), future=future)
            except PeerTimeout:
                if time.monotonic() >= deadline:
                    raise PeerTimeout(f"timed out after {self.rig.ready_timeout:g} s waiting "
                                      f"for the {name} node to {label}") from None
            if future.done():
                if future.result().success:
                    return goal
                detail = self.status.get(name, {}).get("detail", "")
                raise SmaError(f"the {name} node refused to {label}"
                               + (f": {detail}" if "refused" in detail else ""))
            state = self.lifecycle_state(name)
            if state == goal:
                return goal
            if state == start and not future.done():
                future = self.request(name, transition)

    def call(self, name: str, verb: str) -> str:
        if name in self.lifecycle and name not in self.up:
            self.bring_up()
        client = self.services[(name, verb)]
        self.spin(client.service_is_ready, f"the {name} node's {verb} service",
                  self.rig.ready_timeout)
        # until the first run is connected a node may still be starting (services are up
        # before its constructor has finished): the start-up timeout applies
        response = self.answered(lambda: client.call_async(Trigger.Request()),
                                 f"the {name} node to answer {verb}", verb in IDEMPOTENT_VERBS)
        if not response.success:
            raise SmaError(f"{name} {verb} refused: {response.message}")
        return response.message

    def answered(self, send, what: str, resend: bool):
        """The result of the request ``send()`` makes. An idempotent request (``resend``) is
        sent again every RESEND_S: a client can see a service ready before the server has
        matched the client's response reader, and that response is then lost (seen: a reset
        and a set_parameters never answered in 60 s). Only the answer to the last request sent
        counts: a service serves one client's requests in the order sent, so that answer means
        no earlier copy is still on its way (a late answer to an earlier copy, taken as the
        answer, would let a run start with a copied reset still to come, which then clears
        the controller's half-received step 0). The start-up timeout applies."""
        futures = [send()]
        deadline = time.monotonic() + self.rig.ready_timeout
        while True:
            left = deadline - time.monotonic()
            try:
                return self.await_answer(futures[-1], what,
                                         max(min(left, RESEND_S) if resend else left, 0.0))
            except PeerTimeout:
                if time.monotonic() >= deadline or not resend:
                    raise PeerTimeout(f"timed out after {self.rig.ready_timeout:g} s waiting "
                                      f"for {what}") from None
                futures.append(send())

    def set_controller(self, params: ControllerParams) -> None:
        """Set the controller node's parameters (any plug-in: its names from the schema)."""
        self.spin(lambda: self.parameters.services_are_ready(),
                  "the controller's parameter services", self.rig.ready_timeout)
        values = params.as_dict() if isinstance(params, ControllerParams) else vars(params)
        request = [Parameter(name, value=float(value)) for name, value in values.items()]
        answer = self.answered(lambda: self.parameters.set_parameters(request),
                               "the controller to set its parameters", resend=True)
        for result in answer.results:
            if not result.successful:
                raise SmaError(f"controller refused the parameters {params}: {result.reason}")

    def peers(self) -> dict:
        """Per node: (publishers, subscriptions) -> the endpoint count each must see; a
        recorder in process (``Rig.attach_recorder``) is no DDS reader: one fewer on each."""
        if self.recorder is None or not self.recorder.in_process:
            return PEERS
        return {name: ({topic: n - 1 for topic, n in writes.items()}, reads)
                for name, (writes, reads) in PEERS.items()}

    def connected(self) -> bool:
        """Every node (and the recorder) sees every peer it needs, from its own side, and
        every writer that reports its readers has matched each of the rig's
        (``readers_matched``)."""
        need = self.peers()
        if self.rig.mode != "lockstep":  # no /clock
            need = {name: tuple({topic: n for topic, n in side.items() if topic != "clock"}
                                for side in sides) for name, sides in need.items()}
        if not all(sees_peers(self.status.get(name), sides) for name, sides in need.items()):
            return False
        if not readers_matched(self.rig_readers()):
            return False
        return all(s.get_publisher_count() >= 1 for s in rig_subscriptions(self.recorder)
                   if self.rig.mode == "lockstep" or s.topic_name != self.rig.clock_topic)

    def rig_readers(self) -> list[dict]:
        """Every node's status and ``other_readers``: what ``readers_matched`` checks."""
        return [*self.status.values(), *self.other_readers()]

    def other_readers(self) -> list[dict]:
        """The rig's readers whose status this node does not subscribe, as
        ``readers_matched`` takes them (node and reads): the in-process recorder."""
        return [{"node": self.recorder.get_fully_qualified_name(),
                 "reads": reads_of(self.recorder)}]

    def wait_connected(self) -> None:
        """Spin until ``connected``; a timeout names the first reader still unmatched."""
        try:
            self.spin(self.connected, "every node to discover its peers", self.rig.ready_timeout)
        except PeerTimeout as error:
            reason = unmatched_reader(self.rig_readers())
            raise PeerTimeout(f"{error} ({reason})" if reason else str(error)) from None

    def open_recorder(self, bag: str | Path, params: ControllerParams) -> BagWriter:
        """Record the next run to ``bag``: the rig's one recorder, made at its first run and
        given a new bag by ``begin`` at every other (a node made per run costs native memory,
        ~140 kB a run, and a discovery round every time; and in a composed rig a destroyed
        reader stays matched to this process's keep-all writers in Fast DDS, which then
        block once they hold 5,000 samples)."""
        if self.recorder is None:
            stamp = "step" if self.rig.mode == "lockstep" else "receipt"
            # a status from before names the readers of any recorder before (same name): only
            # statuses sent after this one's readers exist count
            self.status.clear()
            self.recorder = RecorderNode(
                path=str(bag), run_config=self.describe(params), keep=True,
                in_process=self.rig.records_in_process(),
                namespace=self.rig.namespace, context=self.rig.context,
                parameter_overrides=[Parameter("stamp", value=stamp)],
                cli_args=["--ros-args", "-r", f"{topics.CLOCK}:={self.rig.clock_topic}"])
            # its failures are raised by the rig (one line); its progress is not news
            self.recorder.get_logger().set_level(LoggingSeverity.FATAL)
            self.recorder.bring_up()  # in this process: configured and activated at once
            self.executor.add_node(self.recorder)
            self.rig.attach_recorder(self.recorder)
        else:
            self.recorder.begin(str(bag), self.describe(params))
        self.recorder.live = self.rig.live
        return self.recorder.writer

    def end_recording(self, finished_ok: bool) -> None:
        """Finish the bag; after a failed run the recorder is dropped (a fresh one next time:
        no message of this run can come late into the next bag). A signal meanwhile waits
        until the bag is finished (outside ``deferred`` it is raised on whatever line runs)."""
        with lifetime.deferred():
            if finished_ok:
                self.recorder.close()
            elif self.recorder is not None:
                self.drop_recorder()  # finishes the bag (unless the disk is full)

    def run_realtime(self, params: ControllerParams, bag: str | Path) -> dict:
        """One realtime run (nodes in ``mode:=realtime``), recorded at receipt times to
        ``bag``; the plant's period statistics, also stored in the bag's run record."""
        config = self.rig.config.with_controller(params)
        check_new_folder(bag, "bag")
        finished_ok = False
        try:
            self.prepare(params)
            with lifetime.deferred():
                self.open_recorder(bag, params)
            self.wait_connected()
            self.rig.ready_timeout = self.rig.timeout
            self.status.pop("plant", None)
            self.call("reference", "start")
            self.call("plant", "start")

            def finished() -> bool:
                status = self.status.get("plant", {})
                if status.get("state") == "failed":
                    raise PeerTimeout(f"run failed: {status['detail']}")
                return status.get("state") == "done"

            self.spin(finished, "the realtime run to finish",
                      config.reference.duration_ns * 1e-9 * 2 + self.rig.timeout, poll=0.25)
            drained = time.monotonic() + 0.2  # the last samples on their way to the recorder
            self.spin(lambda: time.monotonic() > drained, "the recorder", self.rig.timeout)
            stats = self.status["plant"]["realtime"]
            self.recorder.writer.add_metadata(  # values as JSON
                "sma_nodes.realtime", {k: json.dumps(v) for k, v in stats.items()})
            finished_ok = True
        finally:
            self.end_recording(finished_ok)
        counts = dict(self.recorder.counts) if self.recorder is not None else {}
        return {"mode": "realtime", "timing": self.rig.timing, "priority": self.rig.priority,
                "bag": str(bag),
                "messages": counts, "realtime": stats}

    def describe(self, params: ControllerParams) -> dict:
        """The run's configuration as the bag records it."""
        return self.rig.config.with_controller(params).describe()

    def prepare(self, params: ControllerParams) -> None:
        """Set the controller up for a run (unless another node plays it) and reset every
        node."""
        if self.rig.controller is None:
            self.set_controller(params)
        for name in ("controller", "reference", "plant"):
            self.call(name, "reset")
        if self.rig.live is not None:  # the view starts again at step 0
            self.rig.live.reset()

    def run(self, params: ControllerParams, bag: str | Path | None) -> RunResult:
        scratch = None
        if bag is None:
            scratch = Path(tempfile.mkdtemp(prefix="sma_rig_bag_"))
            bag = scratch / "run"
        else:
            check_new_folder(bag, "bag")
        existed = Path(bag).exists()
        started = writer = None
        finished_ok = False
        try:
            # the nodes answer first: a node that refuses its parameters leaves no bag behind
            if not self.checked:
                self.check_attached()
            self.prepare(params)
            # a signal meanwhile comes once the new bag is the recorder's (finished below)
            with lifetime.deferred():
                writer = self.open_recorder(bag, params)
            self.wait_connected()
            self.rig.ready_timeout = self.rig.timeout  # up: from now on every wait is short
            self.status.pop("plant", None)
            started = time.perf_counter()
            self.call("plant", "start")
            self.wait_for_end()
            wall = time.perf_counter() - started
            finished_ok = True
        finally:
            with lifetime.deferred():  # a signal meanwhile waits until the clean-up is done
                self.end_recording(finished_ok)
                if writer is not None and started is None and scratch is None:
                    # failed before the run began: the empty bag made here goes too
                    writer.file_path.unlink(missing_ok=True)
                    (writer.folder / "metadata.yaml").unlink(missing_ok=True)
                    if not existed:
                        remove_if_empty(writer.folder)
                if scratch is not None:
                    shutil.rmtree(scratch, ignore_errors=True)
        values = self.recorder.values
        trajectory = Trajectory(np.array(values[topics.CLOCK], dtype=np.int64),
                                np.array(values[topics.REFERENCE]),
                                np.array(values[topics.CONTRACTION]),
                                np.array(values[topics.TEMPERATURE]),
                                np.array(values[topics.CURRENT]),
                                *(np.array(values[key]) if values[key] else None
                                  for key in topics.WIRE_SIGNALS))
        scored = trajectory.scored(self.rig.config.bench.sensors.score)
        accumulator = CostAccumulator(self.rig.config.reference)
        accumulator.feed(trajectory.t_ns, trajectory.reference, scored)
        steps = len(trajectory) - 1
        response = step_response(trajectory.t_ns, trajectory.reference, scored)
        return RunResult(accumulator.result().with_response(response), steps,
                         float(trajectory.t_ns[-1]) * 1e-9, wall, trajectory, response)

    def wait_for_end(self) -> None:
        """Spin until the plant reports the run done and the recorder has written it all."""
        progress = [0, time.monotonic()]

        def finished() -> bool:
            if self.recorder.error:
                raise BagError(f"recording {self.recorder.writer.folder} failed: "
                               f"{self.recorder.error}")
            state = self.status.get("plant", {}).get("state")
            if state == "failed":
                raise PeerTimeout(f"run failed: {self.status['plant']['detail']} "
                                  f"({self.stall()})")
            count = self.recorder.counts[topics.CURRENT]
            if count != progress[0]:
                progress[:] = [count, time.monotonic()]
            elif time.monotonic() - progress[1] > self.rig.timeout:
                raise PeerTimeout(f"no progress for {self.rig.timeout:g} s at step "
                                  f"{count}: a node is stuck or gone ({self.stall()})")
            # the plant's done says how many steps the run has (samples: one more): every
            # subscription may still be short by the same count then (they lag alike)
            steps = self.status.get("plant", {}).get("steps")
            return (state == "done" and self.recorder.complete()
                    and (steps is None or len(self.recorder.clock_times) == steps + 1))

        self.spin_to_end(finished)

    def spin_to_end(self, finished) -> None:
        """Spin until ``finished()``: while the plant runs, checking every 0.25 s (its done
        wakes the spin); then often, as the last samples reach the recorder."""
        def ended() -> bool:
            return self.status.get("plant", {}).get("state") in ("done", "failed")

        self.spin(lambda: finished() or ended(), "the run to finish", timeout=1e9, poll=0.25)
        self.spin(finished, "the run to finish", timeout=1e9, poll=0.005)

    def stall(self) -> str:
        """Where a stalled lockstep run stands, as each side last reported it: the step the
        plant waits on, what the controller answered and holds, what the recorder got."""
        parts = []
        plant = self.status.get("plant", {})
        if "step" in plant:
            parts.append(f"plant last reported {plant.get('state')} at step {plant['step']}")
        controller = self.status.get("controller", {})
        if "answered" in controller:
            holding = ", ".join(f"{k} {n}" for k, n in controller["holding"].items())
            parts.append(f"controller last reported {controller['answered']} answered, "
                         f"holding {holding}")
        recorded = ", ".join(f"{topic.rsplit('/', 1)[-1]} {n}"
                             for topic, n in self.recorder.counts.items())
        return "; ".join([*parts, f"recorded {recorded}"])

    def drop_recorder(self) -> None:
        self.recorder.close()  # the bag first, whatever becomes of the node
        self.rig.detach_recorder(self.recorder)
        self.executor.remove_node(self.recorder)
        self.recorder.destroy_node()
        self.recorder = None

    def destroy(self) -> None:
        if self.recorder is not None:
            self.drop_recorder()
        self.executor.shutdown()
        self.node.destroy_node()
