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
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from std_msgs.msg import String
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.core import ControllerParams, CostAccumulator, RunConfig, RunResult, Trajectory
from sma_nodes.core.timing import TIMINGS
from sma_nodes.errors import ParameterError, PeerTimeout, SmaError
from sma_nodes.nodes.base import EXECUTORS, STATUS_QOS, make_executor
from sma_nodes.nodes.config import MODES, PEER_TIMEOUT_S, node_parameters
from sma_nodes.nodes.recorder import RecorderNode

NODES = ("plant", "controller", "reference")
_counter = itertools.count()


def _ros_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


class Rig:
    """Three node processes under a private namespace plus an in-process client/recorder."""

    client_executor = "events"  # what the in-process client and recorder spin

    def __init__(self, config: RunConfig, executor: str = "events", timeout: float = 10.0,
                 namespace: str | None = None, log_dir: Path | None = None,
                 spawn: bool = True, startup_timeout: float = 60.0,
                 controller: tuple[str, dict] | None = None, mode: str = "lockstep",
                 timing: str = "thread", priority: int = 0) -> None:
        """``executor`` is the rclpy executor the node processes spin (``events`` or
        ``single``). ``spawn=False`` attaches to plant/controller/reference nodes already
        running under ``namespace`` (started with ``ros2 run``) instead of starting them.
        ``controller`` = (node module, its parameters) starts another node of
        ``sma_nodes.nodes`` in the PID controller's place (renamed ``controller``; e.g. the
        ``exciter`` of ``sma-rig excite``); the rig then sets no gains.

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
        self.clock_topic = f"{self.namespace}/clock" if spawn else topics.CLOCK
        self.log_dir = Path(log_dir or tempfile.mkdtemp(prefix="sma_rig_logs_"))
        self.processes: dict[str, subprocess.Popen] = {}
        self.controller = controller
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.
                   SignalHandlerOptions.NO)
        self.client = None
        try:
            parameters = node_parameters(config, mode)
            parameters["plant"]["timeout"] = self.timeout
            if controller is not None:
                parameters["controller"] = controller[1]
            if mode == "realtime":
                parameters["plant"].update(timing=timing, priority=priority)
            if spawn:
                self.start_nodes(parameters, executor,
                                 controller[0] if controller is not None else None)
            self.client = _Client(self)
        except BaseException:
            self.close()
            raise

    def start_nodes(self, parameters: dict[str, dict], executor: str,
                    controller_module: str | None = None) -> None:
        """Start plant, controller and reference (as processes; a ``ComposedRig`` builds them
        in this process instead); ``controller_module`` plays the controller."""
        for name in NODES:
            module = controller_module if controller_module and name == "controller" else name
            self._spawn(name, {**parameters[name], "executor": executor}, module)

    def _spawn(self, name: str, parameters: dict, module: str | None = None) -> None:
        command = [sys.executable, "-m", f"sma_nodes.nodes.{module or name}", "--ros-args",
                   "-r", f"__ns:={self.namespace}", "-r", f"{topics.CLOCK}:={self.clock_topic}",
                   "--log-level", "warn"]
        if module not in (None, name):
            command += ["-r", f"__node:={name}"]  # plays the role of ``name`` in the rig
        for key, value in parameters.items():
            command += ["-p", f"{key}:={_ros_value(value)}"]
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - owned by the process
        self.processes[name] = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL)

    def check_processes(self) -> None:
        for name, process in self.processes.items():
            code = process.poll()
            if code is not None:
                tail = (self.log_dir / f"{name}.log").read_text(errors="replace")[-400:]
                raise SmaError(f"the {name} node exited with status {code}: {tail.strip()}")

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

    def close(self) -> None:
        """SIGINT every node, wait, kill what is left; shut the client down."""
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
        if self.client is not None:
            self.client.destroy()
            self.client = None
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Client:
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
        for name in NODES:
            self.node.create_subscription(
                String, f"{name}/status", lambda message, name=name: self.on_status(name, message),
                STATUS_QOS)
        self.services = {(name, verb): self.node.create_client(Trigger, f"{name}/{verb}")
                         for name in NODES for verb in ("reset", "start")
                         if verb == "reset" or name != "controller"}
        self.parameters = AsyncParameterClient(self.node, f"{rig.namespace}/controller")
        self.executor.add_node(self.node)
        self.recorder = None
        self.checked = not rig.attached

    def check_attached(self) -> None:
        """Nodes started elsewhere must be set up for this rig's run: their run parameters
        (mode, reference, scheme, wire, surface, limits, the controller plug-in; those they
        declare) are compared with the config's, since a mismatch would record and score
        another run than the one asked."""
        expected = node_parameters(self.rig.config)
        mismatches = []
        expected["controller"] = {"controller": expected["controller"]["controller"]}
        for name in ("plant", "reference", "controller"):
            wanted = {k: v for k, v in expected[name].items() if k != "use_sim_time"}
            client = AsyncParameterClient(self.node, f"{self.rig.namespace}/{name}")
            self.spin(client.services_are_ready, f"the {name} node's parameter services",
                      self.rig.ready_timeout)
            future = client.get_parameters(list(wanted))
            self.spin(future.done, f"the {name} node's parameters", self.rig.timeout)
            for (key, want), value in zip(wanted.items(), future.result().values):
                have = parameter_value_to_python(value)
                if have is not None and have != want:
                    mismatches.append(f"{name} {key} = {have!r} (the run: {want!r})")
        if mismatches:
            raise SmaError(f"the nodes under {self.rig.namespace} are set up for another run: "
                           f"{'; '.join(mismatches)}")
        self.checked = True

    def spin(self, until, what: str, timeout: float, poll: float = 0.02) -> None:
        """Spin until ``until()`` holds; PeerTimeout naming ``what`` after ``timeout`` s.

        The executor runs uninterrupted for ``poll`` seconds between checks (the recorder's
        callbacks must not wait on Python checks); a finished run wakes it early.
        """
        deadline = time.monotonic() + timeout
        while not until():
            if time.monotonic() > deadline:
                raise PeerTimeout(f"timed out after {timeout:g} s waiting for {what}")
            self.rig.check_processes()
            if self.wake.done():
                self.wake = Future()
            self.executor.spin_until_future_complete(self.wake, timeout_sec=poll)

    def on_status(self, name: str, message) -> None:
        self.status[name] = json.loads(message.data)
        if self.status[name]["state"] in ("done", "failed") and not self.wake.done():
            self.wake.set_result(True)

    def call(self, name: str, verb: str) -> str:
        client = self.services[(name, verb)]
        self.spin(client.service_is_ready, f"the {name} node's {verb} service",
                  self.rig.ready_timeout)
        future = client.call_async(Trigger.Request())
        self.spin(future.done, f"the {name} node to answer {verb}", self.rig.timeout)
        response = future.result()
        if not response.success:
            raise SmaError(f"{name} {verb} refused: {response.message}")
        return response.message

    def set_controller(self, params: ControllerParams) -> None:
        """Set the controller node's parameters (any plug-in: its names from the schema)."""
        self.spin(lambda: self.parameters.services_are_ready(),
                  "the controller's parameter services", self.rig.ready_timeout)
        values = params.as_dict() if isinstance(params, ControllerParams) else vars(params)
        future = self.parameters.set_parameters(
            [Parameter(name, value=float(value)) for name, value in values.items()])
        self.spin(future.done, "the controller to set its parameters", self.rig.timeout)
        for result in future.result().results:
            if not result.successful:
                raise SmaError(f"controller refused the parameters {params}: {result.reason}")

    def connected(self) -> bool:
        """Every node (and the recorder) sees every peer it needs, from its own side."""
        need = {"plant": ({topics.CONTRACTION: 2, topics.TEMPERATURE: 1, "clock": 3},
                          {topics.CURRENT: 1}),
                "controller": ({topics.CURRENT: 2}, {topics.REFERENCE: 1,
                                                    topics.CONTRACTION: 1, "clock": 1}),
                "reference": ({topics.REFERENCE: 2}, {"clock": 1})}
        if self.rig.mode != "lockstep":  # no /clock
            need = {name: tuple({topic: n for topic, n in side.items() if topic != "clock"}
                                for side in sides) for name, sides in need.items()}
        for name, (publishers, subscriptions) in need.items():
            status = self.status.get(name)
            if status is None:
                return False
            for side, wanted in (("publishers", publishers), ("subscriptions", subscriptions)):
                counts = {topic.rstrip("/").split("/")[-1]: n
                          for topic, n in status[side].items()}
                if any(counts.get(topic, 0) < n for topic, n in wanted.items()):
                    return False
        return all(s.get_publisher_count() >= 1 for s in self.recorder.subscriptions
                   if not s.topic_name.startswith("/parameter_events")
                   and (self.rig.mode == "lockstep" or s.topic_name != self.rig.clock_topic))

    def open_recorder(self, bag: str | Path, config: RunConfig) -> None:
        if self.recorder is None:
            # one recorder for the rig's life, a new bag per run: a reader destroyed while a
            # writer of this process (a composed rig) is matched to it stays matched in
            # Fast DDS, and the keep-all writer then blocks once its 5,000 samples are taken
            stamp = "step" if self.rig.mode == "lockstep" else "receipt"
            self.recorder = RecorderNode(
                path=str(bag), run_config=config.describe(), keep=True,
                namespace=self.rig.namespace, context=self.rig.context,
                parameter_overrides=[Parameter("stamp", value=stamp)],
                cli_args=["--ros-args", "-r", f"{topics.CLOCK}:={self.rig.clock_topic}"])
            self.executor.add_node(self.recorder)
        else:
            self.recorder.restart(str(bag), config.describe())

    def run_realtime(self, params: ControllerParams, bag: str | Path) -> dict:
        """One realtime run (nodes in ``mode:=realtime``), recorded at receipt times to
        ``bag``; the plant's period statistics, also stored in the bag's run record."""
        config = self.rig.config.with_controller(params)
        self.open_recorder(bag, config)
        try:
            self.set_controller(params)
            for name in ("controller", "reference", "plant"):
                self.call(name, "reset")
            self.spin(self.connected, "every node to discover its peers", self.rig.ready_timeout)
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
            self.recorder.writer.add_record("realtime", stats)
        finally:
            self.recorder.close()
        return {"mode": "realtime", "timing": self.rig.timing, "priority": self.rig.priority,
                "bag": str(bag),
                "messages": dict(self.recorder.counts), "realtime": stats}

    def run(self, params: ControllerParams, bag: str | Path | None) -> RunResult:
        config = self.rig.config.with_controller(params)
        scratch = None
        if bag is None:
            scratch = Path(tempfile.mkdtemp(prefix="sma_rig_bag_"))
            bag = scratch / "run"
        self.open_recorder(bag, config)
        try:
            if not self.checked:
                self.check_attached()
            if self.rig.controller is None:
                self.set_controller(params)
            for name in ("controller", "reference", "plant"):
                self.call(name, "reset")
            self.spin(self.connected, "every node to discover its peers", self.rig.ready_timeout)
            self.rig.ready_timeout = self.rig.timeout  # up: from now on every wait is short
            self.status.pop("plant", None)
            started = time.perf_counter()
            self.call("plant", "start")
            progress = [0, time.monotonic()]

            def finished() -> bool:
                state = self.status.get("plant", {}).get("state")
                if state == "failed":
                    raise PeerTimeout(f"run failed: {self.status['plant']['detail']}")
                count = self.recorder.counts[topics.CURRENT]
                if count != progress[0]:
                    progress[:] = [count, time.monotonic()]
                elif time.monotonic() - progress[1] > self.rig.timeout:
                    raise PeerTimeout(f"no progress for {self.rig.timeout:g} s at step "
                                      f"{count}: a node is stuck or gone")
                return state == "done" and self.recorder.pending() == 0 and (
                    self.recorder.counts[topics.CURRENT] == len(self.recorder.clock_times))

            self.spin(finished, "the run to finish", timeout=1e9, poll=0.25)
            wall = time.perf_counter() - started
        finally:
            self.recorder.close()
            if scratch is not None:
                shutil.rmtree(scratch, ignore_errors=True)
        values = self.recorder.values
        trajectory = Trajectory(np.array(values[topics.CLOCK], dtype=np.int64),
                                np.array(values[topics.REFERENCE]),
                                np.array(values[topics.CONTRACTION]),
                                np.array(values[topics.TEMPERATURE]),
                                np.array(values[topics.CURRENT]))
        accumulator = CostAccumulator(config.reference)
        accumulator.feed(trajectory.t_ns, trajectory.reference, trajectory.contraction)
        steps = len(trajectory) - 1
        return RunResult(accumulator.result(), steps, float(trajectory.t_ns[-1]) * 1e-9, wall,
                         trajectory)

    def destroy(self) -> None:
        if self.recorder is not None:
            self.executor.remove_node(self.recorder)
            self.recorder.destroy_node()
        self.executor.shutdown()
        self.node.destroy_node()


