"""The PID controller as SPEC.md describes it, checked against hand-computed values."""

import pytest

from sma_nodes.core import CurrentLimits, Gains, Pid

MS = 1_000_000


def test_no_derivative_kick_at_start_and_trapezoid_integral():
    pid = Pid(Gains(kp=0.01, ki=0.1, kd=0.0001), CurrentLimits(0.0, 100.0))
    u0 = pid.step(8.0, 0.0, 0)
    assert u0 == pytest.approx(0.01 * 8.0)  # no derivative at the first sample
    u1 = pid.step(8.0, 2.0, 10 * MS)  # e: 8 -> 6 over 10 ms
    integral = 0.5 * (8.0 + 6.0) * 0.01
    assert u1 == pytest.approx(0.1 * integral + 0.01 * 6.0 + 0.0001 * (6.0 - 8.0) / 0.01)


def test_output_is_clamped_to_the_limits():
    pid = Pid(Gains(kp=10.0, ki=0.0, kd=0.0))
    assert pid.step(8.0, 0.0, 0) == 1.0
    assert pid.step(8.0, 12.0, MS) == 0.0


def test_zero_reference_cools_and_resets_the_integral():
    pid = Pid(Gains(kp=0.0, ki=1.0, kd=0.0), CurrentLimits(0.0, 100.0))
    pid.step(8.0, 0.0, 0)
    assert pid.step(8.0, 0.0, 1000 * MS) == pytest.approx(8.0)  # ∫ = 8 mm·s
    assert pid.step(0.0, 5.0, 2000 * MS) == 0.0
    assert pid.state[0] == 0.0
    # back on: the integral restarts from the last interval only
    assert pid.step(8.0, 5.0, 3000 * MS) == 0.0  # Ki * (-1 mm·s) clamps to 0 A
    assert pid.state[0] == pytest.approx(0.5 * (-5.0 + 3.0) * 1.0)


def test_new_gains_take_effect_at_the_next_sample():
    pid = Pid(Gains(kp=0.01, ki=0.0, kd=0.0))
    assert pid.step(8.0, 0.0, 0) == pytest.approx(0.08)
    pid.gains = Gains(kp=0.1, ki=0.0, kd=0.0)
    assert pid.step(8.0, 0.0, MS) == pytest.approx(0.8)


def test_rejects_nan_and_time_going_backwards():
    pid = Pid(Gains(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="contraction"):
        pid.step(8.0, float("nan"), 0)
    pid.step(8.0, 0.0, 5 * MS)
    with pytest.raises(ValueError, match="t_ns"):
        pid.step(8.0, 0.0, 5 * MS)
