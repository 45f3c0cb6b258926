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

"""``recorder``: writes the rig's topics (``/clock``, ``reference``, ``current``,
``contraction``, ``temperature``) to a rosbag2/MCAP bag.

Lockstep: the k-th message of every topic belongs to the k-th ``/clock`` tick and is logged at
that sim time, exactly. Realtime: messages are logged at their time of receipt. The file is
finished (summary, ``metadata.yaml``) by ``~/stop`` or at shutdown; a recorder killed before
that leaves a file from which ``sma-rig bag recover`` rebuilds a complete bag (at most the chunk
being filled, 64 KiB or ~1,500 messages, is lost).

The run record (``sma_nodes.run``: ``RunConfig.describe()``) that makes a bag scorable is the
``run_config`` parameter (JSON), or the file ``run_config_file`` names, or - started by hand with
neither - learned from the graph when the first message arrives: the parameters of the
``plant``, ``reference`` and (for the gains) ``controller`` nodes of the recorder's namespace,
read through their parameter services and turned into a config by ``nodes.config``.
"""

from __future__ import annotations

import json
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.bags.live import LiveView
from sma_nodes.bags.writer import BagWriter
from sma_nodes.core import RunConfig
from sma_nodes.core import controllers as registry
from sma_nodes.errors import ParameterError, SmaError
from sma_nodes.nodes import config as node_config
from sma_nodes.nodes.base import DATA_QOS, RigNode, clock_ns_of, float64_of, run

MESSAGE_TYPES = {topics.CLOCK: Clock, **dict.fromkeys(topics.SIGNALS, Float64),
                 **dict.fromkeys(topics.WIRE_SIGNALS, Float64)}


