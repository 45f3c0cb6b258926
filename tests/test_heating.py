"""The heating model against its own closed-form solutions (eq. 5.3 with constant c_p, R)."""

import math

import numpy as np
import pytest

from sma_nodes.core import Plant, Wire

pytestmark = pytest.mark.quick  # the whole file is in the quick tier


def test_cooling_follows_the_time_constant():
    """Above A_f and M_s the heat capacity is c_0: θ(t) = θ0 e^{-t/τ}, τ = 3.0378 s."""
    wire = Wire()
    plant = Plant(wire)
    plant.state[0] = wire.t_ambient + 150.0  # 175 °C: cooling stays above M_s until t ≈ 6 s
    dt = 1e-4
    for _ in range(round(3.0 / dt)):
        plant.step(0.0, dt, rk4=True)
    expected = 150.0 * math.exp(-3.0 / wire.time_constant)
    assert plant.temperature - wire.t_ambient == pytest.approx(expected, rel=1e-9)


def test_forward_difference_converges_at_first_order():
    wire = Wire()
    errors = []
    for dt in (1e-2, 5e-3):
        plant = Plant(wire)
        plant.state[0] = wire.t_ambient + 150.0
        for _ in range(round(2.0 / dt)):
            plant.step(0.0, dt)
        errors.append(abs(plant.temperature - wire.t_ambient
                          - 150.0 * math.exp(-2.0 / wire.time_constant)))
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.05)


def test_steady_state_under_constant_current():
    """Full saturation at 1 A: θ_ss = R_a i² / (h A) ≈ 164.9 °C, reached with τ."""
    wire = Wire()
    plant = Plant(wire)
    for _ in range(60_000):
        plant.step(1.0, 1e-3, rk4=True)
    assert plant.contraction > 12.0
    fraction = plant.contraction / wire.y_max
    resistance = fraction * wire.r_austenite + (1 - fraction) * wire.r_martensite
    assert plant.temperature - wire.t_ambient == pytest.approx(resistance / wire.h_a, rel=1e-6)


def test_heat_capacity_window_slows_heating_by_the_latent_heat():
    """Inside A_s..A_f while heating, c_p > c_0, so a larger H heats more slowly there."""
    def temperature_after(latent_heat):
        plant = Plant(Wire(latent_heat=latent_heat))
        plant.state[0] = 60.0
        for _ in range(200):
            plant.step(0.5, 1e-3)
        return plant.temperature

    base, big = temperature_after(0.0), temperature_after(200.0)
    assert 60.0 < big < base


def test_resistance_follows_the_phase_fraction():
    """Joule heating at the start is R_m i² (full martensite, R = 5 Ω)."""
    wire = Wire()
    plant = Plant(wire)
    plant.step(1.0, 1e-6)
    rate = (plant.temperature - wire.t_ambient) / 1e-6
    assert rate == pytest.approx(wire.r_martensite / wire.rho_c0_v, rel=1e-6)


@pytest.mark.parametrize("current", [float("nan"), float("inf"), -0.1])
def test_plant_rejects_invalid_current_and_keeps_its_state(current):
    plant = Plant()
    plant.step(0.7, 1e-3)
    before = plant.state.copy()
    with pytest.raises(ValueError, match="current"):
        plant.step(current, 1e-3)
    np.testing.assert_array_equal(plant.state, before)
