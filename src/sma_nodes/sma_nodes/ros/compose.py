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

"""The composed rig: plant, controller, reference and the recorder/client as separate ``Node``
objects in this one process, on one executor - what a ROS 2 component container does with the
same nodes (each built with its namespace, ``parameter_overrides`` and remappings, in a shared
``Context``). The nodes and their topics, services and QoS are the very ones of the process rig
(``rig.Rig``): only where they run differs, so a composed run equals a process run and the
in-process core. No message crosses a process boundary, and nothing waits on another process
to be scheduled: that is what makes it several times faster on a small machine."""

from __future__ import annotations

from rclpy.logging import LoggingSeverity

from sma_nodes import topics
from sma_nodes.core import RunConfig
from sma_nodes.errors import ParameterError, SmaError
from sma_nodes.nodes.base import EXECUTORS, RigNode, compose
from sma_nodes.nodes.controller import ControllerNode
from sma_nodes.nodes.plant import PlantNode
from sma_nodes.nodes.reference import ReferenceNode
from sma_nodes.ros.rig import Rig

COMPONENTS = {"plant": PlantNode, "controller": ControllerNode, "reference": ReferenceNode}


class ComposedRig(Rig):
    """A ``Rig`` whose nodes are components of this process, all spun by the client's one
    executor (``executor``: ``events`` or ``single``)."""

    composed = True  # the nodes share this process: its priority is the caller's

    def __init__(self, config: RunConfig, executor: str = "events", timeout: float = 10.0,
                 namespace: str | None = None, startup_timeout: float = 60.0,
                 mode: str = "lockstep", timing: str = "thread", priority: int = 0,
                 controller: tuple[str, dict] | None = None, live: dict | None = None,
                 **_process_options: object) -> None:
        if executor not in EXECUTORS:
            raise ParameterError("executor", executor, f"must be one of {list(EXECUTORS)}")
        self.client_executor = executor
        self.components: dict[str, RigNode] = {}
        super().__init__(config, executor=executor, timeout=timeout, namespace=namespace,
                         spawn=True, startup_timeout=startup_timeout, mode=mode,
                         timing=timing, priority=priority, controller=controller, live=live)
        for node in self.components.values():
            self.client.executor.add_node(node)

    def start_nodes(self, parameters: dict[str, dict], executor: str,
                    controller_module: str | None = None) -> None:
        if controller_module is not None:
            raise SmaError(f"the controller {controller_module} runs as a process of its own: "
                           "it cannot be composed")
        for name in self.nodes:
            self.components[name] = compose(COMPONENTS[name], self.context, self.namespace,
                                            parameters[name], {topics.CLOCK: self.clock_topic},
                                            log_level=LoggingSeverity.WARN)

    def records_in_process(self) -> bool:
        """Lockstep: the recorder takes the components' messages as they publish them, not
        through DDS (side by side: 6,290-6,400 -> 7,160-7,440 steps/s). Everything then runs
        in the executor's one thread. Not in real time, where the plant publishes from its
        timing thread: the bag's work would run there, and it answered no more samples in
        time (measured: 99.49-99.77 % against 99.60-99.72 %)."""
        return self.mode == "lockstep"

    def attach_recorder(self, recorder: RigNode) -> None:
        if recorder.in_process:
            for topic, reader in recorder.readers().items():
                found = [name for name, node in self.components.items()
                         if node.tap(topic, reader)]
                if len(found) != 1:  # a remapping the recorder does not know of
                    raise SmaError(f"the composed recorder's topic {topic} is published by "
                                   f"{found or 'no component'}: expected one")

    def detach_recorder(self, recorder: RigNode) -> None:
        if recorder.in_process:
            for topic in recorder.readers():
                for node in self.components.values():
                    node.tap(topic, None)

    def close(self, failed: bool = False) -> None:
        if self.client is not None:
            for node in self.components.values():
                self.client.executor.remove_node(node)
        for node in self.components.values():
            node.destroy_node()
        self.components.clear()
        super().close(failed)
