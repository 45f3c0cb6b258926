"""A controller from outside the package, as a user writes one: one file, one registry line.
``toy-p`` is a proportional controller with a bias: u = bias + gain (r - y), clamped, 0 A while
the reference is 0; its state counts the samples it answered."""

from dataclasses import dataclass

from sma_nodes.core import kernel
from sma_nodes.core.controllers import ControllerParams, ControllerSpec, register
from sma_nodes.core.schema import param


@dataclass(frozen=True)
class ToyParams(ControllerParams):
    controller = "toy-p"
    gain: float = param(2.0, low=0.0, high=100.0, unit="A/mm", doc="proportional gain",
                        search=dict(scale="log0", start_high=5.0, floor=1e-3))
    bias: float = param(0.1, low=0.0, high=1.0, unit="A", doc="constant current",
                        search=dict(scale="linear", start_high=0.5))


@kernel.controller
def toy_step(params, state, reference, contraction, t_ns, limits):
    state[0] += 1.0
    if reference == 0.0:
        return 0.0
    return min(max(params[1] + params[0] * (reference - contraction), limits[0]), limits[1])


SPEC = register(ControllerSpec("toy-p", ToyParams, toy_step, 1, "test: bias + P",
                               module=__name__))
