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

"""The numerical core: model, controllers, references, schedules, costs and optimiser.

Pure Python on numpy/scipy (numba compiles the run loop when it is installed); nothing here
imports ROS, so the core runs, and is tested, without a ROS installation.
"""

from sma_nodes.core.controllers import ControllerParams
from sma_nodes.core.controllers.pid import Gains
from sma_nodes.core.costs import COSTS, CostAccumulator, Costs, compute_costs
from sma_nodes.core.model import Controller, Pid, Plant, Preisach
from sma_nodes.core.params import CurrentLimits, FodSurface, Wire
from sma_nodes.core.reference import Reference, SquareWave, Step, reference_from_dict
from sma_nodes.core.schedule import SCHEMES, Scheme
from sma_nodes.core.simulate import RunConfig, RunResult, Trajectory, run_cost, simulate

__all__ = [
    "COSTS",
    "SCHEMES",
    "Controller",
    "ControllerParams",
    "CostAccumulator",
    "Costs",
    "CurrentLimits",
    "FodSurface",
    "Gains",
    "Pid",
    "Plant",
    "Preisach",
    "Reference",
    "RunConfig",
    "RunResult",
    "Scheme",
    "SquareWave",
    "Step",
    "Trajectory",
    "Wire",
    "compute_costs",
    "reference_from_dict",
    "run_cost",
    "simulate",
]
