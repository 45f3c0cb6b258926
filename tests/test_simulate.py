"""Whole runs: the thesis's tables where the model reproduces them, scheme agreement (Table
5.4), costs recomputed independently, streaming."""

import numpy as np
import pytest

from sma_nodes.core import Gains, RunConfig, Scheme, SquareWave, Step, compute_costs, simulate
from sma_nodes.core.thesis import TABLE_6_1_J1, TABLE_6_2_J2

pytestmark = pytest.mark.quick  # the whole file is in the quick tier


def run(frequency, gains, scheme="v-fd", cycles=5, **kwargs):
    reference = Step(50.0) if frequency == "step" else SquareWave(frequency, cycles)
    return simulate(RunConfig(reference, Gains(*gains), Scheme(scheme)), **kwargs)


def row(table, frequency):
    return next(r for r in table if r[0] == frequency)


@pytest.mark.parametrize("frequency, rel", [(0.05, 0.2), (0.125, 0.02)])
def test_table_6_2_j2_rows(frequency, rel):
    _, kp, ki, kd, printed = row(TABLE_6_2_J2, frequency)
    result = run(frequency, (kp, ki, kd)).costs.j2_normalized
    assert result == pytest.approx(float(printed), rel=rel)


@pytest.mark.parametrize("frequency", [0.02, 0.05, 0.25])
def test_table_6_1_j1_rows(frequency):
    _, kp, ki, kd, printed = row(TABLE_6_1_J1, frequency)
    result = run(frequency, (kp, ki, kd)).costs.j1_normalized
    assert result == pytest.approx(float(printed), rel=0.02)


def test_schemes_agree_as_in_table_5_4():
    """Table 5.4: the four schemes' J1 for the same gains differ by under 1 %."""
    for gains in ((1.1477, 0.4265, 1.346), (11.1, 4.7152, 0.0), (6.8696, 4.1866, 5.0807)):
        j1 = {name: run(0.25, gains, name, cycles=3).costs.j1
              for name in ("rk4", "v-rk4", "v-fd", "v-rkfd")}
        assert max(j1.values()) / min(j1.values()) < 1.01, j1


def test_costs_recomputed_from_the_trajectory_with_numpy():
    result = run(0.125, (5.3877, 4.577, 5.1752), keep_trajectory=True)
    trj = result.trajectory
    t = trj.t
    j1 = np.trapezoid((trj.reference - trj.contraction) ** 2, t)
    energy = 8.0 ** 2 * 5 * 4.0  # q² · n · τ/2
    assert result.costs.j1 == pytest.approx(j1, rel=1e-12)
    assert result.costs.j1_normalized == pytest.approx(j1 / energy, rel=1e-12)
    switches = np.arange(1, 11) * 4_000_000_000
    ys = trj.contraction[np.searchsorted(trj.t_ns, switches)]
    targets = np.tile([8.0, 0.0], 5)
    assert result.costs.j2 == pytest.approx(np.sum((ys - targets) ** 2), rel=1e-12)
    spread = np.abs(np.diff(ys))
    assert result.costs.j3 == pytest.approx(np.sum((spread - 7.4) ** 2), rel=1e-12)
    assert result.costs.j3_normalized == pytest.approx(result.costs.j3 / (9 * 7.4 ** 2))


def test_trajectory_signals_are_consistent():
    result = run(0.25, (1.1477, 0.4265, 1.346), keep_trajectory=True)
    trj = result.trajectory
    assert len(trj) == result.steps + 1 == 11_001
    assert ((trj.current >= 0) & (trj.current <= 1)).all()
    assert (trj.current[trj.reference == 0] == 0).all()
    assert (trj.temperature >= 25.0 - 1e-9).all()
    assert ((trj.contraction >= 0) & (trj.contraction <= 12.54)).all()


def test_chunked_streaming_equals_one_chunk():
    config = RunConfig(SquareWave(0.08, 2), Gains(10.7, 9.1, 10.5))
    whole = simulate(config, keep_trajectory=True)
    seen = []
    chunked = simulate(config, keep_trajectory=True, sink=seen.append, chunk_steps=333)
    np.testing.assert_array_equal(whole.trajectory.contraction, chunked.trajectory.contraction)
    np.testing.assert_array_equal(whole.trajectory.current, chunked.trajectory.current)
    assert sum(len(p) for p in seen) == len(whole.trajectory)
    assert chunked.costs.j1 == pytest.approx(whole.costs.j1, rel=1e-13)


def test_step_reference_has_no_j2_j3():
    result = run("step", row(TABLE_6_1_J1, "step")[1:4])
    assert result.costs.j2 is None and result.costs.j3 is None
    assert 0 < result.costs.j1_normalized < 0.05


def test_compute_costs_rejects_missing_switch_samples():
    reference = SquareWave(0.25, 1)
    t_ns = np.array([0, 1_000_000_000, 3_000_000_000, 4_000_000_000])
    with pytest.raises(Exception, match="switch time"):
        compute_costs(reference, t_ns, reference.values(t_ns), np.zeros(4))
