"""Step grids of section 5.2 and the references of eq. 6.1."""

import numpy as np
import pytest

from sma_nodes.core import Scheme, SquareWave, Step

pytestmark = pytest.mark.quick  # the whole file is in the quick tier


def test_v_fd_grid_of_a_005_hz_run_has_19000_steps():
    t_ns, rk4 = Scheme("v-fd").grid(SquareWave(0.05, 5))
    assert len(t_ns) == 19_001 and not rk4.any()
    steps = np.diff(t_ns)
    assert set(steps.tolist()) == {1_000_000, 10_000_000}
    # 1 s of 1 ms steps after every switch, then 10 ms
    assert (steps[:1000] == 1_000_000).all() and (steps[1000:1900] == 10_000_000).all()


def test_every_scheme_lands_on_every_switch_time():
    for frequency in (0.02, 0.08, 0.333, 1.0):
        reference = SquareWave(frequency, 3)
        for name in ("v-fd", "v-rk4", "v-rkfd", "fd", "rk4"):
            t_ns, _ = Scheme(name).grid(reference)
            assert np.isin(reference.switch_times_ns(), t_ns).all(), (frequency, name)
            assert (np.diff(t_ns) > 0).all()


def test_v_rkfd_uses_rk4_on_the_fine_part_only():
    t_ns, rk4 = Scheme("v-rkfd").grid(SquareWave(0.25, 1))
    fine = np.diff(t_ns) == 1_000_000
    assert (rk4.astype(bool) == fine).all()


def test_chunks_reassemble_to_the_whole_grid():
    scheme, reference = Scheme("v-fd"), SquareWave(0.0625, 2)
    whole, flags = scheme.grid(reference)
    parts = list(scheme.chunks(reference, max_steps=777))
    assert all(len(p[1]) <= 777 for p in parts)
    joined = np.concatenate([parts[0][0]] + [p[0][1:] for p in parts[1:]])
    np.testing.assert_array_equal(joined, whole)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), flags)


def test_square_wave_values_on_left_open_intervals():
    wave = SquareWave(0.25, 2)
    t = np.array([0, 1, 2_000_000_000, 2_000_000_001, 4_000_000_000, 4_000_000_001,
                  8_000_000_000, 8_000_000_001])
    np.testing.assert_array_equal(wave.values(t), [0, 8, 8, 0, 0, 8, 0, 0])
    np.testing.assert_array_equal(wave.targets(), [8, 0, 8, 0])


def test_step_reference():
    step = Step(duration=5.0)
    np.testing.assert_array_equal(step.values([0, 1, 5_000_000_000]), [0, 8, 8])
    assert step.targets() is None
    t_ns, _ = Scheme("v-fd").grid(step)
    assert len(t_ns) - 1 == 1000 + 400


def test_fixed_dt_grid():
    t_ns, rk4 = Scheme("rk4").grid(SquareWave(0.5, 1))
    assert len(t_ns) == 2001 and rk4.all()
    t_ns, _ = Scheme("fd", dt=0.003).grid(SquareWave(0.5, 1))
    assert np.diff(t_ns).max() == 3_000_000 and t_ns[-1] == 2_000_000_000
    with pytest.raises(ValueError):
        Scheme("fd", dt=-1.0)
