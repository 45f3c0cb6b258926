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

"""The run entry points: one run through the graph (lockstep) or on the wall clock (realtime),
on a process rig or a composed one."""

from __future__ import annotations

from pathlib import Path

from sma_nodes.core import RunConfig, RunResult
from sma_nodes.errors import SmaError
from sma_nodes.files import check_new_folder
from sma_nodes.ros.compose import ComposedRig
from sma_nodes.ros.rig import Rig


def make_rig(config: RunConfig, compose: bool = False, **options) -> Rig:
    """A process rig, or (``compose``) a composed one (``compose.ComposedRig``)."""
    if compose:
        if options.get("spawn") is False:
            raise SmaError("--attach runs on nodes started elsewhere: it cannot --compose")
        return ComposedRig(config, **options)
    return Rig(config, **options)


def run_graph(config: RunConfig, bag: str | Path | None = None, executor: str = "events",
              timeout: float = 10.0, attach: str | None = None,
              compose: bool = False, live: dict | None = None) -> RunResult:
    """One run through the ROS graph, recorded to ``bag`` if given: on three node processes
    started for it, on the nodes already running under the namespace ``attach``, or
    (``compose``) on the nodes built in this process; ``live``: with the live view (the live
    node's parameters, ``Rig``)."""
    if bag is not None:
        check_new_folder(bag, "bag")  # before any node starts
    with make_rig(config, compose, executor=executor, timeout=timeout, namespace=attach,
                  spawn=attach is None, live=live) as rig:
        return rig.run(bag=bag)


def run_realtime(config: RunConfig, bag: str | Path, timing: str = "thread",
                 priority: int = 0, executor: str = "events", timeout: float = 10.0,
                 compose: bool = False, live: dict | None = None) -> dict:
    """One realtime run of ``config``'s reference (nodes on the wall clock, the plant paced by
    ``timing``), recorded to ``bag``: the plant's period statistics."""
    with make_rig(config, compose, executor=executor, timeout=timeout, mode="realtime",
                  timing=timing, priority=priority, live=live) as rig:
        return rig.run_realtime(bag=bag)