class RecorderNode(RigNode):
    def __init__(self, path: str | None = None, run_config: dict | None = None,
                 keep: bool = False, in_process: bool = False, **kwargs) -> None:
        self.destroyed = False
        super().__init__("recorder", **kwargs)
        self.declare("path", path or "", "bag folder to write (must not exist or be empty)")
        self.declare("run_config", json.dumps(run_config) if run_config else "",
                     "the run's configuration as JSON (RunConfig.describe(), stored in the bag "
                     "as its run record); quote it: -p \"run_config:='{...}'\"; empty: "
                     "learned from the rig's nodes")
        self.declare("run_config_file", "", "a JSON file with the run's configuration (instead "
                     "of run_config)")
        self.declare("learn_timeout", 10.0, "seconds to wait for the rig's parameter services "
                     "when learning the run record", 0.1, 3600.0)
        # read once: it was a parameter lookup for every message recorded
        self.by_receipt = self.declare(
            "stamp", "step", "step: log each message at the sim time of its step (lockstep); "
            "receipt: at its time of arrival", choices=("step", "receipt"),
            read_only=True) == "receipt"
        if not self.param("path"):
            raise ValueError("recorder: parameter 'path' (the bag folder) is required")
        self.keep = keep
        self.live: LiveView | None = None  # a live view fed what is written (sma-rig --live)
        self.writer: BagWriter | None = None
        self.record = self.given_record()
        self.learning: dict | None = None
        self.open(self.param("path"))
        # in process (the composed rig's lockstep runs): no subscriptions; the components
        # hand it what they publish (``readers``, ``RigNode.tap``)
        self.in_process = in_process
        for key, kind in () if in_process else MESSAGE_TYPES.items():
            self.create_subscription(kind, key, lambda raw, key=key: self.on_message(key, raw),
                                     DATA_QOS, raw=True)
        self.create_service(Trigger, "~/stop", self.on_stop)

    def begin(self, path: str, run_config: dict | None = None) -> None:
        """Finish the current bag and record into a new one at ``path`` (the rig's recorder
        serves every run of a rig, one bag each)."""
        self.close()
        parameters = [Parameter("path", value=path)]
        if run_config is not None:
            parameters.append(Parameter("run_config", value=json.dumps(run_config)))
        self.set_parameters(parameters)
        self.record = self.given_record()
        self.learning = None
        self.open(path)

    def given_record(self) -> dict | None:
        """The run record from ``run_config`` or ``run_config_file`` (validated), if given."""
        text, file = self.param("run_config"), self.param("run_config_file")
        name = "run_config"
        if file:
            name = "run_config_file"
            try:
                text = Path(file).read_text(encoding="utf-8")
            except OSError as error:
                raise ParameterError(name, file, f"cannot be read ({error.strerror})") from None
        if not text:
            return None
        try:
            record = json.loads(text)
        except ValueError as error:
            raise ParameterError(name, file or text[:60], f"is not JSON ({error})") from None
        if not isinstance(record, dict) or not isinstance(record.get("reference"), dict):
            raise ParameterError(name, file or text[:60], "must be a JSON object with a "
                                 "'reference' (RunConfig.describe())")
        return record

    def open(self, path: str) -> None:
        self.error: str | None = None  # why writing stopped (disk full): the run fails with it
        self.dropped = 0  # messages that came after their bag was finished, until the next
        if self.state == "failed":  # a new bag after a failed one
            self.set_state("idle")
        self.queues = {key: deque() for key in topics.RECORDED}
        self.values = {key: [] for key in topics.RECORDED}
        self.clock_times: list[int] = []
        self.counts = dict.fromkeys(topics.RECORDED, 0)
        namespace = self.get_namespace()
        clock_topic = self.resolve_topic_name(topics.CLOCK)
        self.writer = BagWriter(Path(path), config=self.record, namespace=namespace,
                                clock_topic=clock_topic)

    # -- learning the run record from the graph

    def learn(self) -> None:
        """Ask the rig's nodes for their parameters (asynchronously; ``on_tick`` goes on)."""
        self.learning = {"clients": {name: AsyncParameterClient(self, name)
                                     for name in ("plant", "reference", "controller")},
                         "values": {}, "pending": set(), "since": self.steady_now()}
        self.on_tick()

    @staticmethod
    def steady_now() -> float:
        return time.monotonic()

    def on_tick(self) -> None:
        state = self.learning
        if (state is None or self.destroyed or self.writer is None or self.writer.closed
                or self.writer.has_record):
            return
        for name, client in state["clients"].items():
            if name in state["values"] or name in state["pending"]:
                continue
            if client.services_are_ready():
                state["pending"].add(name)
                future = client.list_parameters()
                future.add_done_callback(lambda f, name=name: self.on_listed(name, f))
        waited = self.steady_now() - state["since"]
        needed = {"plant", "reference"}
        done = needed <= set(state["values"])
        if done and ("controller" in state["values"] or waited > self.param("learn_timeout")):
            self.store_learned()
        elif waited > self.param("learn_timeout") and not state.get("warned"):
            state["warned"] = True
            self.get_logger().warning(
                f"no run record: the {sorted(needed - set(state['values']))} node(s) under "
                f"{self.get_namespace()} did not answer within {self.param('learn_timeout')} s "
                "(give run_config to score the bag with its record)")

    def on_listed(self, name: str, future) -> None:
        names = list(future.result().result.names)
        fetch = self.learning["clients"][name].get_parameters(names)
        fetch.add_done_callback(lambda f: self.on_values(name, names, f))

    def on_values(self, name: str, names: list[str], future) -> None:
        values = [parameter_value_to_python(v) for v in future.result().values]
        self.learning["values"][name] = dict(zip(names, values, strict=True))
        self.learning["pending"].discard(name)
        self.on_tick()

    def store_learned(self) -> None:
        learned = self.learning["values"]
        plant = {**learned["reference"], **learned["plant"]}
        controller = None
        if "controller" in learned:
            values = learned["controller"]
            try:
                for module in filter(None, (m.strip() for m in
                                            str(values.get("plugins") or "").split(","))):
                    registry.load_plugin(module)
                controller = node_config.controller_from(values)
            except (ImportError, KeyError, SmaError, ValueError) as error:
                self.get_logger().warning(f"run record without the controller ({error})")
        try:
            run = RunConfig(reference=node_config.reference_from(plant),
                            scheme=node_config.scheme_from(plant),
                            wire=node_config.wire_from(plant),
                            surface=node_config.surface_from(plant),
                            limits=node_config.limits_from(plant),
                            bench=node_config.bench_from(plant),
                            **({"controller": controller} if controller is not None else {}))
        except (KeyError, SmaError, ValueError) as error:
            self.get_logger().error(f"no run record: the rig's parameters do not make a run "
                                    f"({error})")
            self.learning = None
            return
        config = run.describe()
        if controller is None:  # none answered (or an unknown one): a record without it
            config.pop("controller", None)
        sources = ", ".join(f"{self.get_namespace().rstrip('/')}/{n}" for n in sorted(learned))
        self.writer.add_run_record(config, {"source": f"learned from {sources}"})
        self.record = config
        self.learning = None
        self.get_logger().info(f"run record learned from {sources}")

    def readers(self) -> dict[str, Callable[[bytes], None]]:
        """Per recorded topic (its resolved name), what takes its messages in process (from
        the thread that spins this node: the composed rig's lockstep runs)."""
        return {self.writer.topic_names[key]: (lambda raw, key=key: self.on_message(key, raw))
                for key in MESSAGE_TYPES}

    def on_message(self, key: str, raw: bytes) -> None:
        if self.writer.closed:  # a late message of a finished run: never in the next bag
            self.dropped += 1
            self.warn_once("closed", f"a {key} message after the bag was finished: dropped")
            return
        if self.error:
            return
        if self.record is None and self.learning is None and not self.keep:
            self.learn()
        self.counts[key] += 1
        try:
            if self.by_receipt:
                self.write(key, self.get_clock().now().nanoseconds, raw)
                return
            if key == topics.CLOCK:
                self.clock_times.append(clock_ns_of(raw))
            self.queues[key].append(raw)
            self.flush(None if key == topics.CLOCK else key)
        except OSError as error:  # disk full, file too large: one line, not a callback stack
            self.error = f"{self.writer.file_path}: {error.strerror or error}"
            self.get_logger().error(f"recording stopped: {self.error}")

    def flush(self, only: str | None = None) -> None:
        """Write every queued message (of topic ``only``; None: of every topic, as after a clock
        tick) whose step's clock tick has arrived. Only a tick can release another topic's
        queue: after each flush a queue is empty or waits for a tick."""
        for key, queue in ((only, self.queues[only]),) if only else self.queues.items():
            written = self.counts[key] - len(queue)
            while queue and written < len(self.clock_times):
                self.write(key, self.clock_times[written], queue.popleft())
                written += 1

    def write(self, key: str, t_ns: int, raw: bytes) -> None:
        if self.state == "failed":
            return
        try:
            self.writer.write(key, t_ns, raw)
        except OSError as error:  # disk full, file system gone: stop recording, say why
            self.error = self.error or f"{self.writer.file_path}: {error.strerror or error}"
            self.fail(error)
            return
        if self.live is not None and key in topics.SIGNALS:  # not /clock, not wire/*
            self.live.write(key, t_ns, raw)
        if self.keep:
            self.values[key].append(t_ns if key == topics.CLOCK
                                    else float64_of(raw))

    def pending(self) -> int:
        return sum(len(q) for q in self.queues.values())

    def complete(self) -> bool:
        """Lockstep: every topic has one message per /clock tick, all written (a subscription
        may lag the others under load: the run is only recorded once all have caught up); the
        wire's true state too, unless none came (a plant that does not publish it)."""
        ticks = len(self.clock_times)
        return (self.pending() == 0 and all(self.counts[key] == ticks for key in topics.SIGNALS)
                and all(self.counts[key] in (0, ticks) for key in topics.WIRE_SIGNALS))

    def fail(self, error: OSError) -> None:
        message = (f"recording stopped: cannot write {self.writer.file_path} ({error.strerror}); "
                   f"`sma-rig bag recover {self.writer.folder}` rebuilds what was written")
        self.get_logger().error(message)
        self.set_state("failed", message)

    def close(self) -> None:
        if self.writer is not None and not self.writer.closed:
            try:
                self.writer.close()
            except OSError as error:  # the disk is still full: the file stays unfinished
                self.error = self.error or f"{self.writer.file_path}: {error.strerror or error}"
                self.fail(error)
                return
            self.get_logger().info(f"bag written: {self.writer.folder} "
                                   f"({sum(self.writer.counts.values())} messages)")
            self.publish_diagnostics()  # a change of state: the bag is finished

    def publish_status(self, **extra) -> None:
        if self.destroyed:  # the events executor may still fire a removed node's timer once
            return
        super().publish_status(messages=self.counts, run_record=self.record is not None,
                               **extra)

    def headline(self) -> str:
        if self.state == "failed":
            return super().headline()
        if self.error:
            return f"recording stopped: {self.error}"
        written = sum(self.writer.counts.values())
        if self.writer.closed:
            return f"bag finished: {self.writer.folder} ({written} messages)"
        return f"recording {self.writer.folder}: {written} messages"

    def problems(self) -> list[str]:
        problems = super().problems()
        if self.dropped:
            problems.append(f"{self.dropped} messages came after their bag was finished: "
                            "dropped")
        return problems

    def failing(self) -> bool:
        """Failed, or writing stopped (disk full)."""
        return super().failing() or bool(self.error)

    def figures(self) -> dict:
        """The bag, the messages written per topic, whether it has its run record, the
        messages dropped (after their bag was finished) and why writing stopped."""
        return {**super().figures(), "bag": str(self.writer.folder),
                **{f"written {key.lstrip('/')}": n for key, n in self.writer.counts.items()},
                "run record": self.record is not None, "dropped messages": self.dropped,
                "error": self.error}

    def on_stop(self, _request, response):
        self.close()
        response.success, response.message = True, f"bag closed: {self.writer.folder}"
        return response

    def destroy_node(self) -> None:
        self.close()
        self.destroyed = True
        super().destroy_node()


def main(args=None) -> int:
    argv = list(sys.argv if args is None else args)
    for text in argv:
        if text.startswith("run_config:=") and text[len("run_config:="):].lstrip()[:1] in "{[":
            # rcl parses the value as YAML (a map) and refuses it before any node exists
            print("recorder: error: run_config must be a JSON string: quote it as "
                  "-p \"run_config:='{...}'\", or give run_config_file:=FILE", file=sys.stderr)
            return 2
    return run(RecorderNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
