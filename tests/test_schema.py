"""The run schema: one declaration per run parameter, from which the CLI options, the ROS
descriptors, the parameters file, describe() and the validation of every entry point derive."""

import argparse

import pytest
import yaml
from commands import one_line_error, sma_rig

from sma_nodes.core import RunConfig, Scheme, SquareWave, Step, Wire, controllers
from sma_nodes.core.params import FodSurface
from sma_nodes.core.simulate import run_specs
from sma_nodes.errors import ParameterError


@pytest.mark.parametrize("controller", ["pid", "sliding-mode", "inverse-pid"])
def test_cli_options_and_ros_descriptors_come_from_the_same_declarations(controller):
    from sma_nodes.cli.parser import add_run_arguments
    from sma_nodes.nodes.base import descriptor_of

    parser = argparse.ArgumentParser()
    add_run_arguments(parser)
    options = {a.dest: a for a in parser._actions}  # argparse's own table of what it parses
    for spec in run_specs(controller):
        descriptor = descriptor_of(spec)
        assert spec.description in descriptor.description
        if spec.kind is float and spec.low is not None:
            assert (descriptor.floating_point_range[0].from_value,
                    descriptor.floating_point_range[0].to_value) == (spec.low, spec.high)
        if spec.name in controllers.get(controller).params.names():  # one option per name
            assert controller in options[f"controller__{spec.name}"].help, spec.name
        elif spec.name != "controller":
            assert spec.description in options[spec.dest].help, spec.name


def test_every_entry_point_refuses_the_same_value_with_the_same_words(tmp_path):
    with pytest.raises(ParameterError, match=r"kp = 1e\+308: must be in \[0, 1000\]"):
        RunConfig(SquareWave(0.25), controllers.get("pid").params(kp=1e308))
    one_line_error(sma_rig("simulate", "--kp", "1e308", ok=False),
                   "kp = 1e+308: must be in [0, 1000]")
    bag = tmp_path / "refused"
    one_line_error(sma_rig("rig", "--kp", "1e308", "--bag", str(bag), ok=False),
                   "kp = 1e+308: must be in [0, 1000]")
    assert not bag.exists()  # checked before anything started or any file was created
    one_line_error(sma_rig("simulate", "--set", "wire.convection=-3", ok=False),
                   "wire.convection = -3.0: must be in [0.001, 10000]")
    one_line_error(sma_rig("params", "--set", "surface.nope=1", ok=False), "surface.nope")


def test_cycles_duration_and_steps_are_bounded_before_anything_runs(tmp_path):
    one_line_error(sma_rig("simulate", "--cycles", "100000000", ok=False),
                   "cycles = 100000000: must be in [1, 1e+06]")
    one_line_error(sma_rig("simulate", "--step", "--duration", "1e6", ok=False),
                   "steps = 100000900: must be <= 10,000,000")
    bag = tmp_path / "long"
    one_line_error(sma_rig("rig", "--frequency", "0.001", "--cycles", "1000000", "--bag",
                           str(bag), ok=False), "must be <= 10,000,000")
    assert not bag.exists()
    for reference, scheme in ((SquareWave(0.333, 7), Scheme()), (Step(3.0), Scheme("rk4")),
                              (SquareWave(0.05, 2), Scheme("v-rkfd", fine_window=0.3))):
        assert scheme.count_steps(reference) == len(scheme.grid(reference)[1])


@pytest.mark.parametrize("controller", ["pid", "sliding-mode", "inverse-pid"])
def test_describe_values_and_the_parameters_file_invert(controller, tmp_path):
    from sma_nodes.nodes.config import node_parameters

    params = controllers.default_params(controller)
    config = RunConfig(Step(7.0, 6.0), params.from_vector(params.vector() * 1.5),
                       Scheme("rk4", dt=2e-3), Wire(convection=70.0),
                       FodSurface(x2=0.05))
    assert RunConfig.from_dict(config.describe()) == config
    assert RunConfig.from_values(config.values()) == config
    out = sma_rig("params", "--controller", controller, "--step", "--duration", "7",
                  "--amplitude", "6", "--scheme", "rk4", "--dt", "2e-3",
                  "--set", "wire.convection=70", "--set", "surface.x2=0.05",
                  *[f"--set={n}={v!r}" for n, v in config.controller.as_dict().items()]).stdout
    document = yaml.safe_load(out)
    for node, values in node_parameters(config).items():
        stored = document[f"/**/{node}"]["ros__parameters"]
        flat = {**{k: v for k, v in stored.items() if not isinstance(v, dict)},
                **{f"{g}.{k}": v for g, group in stored.items() if isinstance(group, dict)
                   for k, v in group.items()}}
        assert flat == values
