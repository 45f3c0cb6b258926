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

"""ROS parameters <-> the run schema: the nodes declare their parameters from the schema's
declarations (``core.schema``; names, defaults, ranges, units, descriptions are not repeated
here), build the core's dataclasses from the values, and the rig runner derives each node's
parameters for a ``RunConfig`` (``node_parameters``) - also written as a parameters file by
``sma-rig params``."""

from __future__ import annotations

import yaml

from sma_nodes.core import CurrentLimits, FodSurface, RunConfig, Scheme, Wire
from sma_nodes.core import controllers as registry
from sma_nodes.core.bench import GROUPS, BenchSetup, bench_specs
from sma_nodes.core.controllers import ControllerParams, ControllerSpec
from sma_nodes.core.reference import reference_from_values, reference_specs
from sma_nodes.core.schema import Spec, build, dump, specs
from sma_nodes.core.simulate import CONTROLLER, bench_from_values
from sma_nodes.core.wirefile import load_wire

MODES = ("lockstep", "realtime")
PEER_TIMEOUT_S = (0.01, 3600.0)  # range of a lockstep wait on a peer (plant and rig runner)
MODE = Spec("mode", str, "lockstep", description="lockstep: the plant is the time master and "
            "every step waits for its inputs; realtime: wall-clock timers, inputs held",
            choices=MODES, read_only=True)
WIRE_FILE = Spec("wire_file", str, "", description="wire file (sma-rig identify, core.wirefile)"
                 " whose wire and surface are the defaults of wire.* and surface.*; '' for the "
                 "thesis's wire", read_only=True)
PLUGINS = Spec("plugins", str, "", description="modules to import first, comma-separated: "
               "controllers from outside the package register themselves on import",
               read_only=True)
REFERENCE = reference_specs()
SCHEME = specs(Scheme)
LIMITS = specs(CurrentLimits)
WIRE = specs(Wire, "wire.")
SURFACE = specs(FodSurface, "surface.")
BENCH = bench_specs()


def declare_all(node, group: tuple[Spec, ...], defaults: dict | None = None) -> None:
    for spec in group:
        node.declare_spec(spec, (defaults or {}).get(spec.name))


def declare_mode(node) -> None:
    node.declare_spec(MODE)


def declare_reference(node) -> None:
    declare_all(node, REFERENCE)


def reference_from(values: dict):
    return reference_from_values(values)


def declare_scheme(node) -> None:
    declare_all(node, SCHEME)


def scheme_from(values: dict) -> Scheme:
    return build(Scheme, values)


def declare_model(node) -> None:
    """``wire_file``, then ``wire.*`` and ``surface.*`` (defaults from the file if given)."""
    path = node.declare_spec(WIRE_FILE)
    defaults = {}
    if path:
        loaded = load_wire(path)
        defaults = {**dump(loaded.wire, "wire."), **dump(loaded.surface, "surface.")}
    declare_all(node, WIRE, defaults)
    declare_all(node, SURFACE, defaults)


def wire_from(values: dict) -> Wire:
    return build(Wire, values, "wire.")


def surface_from(values: dict) -> FodSurface:
    return build(FodSurface, values, "surface.")


def declare_bench(node) -> None:
    """The bench's imperfections (``core.bench``: sensors, actuator, environment, faults)."""
    declare_all(node, BENCH)


def bench_from(values: dict) -> BenchSetup:
    return bench_from_values(values)


def declare_limits(node) -> None:
    declare_all(node, LIMITS)


def limits_from(values: dict) -> CurrentLimits:
    return build(CurrentLimits, values)


def declare_controller(node) -> ControllerSpec:
    """``controller`` (the plug-in's name, fixed for the node's life), then that controller's
    parameters, and the model if the controller uses one."""
    for module in filter(None, (m.strip() for m in node.declare_spec(PLUGINS).split(","))):
        registry.load_plugin(module)
    spec = registry.get(node.declare_spec(CONTROLLER))
    declare_all(node, spec.params.specs())
    if spec.uses_model:
        declare_model(node)
    return spec


def controller_from(values: dict) -> ControllerParams:
    return build(registry.get(values["controller"]).params, values)


def node_parameters(config: RunConfig, mode: str = "lockstep") -> dict[str, dict]:
    """The parameters of each rig node for a run of ``config``."""
    reference = {"reference": config.reference.kind, **dump(config.reference)}
    scheme = dump(config.scheme)
    limits = dump(config.limits)
    model = {**dump(config.wire, "wire."), **dump(config.surface, "surface.")}
    bench = {key: value for name in GROUPS for key, value in
             dump(getattr(config.bench, name)).items()}
    spec = registry.spec_of(config.controller)
    controller = {"controller": config.controller_name, **dump(config.controller)}
    if not spec.module.startswith(registry.__name__ + "."):
        controller["plugins"] = spec.module
    if spec.uses_model:
        controller.update(model)
    sim = {"mode": mode, "use_sim_time": mode == "lockstep"}
    return {
        "plant": {**reference, **scheme, **limits, **model, **bench, "mode": mode},
        "controller": {**controller, **limits, "dt": config.scheme.dt, **sim},
        "reference": {**reference, **scheme, **sim},
    }


def params_yaml(config: RunConfig, mode: str = "lockstep") -> str:
    """A ROS 2 parameters file (``--ros-args --params-file``) that sets the plant, controller
    and reference nodes up for a run of ``config``, under any namespace."""
    document = {}
    for name, values in node_parameters(config, mode).items():
        nested: dict = {}
        for key, value in values.items():
            group, _, member = key.rpartition(".")
            (nested.setdefault(group, {}) if group else nested)[member] = value
        document[f"/**/{name}"] = {"ros__parameters": nested}
    return yaml.safe_dump(document, sort_keys=False)
