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

"""From parsed arguments to what the layers below take: the run's configuration (``RunConfig``,
from the run schema's options, a wire file and ``--set``), the optimiser's settings (through
``OptimiseSettings.from_options``, the one builder), robust settings, a foreign controller's
search space; and the checks of options that only make sense together."""

from __future__ import annotations

import argparse

from sma_nodes import topics
from sma_nodes.app.optimise import OptimiseSettings, check_cluster, search_space
from sma_nodes.app.robust import RobustSettings
from sma_nodes.core import RunConfig
from sma_nodes.core.schema import dump
from sma_nodes.core.simulate import run_specs
from sma_nodes.core.space import SCALES, Dimension, SearchSpace
from sma_nodes.core.wirefile import load_wire
from sma_nodes.errors import UsageError


def preflight(args: argparse.Namespace) -> None:
    """Checks of single values that would otherwise come after slow imports (``app.jobs``)
    or after work has begun: a cluster address answers (or is refused within seconds)."""
    if getattr(args, "cluster", None):
        check_cluster(args.cluster)


def run_values(args: argparse.Namespace, with_controller: bool = True) -> dict:
    """The run parameters given on the command line, by schema name: the wire file's values,
    then the options, then ``--set`` (later wins)."""
    values: dict = {}
    if getattr(args, "wire_file", None):
        loaded = load_wire(args.wire_file)
        values.update(dump(loaded.wire, "wire."), **dump(loaded.surface, "surface."))
    for spec in run_specs(args.controller):
        given = getattr(args, spec.dest, None)
        if given is not None and spec.name != "controller":
            values[spec.name] = given
    if args.step:
        values["reference"] = "step"
    values["controller"] = args.controller
    if with_controller:
        own = set(values) | {s.name for s in run_specs(args.controller)}
        for key, value in vars(args).items():
            if key.startswith("controller__") and value is not None:
                name = key.removeprefix("controller__")
                if name not in own:
                    raise UsageError(f"--{name.replace('_', '-')} is not a parameter of "
                                     f"{args.controller}")
                values[name] = value
    specs = {s.name: s for s in run_specs(args.controller)}
    for item in args.set:
        name, sep, text = item.partition("=")
        if not sep or name not in specs:
            raise UsageError(f"--set {item!r}: must be NAME=VALUE with NAME a run parameter of "
                             f"{args.controller} (e.g. {', '.join(list(specs)[-3:])})")
        if name == "controller":
            raise UsageError(f"--set {item!r}: the controller is chosen with --controller")
        values[name] = specs[name].parse(text)
    return values


def config_from_args(args: argparse.Namespace, with_controller: bool = True) -> RunConfig:
    values = run_values(args, with_controller)
    if "dt" in values and values.get("scheme", "v-fd") in ("v-fd", "v-rk4", "v-rkfd"):
        raise UsageError(f"--dt applies to the fixed schemes fd and rk4, not "
                         f"{values.get('scheme', 'v-fd')!r}")
    config = RunConfig.from_values(values)
    for spec in run_specs(values["controller"]):  # also those this run does not use
        if spec.name in values:  # (--duration -1 with a square wave)
            spec.check(values[spec.name])
    return config


def check_attach(args: argparse.Namespace) -> None:
    if getattr(args, "namespace", None) and getattr(args, "controller", "pid") != "external":
        raise UsageError(f"--namespace {args.namespace} is where a foreign controller runs: add "
                         "--controller external (--attach runs on nodes started by hand)")
    if getattr(args, "attach", None) and getattr(args, "backend", "graph") != "graph":
        raise UsageError(f"--attach {args.attach} runs through the ROS graph: add "
                         "--backend graph")


def live_view(args: argparse.Namespace) -> dict | None:
    """--live: the live view's settings (``Rig(live=...)``), None without it (the rig's own
    recorder serves it: any rig, attached or with a foreign controller, too)."""
    if not getattr(args, "live", False):
        for option in ("live_port", "live_rate"):
            if getattr(args, option, None) is not None:
                raise UsageError(f"--{option.replace('_', '-')}: add --live")
        return None
    live = {"port": 8765 if args.live_port is None else args.live_port}
    if args.live_rate is not None:
        live["rate"] = args.live_rate
    return live


