"""``recorder``: writes the rig's topics (``/clock``, ``reference``, ``current``,
``contraction``, ``temperature``) to a rosbag2/MCAP bag.

Lockstep: the k-th message of every topic belongs to the k-th ``/clock`` tick and is logged at
that sim time, exactly. Realtime: messages are logged at their time of receipt. The file is
finished (summary, ``metadata.yaml``) by ``~/stop`` or at shutdown; a recorder killed before
that leaves a file whose complete chunks can still be read (at most one chunk, ~1,500 messages,
is lost).
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path

from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sma_nodes import topics
from sma_nodes.bag import BagWriter
from sma_nodes.nodes.base import DATA_QOS, RigNode, clock_ns_of, float64_of, run

MESSAGE_TYPES = {topics.CLOCK: Clock, **dict.fromkeys(topics.SIGNALS, Float64)}


class RecorderNode(RigNode):
    def __init__(self, path: str | None = None, run_config: dict | None = None,
                 keep: bool = False, **kwargs) -> None:
        super().__init__("recorder", **kwargs)
        self.declare("path", path or "", "bag folder to write (must not exist or be empty)")
        self.declare("run_config", json.dumps(run_config) if run_config else "",
                     "the run's configuration as JSON (stored in the bag; needed by evaluate)")
        self.declare("stamp", "step", "step: log each message at the sim time of its step "
                     "(lockstep); receipt: at its time of arrival", choices=("step", "receipt"))
        if not self.param("path"):
            raise ValueError("recorder: parameter 'path' (the bag folder) is required")
        self.keep = keep
        self.writer: BagWriter | None = None
        self.open(self.param("path"))
        for key, kind in MESSAGE_TYPES.items():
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
        self.open(path)

    def open(self, path: str) -> None:
        self.error: str | None = None  # why writing stopped (disk full): the run fails with it
        self.queues = {key: deque() for key in topics.RECORDED}
        self.values = {key: [] for key in topics.RECORDED}
        self.clock_times: list[int] = []
        self.counts = dict.fromkeys(topics.RECORDED, 0)
        config = self.param("run_config")
        namespace = self.get_namespace()
        clock_topic = self.resolve_topic_name(topics.CLOCK)
        self.writer = BagWriter(Path(path), namespace=namespace, clock_topic=clock_topic,
                                extra={"config": config} if config else None)

    def on_message(self, key: str, raw: bytes) -> None:
        if self.writer.closed:  # a late message of a finished run: never in the next bag
            self.warn_once("closed", f"a {key} message after the bag was finished: dropped")
            return
        if self.error:
            return
        self.counts[key] += 1
        try:
            if self.param("stamp") == "receipt":
                self.write(key, self.get_clock().now().nanoseconds, raw)
                return
            if key == topics.CLOCK:
                self.clock_times.append(clock_ns_of(raw))
            self.queues[key].append(raw)
            self.flush()
        except OSError as error:  # disk full, file too large: one line, not a callback stack
            self.error = f"{self.writer.file_path}: {error.strerror or error}"
            self.get_logger().error(f"recording stopped: {self.error}")

    def flush(self) -> None:
        """Write every queued message whose step's clock tick has arrived."""
        for key, queue in self.queues.items():
            written = self.counts[key] - len(queue)
            while queue and written < len(self.clock_times):
                self.write(key, self.clock_times[written], queue.popleft())
                written += 1

    def write(self, key: str, t_ns: int, raw: bytes) -> None:
        self.writer.write(key, t_ns, raw)
        if self.keep:
            self.values[key].append(t_ns if key == topics.CLOCK
                                    else float64_of(raw))

    def pending(self) -> int:
        return sum(len(q) for q in self.queues.values())

    def close(self) -> None:
        if self.writer is not None and not self.writer.closed:
            try:
                self.writer.close()
            except OSError as error:  # the disk is still full: the file stays unfinished
                self.error = self.error or f"{self.writer.file_path}: {error.strerror or error}"
                return
            self.get_logger().info(f"bag written: {self.writer.folder} "
                                   f"({sum(self.writer.counts.values())} messages)")

    def on_stop(self, _request, response):
        self.close()
        response.success, response.message = True, f"bag closed: {self.writer.folder}"
        return response

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args=None) -> int:
    return run(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
