"""Parameter sets: the check values of SPEC.md and errors that name the field and value."""

import math

import pytest

from sma_nodes.core import CurrentLimits, FodSurface, Gains, Scheme, SquareWave, Step, Wire
from sma_nodes.errors import ParameterError

pytestmark = pytest.mark.quick  # the whole file is in the quick tier


def test_heating_check_values_of_the_spec():
    wire = Wire()
    assert wire.h_a == pytest.approx(0.027290, abs=5e-7)
    assert wire.rho_c0_v == pytest.approx(0.082904, abs=5e-7)
    assert wire.time_constant == pytest.approx(3.0378, abs=5e-5)
    # section 6.1: "a 98% cooling time of 12.1512 s" is four time constants
    assert 4 * wire.time_constant == pytest.approx(12.1512, abs=1e-3)
    assert math.exp(-4) == pytest.approx(0.018, abs=1e-3)


def test_fod_surface_corners():
    surface = FodSurface()
    assert float(surface.surface(174.1, 174.1)) == pytest.approx(12.54, abs=1e-12)
    assert float(surface.surface(174.1, 0.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(surface.surface(90.0, 0.0)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("factory, field, value", [
    (lambda v: Wire(length=v), "Wire.length", -0.38),
    (lambda v: Wire(diameter=v), "Wire.diameter", 0.0),
    (lambda v: Wire(latent_heat=v), "Wire.latent_heat", float("nan")),
    (lambda v: Wire(a_f=v), "Wire.a_f", 50.0),
    (lambda v: Gains(v, 0.0, 0.0), "Gains.kp", -1.0),
    (lambda v: Gains(0.0, 0.0, v), "Gains.kd", float("inf")),
    (lambda v: CurrentLimits(high=v), "CurrentLimits.high", 0.0),
    (lambda v: Scheme("fd", dt=v), "Scheme.dt", 0.0),
    (lambda v: Scheme(v), "Scheme.name", "ode45"),
    (lambda v: SquareWave(v), "SquareWave.frequency", -0.25),
    (lambda v: SquareWave(0.25, cycles=v), "SquareWave.cycles", 2.5),
    (lambda v: Step(duration=v), "Step.duration", 0.0),
])
def test_invalid_values_name_field_and_value(factory, field, value):
    with pytest.raises(ParameterError) as caught:
        factory(value)
    assert caught.value.field == field
    assert str(caught.value).startswith(f"{field} = {value!r}")
