"""``pid-2dof`` against its definition: the thesis's PID to the bit at its defaults, each
feature by a closed form or a hand computation (derivative filter: a first-order lag's step
response; setpoint weight c = 0: no derivative kick; b: the proportional term's weight;
back-calculation: the geometric unwinding of its correction while clamped), and every sample
of a run with all features on by an independent loop over the documented formulas."""

import numpy as np
import pytest

from sma_nodes.core import Controller, CurrentLimits, Gains, RunConfig, SquareWave, Step, simulate
from sma_nodes.core.controllers.pid_2dof import Pid2DofParams

MS = 1_000_000  # ns
WIDE = CurrentLimits(0.0, 100.0)


@pytest.mark.quick
@pytest.mark.parametrize("reference", [SquareWave(0.25, 2), Step(3.0)])
def test_its_defaults_are_the_thesis_pid_to_the_bit(reference):
    gains = Gains(5.3877, 4.577, 5.1752)
    a = simulate(RunConfig(reference, gains), keep_trajectory=True).trajectory
    b = simulate(RunConfig(reference, Pid2DofParams(*gains.vector())),
                 keep_trajectory=True).trajectory
    for name in ("contraction", "temperature", "current"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_the_filtered_derivative_is_a_first_order_lag_of_the_raw_one():
    """kd only, the measurement a ramp of slope -s (the error rises at s): the raw derivative is
    s from the second sample on, and through 1/(tf s + 1) by backward Euler the derivative term
    is kd s (1 - a^k), a = tf / (tf + dt)."""
    tf, dt, slope, kd = 0.02, 1e-3, 3.0, 0.5
    pid = Controller(Pid2DofParams(kp=0.0, ki=0.0, kd=kd, tf=tf), WIDE)
    currents = [pid.step(10.0, -slope * k * dt, k * MS) for k in range(40)]
    a = tf / (tf + dt)
    expected = [0.0] + [kd * slope * (1 - a ** k) for k in range(1, 40)]
    np.testing.assert_allclose(currents, expected, rtol=1e-12, atol=1e-12)


def test_setpoint_weights_b_and_c():
    """A reference step with the measurement held at 1 mm: with c = 1 the derivative kicks
    (kd dr/dt), with c = 0 it does not; the proportional term is kp (b r - y)."""
    kick = []
    for c in (1.0, 0.0):
        pid = Controller(Pid2DofParams(kp=0.0, ki=0.0, kd=0.01, c_weight=c), WIDE)
        pid.step(2.0, 1.0, 0)
        kick.append(pid.step(4.0, 1.0, MS))  # r: 2 -> 4 mm in 1 ms
    assert kick == [pytest.approx(0.01 * 2.0 / 1e-3), 0.0]
    pid = Controller(Pid2DofParams(kp=0.3, ki=0.0, kd=0.0, b_weight=0.25), WIDE)
    assert pid.step(8.0, 1.0, 0) == pytest.approx(0.3 * (0.25 * 8.0 - 1.0))


def test_back_calculation_unwinds_geometrically_while_clamped():
    """A proportional output kp e = 5 A held above the 1 A limit: the correction follows
    A_k = (1 - kp e) (1 - (1 - dt/tt)^k) while the current stays at the limit (u_k approaches
    it from above); without tt (0) there is no correction. The integral is ``pid``'s either
    way."""
    dt, tt, kp, e = 1e-3, 0.05, 0.5, 10.0
    for tracking in (tt, 0.0):
        pid = Controller(Pid2DofParams(kp=kp, ki=0.0, kd=0.0, tt=tracking))
        for k in range(30):
            assert pid.step(12.0, 12.0 - e, k * MS) == 1.0
            want = (1.0 - kp * e) * (1 - (1 - dt / tt) ** k) if tracking else 0.0
            assert pid.state[6] == pytest.approx(want, rel=1e-12, abs=1e-15)
        assert pid.state[0] == pytest.approx(e * 29 * dt)


def test_back_calculation_faster_than_a_sample_closes_the_excess_in_one_step():
    """tt below the sample interval: the gain dt/tt is capped at 1, so A_k is the whole excess
    of the sample before (here a constant 1 - kp e) and the current stays finite and clamped
    for any tt > 0 (forward Euler's dt/tt > 2 diverged: NaN at tt = 1e-4 s)."""
    kp, e = 0.5, 10.0
    for tt in (1e-3, 5e-4, 1e-6, 1e-12):
        pid = Controller(Pid2DofParams(kp=kp, ki=0.0, kd=0.0, tt=tt))
        for k in range(50):
            assert pid.step(12.0, 12.0 - e, k * MS) == 1.0
            assert pid.state[6] == pytest.approx(0.0 if k == 0 else 1.0 - kp * e, rel=1e-12)
    params = Pid2DofParams(kp=7.0, ki=2.0, kd=5.0, tt=1e-5)
    run = simulate(RunConfig(SquareWave(0.25, 2), params), keep_trajectory=True).trajectory
    assert np.isfinite(run.current).all() and run.current.min() >= 0.0


def test_every_sample_of_a_run_with_all_features_is_its_definition():
    params = Pid2DofParams(kp=2.0, ki=0.8, kd=0.3, tf=0.05, b_weight=0.6, c_weight=0.2, tt=0.5)
    run = simulate(RunConfig(SquareWave(0.25, 2), params), keep_trajectory=True).trajectory
    t, r, y = run.t_ns * 1e-9, run.reference, run.contraction
    integral = d = a = excess = 0.0
    expected = []
    for k in range(len(t)):
        e, w = r[k] - y[k], params.c_weight * r[k] - y[k]
        raw = 0.0
        if k:
            dt = t[k] - t[k - 1]
            integral += 0.5 * (r[k - 1] - y[k - 1] + e) * dt
            raw = (w - (params.c_weight * r[k - 1] - y[k - 1])) / dt
            raw = (params.tf * d + dt * raw) / (params.tf + dt)
            a += dt * excess / params.tt
        d = raw
        if r[k] == 0.0:
            integral = a = excess = 0.0
            expected.append(0.0)
            continue
        u = params.ki * integral + params.kp * (params.b_weight * r[k] - y[k]) + params.kd * d + a
        clamped = min(max(u, 0.0), 1.0)
        excess = clamped - u
        expected.append(clamped)
    np.testing.assert_allclose(run.current, expected, rtol=0, atol=1e-12)
    assert 0.0 < run.current.max() <= 1.0 and (run.current == 1.0).any()  # it saturates
