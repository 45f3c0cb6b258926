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

"""``sma-rig excite``: an open-loop excitation run through the ROS graph, recorded - the
experiment a user runs on a wire to collect identification data (``sma-rig identify``).

The plant node runs in lockstep on a fixed grid (``fd`` at ``dt``, for the excitation's
duration: a step reference's grid; the reference node's square-wave/step output is recorded
but drives nothing), and the ``exciter`` node answers sample k, in the PID controller's place,
with the excitation's current at that sample's time. The run is then checked against the
in-process open loop on the recorded currents (``core.identify.simulate_open_loop``): equal to
1e-12, as every graph run of this rig is to its in-process run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sma_nodes.core import Gains, RunConfig, RunResult, Scheme, Step
from sma_nodes.core.excitation import Excitation
from sma_nodes.core.identify import simulate_open_loop
from sma_nodes.core.wirefile import WireFile
from sma_nodes.errors import BagError
from sma_nodes.nodes.exciter import exciter_parameters
from sma_nodes.ros.rig import Rig

EQUAL = 1e-12


def excitation_config(excitation: Excitation, dt: float,
                      wire_file: WireFile | None = None) -> RunConfig:
    """The run the plant and reference nodes are set up for: the excitation's duration on a
    fixed ``dt`` grid (forward difference, as the identification's model steps)."""
    wire_file = wire_file or WireFile()
    return RunConfig(reference=Step(duration=excitation.duration), controller=Gains(0.0, 0.0, 0.0),
                     scheme=Scheme("fd", dt=dt), wire=wire_file.wire, surface=wire_file.surface)


@dataclass
class ExciteRun:
    excitation: Excitation
    bag: Path
    result: RunResult
    max_difference_mm: float  # contraction: graph run against the in-process open loop
    max_difference_c: float  # temperature, °C
    equals_in_process: bool  # both equal to 1e-12 (relative) and the currents are the sequence

    def summary(self) -> dict:
        return {**{k: v for k, v in self.result.summary().items()
                   if not k.startswith("j")}, "bag": str(self.bag),
                "excitation": self.excitation.describe(),
                "equals_in_process": self.equals_in_process,
                "max_difference_mm": self.max_difference_mm,
                "max_difference_c": self.max_difference_c}


def run_excitation(excitation: Excitation, bag: str | Path, dt: float = 0.01,
                   wire_file: WireFile | None = None, executor: str = "events",
                   timeout: float = 10.0,
                   progress: Callable[[str], None] = lambda _text: None) -> ExciteRun:
    """Run ``excitation`` through the graph (plant, exciter, reference node processes and the
    in-process recorder), record it to ``bag``, and compare it with the in-process open loop."""
    bag = Path(bag)
    if bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
        raise BagError(f"{bag}: exists and is not empty; choose a new bag path")
    config = excitation_config(excitation, dt, wire_file)
    steps = len(config.scheme.grid(config.reference)[1])
    progress(f"exciting for {excitation.duration:g} s (seed {excitation.seed}, {steps} steps "
             f"of {dt:g} s) through the ROS graph, recording {bag}")
    with Rig(config, executor=executor, timeout=timeout,
             controller=("exciter", exciter_parameters(excitation))) as rig:
        result = rig.run(bag=bag)
    trajectory = result.trajectory
    y, temperature = simulate_open_loop(config.wire, config.surface, trajectory.t_ns,
                                        trajectory.current)
    equal = (np.array_equal(trajectory.current, excitation.values(trajectory.t_ns))
             and np.allclose(y, trajectory.contraction, rtol=EQUAL, atol=EQUAL)
             and np.allclose(temperature, trajectory.temperature, rtol=EQUAL, atol=EQUAL))
    progress(f"recorded {len(trajectory)} samples in {result.wall_time_s:.1f} s")
    return ExciteRun(excitation, bag, result,
                     float(np.max(np.abs(y - trajectory.contraction))),
                     float(np.max(np.abs(temperature - trajectory.temperature))), bool(equal))