def external_run(args: argparse.Namespace) -> tuple[RunConfig, str, bool]:
    """--controller external: the run's configuration (its controller is the foreign node;
    the PID's defaults stand in), the rig's namespace, whether to start plant and reference."""
    if getattr(args, "backend", "graph") != "graph":
        raise UsageError("--controller external runs through the ROS graph: add --backend graph")
    if args.attach and args.namespace and args.attach != args.namespace:
        raise UsageError(f"--attach {args.attach} and --namespace {args.namespace}: give one")
    config = config_from_args(argparse.Namespace(**{**vars(args), "controller": "pid"}),
                              with_controller=False)
    return config, args.attach or args.namespace or topics.FOREIGN_NAMESPACE, not args.attach


def optimise_settings(args: argparse.Namespace, config: RunConfig) -> OptimiseSettings:
    """The optimiser's settings from the arguments (the space: the controller's, narrowed by
    ``--bounds``)."""
    graph = getattr(args, "backend", "inproc") == "graph"
    return OptimiseSettings.from_options(
        search_space(config, getattr(args, "bounds", None) or ()), args.start,
        **{**vars(args), "rig_namespace": getattr(args, "attach", None) if graph else None})


def tune_settings(args: argparse.Namespace) -> tuple[RunConfig, OptimiseSettings, bool]:
    """``optimise --controller external``: the run, the settings with the search space of the
    foreign node's ``--tune`` parameters, whether to start plant and reference."""
    config, namespace, spawn = external_run(args)
    if not args.tune:
        raise UsageError("--controller external: name the parameters to tune with "
                         "--tune NAME:LOW:HIGH (repeatable)")
    if args.journal:
        raise UsageError("--journal is not available with --controller external yet")
    if args.bounds or args.compare:
        raise UsageError("--bounds and --compare are for registered controllers: with "
                         "--controller external, --tune NAME:LOW:HIGH sets the bounds")
    space = SearchSpace(tuple(tune_dimension(spec) for spec in args.tune))
    if len(set(space.names)) < space.size:
        raise UsageError(f"--tune names a parameter twice: {', '.join(space.names)}")
    settings = OptimiseSettings.from_options(
        space, args.start, **{**vars(args), "backend": "graph", "rig_namespace": namespace})
    return config, settings, spawn


def robust_settings(args: argparse.Namespace, config: RunConfig) -> RobustSettings:
    """A robust optimisation's band, population sample and search, from the arguments."""
    if args.backend == "graph":
        raise UsageError("--frequencies/--population run in process or on --cluster, not "
                         "through --backend graph")
    if config.reference.kind != "square":
        raise UsageError("--frequencies/--population need a square wave, not a step")
    given = tuple(tuple(float(v) for v in x) for x in optimise_settings(args, config).given)
    return RobustSettings(
        float_list("--frequencies", args.frequencies) or (config.reference.frequency,),
        cost=args.cost, aggregate=args.aggregate,
        weights=float_list("--weights", args.weights) or None, risk=args.risk, seed=args.seed,
        samples=16 if args.population_samples is None else args.population_samples,
        starts=args.starts, given=given, method=args.method,
        max_evaluations=args.max_evaluations, compare=not args.robust_only)


def tune_dimension(spec: str):
    """``--tune NAME:LOW:HIGH[:SCALE]`` -> a Dimension of the search space."""
    parts = spec.split(":")
    try:
        if len(parts) not in (3, 4) or not parts[0]:
            raise ValueError
        low, high = float(parts[1]), float(parts[2])
    except ValueError:
        raise UsageError(f"--tune {spec!r}: expected NAME:LOW:HIGH[:{'|'.join(SCALES)}]") from None
    return Dimension(parts[0], low, high, parts[3] if len(parts) == 4 else "linear")


def float_list(option: str, text: str | None) -> tuple[float, ...]:
    if not text:
        return ()
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{option} takes comma-separated numbers, got {text!r}") from None