def make_rig(config: RunConfig, compose: bool = False, **options) -> Rig:
    """A process rig, or (``compose``) a composed one (``compose.ComposedRig``)."""
    if compose:
        if options.get("spawn") is False:
            raise SmaError("--attach runs on nodes started elsewhere: it cannot --compose")
        from sma_nodes.compose import ComposedRig

        return ComposedRig(config, **options)
    return Rig(config, **options)


def run_graph(config: RunConfig, bag: str | Path | None = None, executor: str = "events",
              timeout: float = 10.0, attach: str | None = None,
              compose: bool = False) -> RunResult:
    """One run through the ROS graph, recorded to ``bag`` if given: on three node processes
    started for it, on the nodes already running under the namespace ``attach``, or
    (``compose``) on the nodes built in this process."""
    with make_rig(config, compose, executor=executor, timeout=timeout, namespace=attach,
                  spawn=attach is None) as rig:
        return rig.run(bag=bag)


def run_realtime(config: RunConfig, bag: str | Path, timing: str = "thread",
                 priority: int = 0, executor: str = "events", timeout: float = 10.0,
                 compose: bool = False) -> dict:
    """One realtime run of ``config``'s reference (nodes on the wall clock, the plant paced by
    ``timing``), recorded to ``bag``: the plant's period statistics."""
    with make_rig(config, compose, executor=executor, timeout=timeout, mode="realtime",
                  timing=timing, priority=priority) as rig:
        return rig.run_realtime(bag=bag)
