"""Preisach simulator: the properties of chapter 2 and SPEC.md, against eq. 5.4 directly."""

import numpy as np
import pytest

from sma_nodes.core import FodSurface, Preisach

pytestmark = pytest.mark.quick  # the whole file is in the quick tier

SURFACE = FodSurface()


def feed(values, model=None):
    model = model or Preisach()
    return model, [model.update(v) for v in values]


def test_output_stays_within_saturation_bounds():
    rng = np.random.default_rng(7)
    model = Preisach()
    for u in rng.uniform(-20.0, 200.0, 20_000):
        y = model.update(u)
        assert 0.0 <= y <= 12.54 + 1e-12


def test_ascending_major_branch_is_F_u_u():
    u = np.linspace(0.5, 174.0, 300)
    _, ys = feed(u)
    np.testing.assert_allclose(ys, SURFACE.surface(u, u), rtol=0, atol=1e-12)


def test_first_order_descending_curve_is_F_alpha_beta():
    for alpha in (60.0, 95.0, 140.0):
        model, _ = feed(np.linspace(1.0, alpha, 50))
        betas = np.linspace(alpha - 0.5, 0.5, 80)
        _, ys = feed(betas, model)
        np.testing.assert_allclose(ys, SURFACE.surface(alpha, betas), rtol=0, atol=1e-12)


def test_saturations():
    model, _ = feed([50.0, 200.0])
    assert model.output == 12.54
    assert model.update(100.0) == pytest.approx(float(SURFACE.surface(174.1, 100.0)), abs=1e-12)
    assert model.update(-5.0) == 0.0
    assert model.corners() == [(174.1, 0.0), (0.0, 0.0)]


# Table 2.1 / Figure 2.13, with the thesis's symmetric inputs mapped onto [0, 174.1]
def to_u(v):
    return 87.05 + 10.0 * v


TABLE_2_1 = [
    ("A", 2, [2]), ("B", -1, [2, -1]), ("C", 1, [2, -1, 1]), ("D", -3, [2, -3]),
    ("E", 5, [5]), ("F", -2, [5, -2]), ("G", 3, [5, -2, 3]), ("H", 1, [5, -2, 3, 1]),
    ("I", 2, [5, -2, 3, 1, 2]),
]


def test_reduced_memory_sequence_of_table_2_1():
    model = Preisach()
    previous = 0.0
    for label, extremum, expected in TABLE_2_1:
        # reach each extremum through a monotone path, as in Figure 2.13
        for u in np.linspace(previous, to_u(extremum), 17)[1:]:
            model.update(u)
        previous = to_u(extremum)
        assert model.memory() == pytest.approx([to_u(v) for v in expected]), label


def test_wiping_out():
    """An extremum beyond an earlier one erases it: the output is as if it never happened."""
    with_history, _ = feed([to_u(v) for v in (2, -1, 1, -3, 4.0)])
    without, _ = feed([to_u(4.0)])
    assert with_history.output == pytest.approx(without.output, abs=1e-12)
    assert with_history.output == pytest.approx(float(SURFACE.surface(to_u(4), to_u(4))))
    # D (-3) wipes B and C: the output is the first descent from A to D
    model, _ = feed([to_u(v) for v in (2, -1, 1, -3)])
    assert model.output == pytest.approx(float(SURFACE.surface(to_u(2), to_u(-3))), abs=1e-12)


def test_minor_loops_between_the_same_extrema_are_congruent():
    loop = np.concatenate([np.linspace(60.0, 100.0, 41), np.linspace(100.0, 60.0, 41)[1:]])
    first, _ = feed([160.0, 60.0])
    second, _ = feed([140.0, 30.0, 120.0, 60.0])
    _, y1 = feed(loop, first)
    _, y2 = feed(loop, second)
    assert abs(y1[0] - y2[0]) > 0.1  # the two loops sit at different heights...
    np.testing.assert_allclose(np.subtract(y1, y1[0]), np.subtract(y2, y2[0]), atol=1e-12)
    assert y1[-1] == pytest.approx(y1[0], abs=1e-12)  # ...and each one closes


def test_rate_independence():
    """Only the extrema matter: dense and sparse sampling of the same path agree at every
    extremum and at the end."""
    extrema = [120.0, 40.0, 100.0, 70.0, 90.0]
    dense, sparse = Preisach(), Preisach()
    start = 0.0
    for target in extrema:
        for u in np.linspace(start, target, 500)[1:]:
            dense.update(u)
        sparse.update(target)
        start = target
        assert dense.output == pytest.approx(sparse.output, abs=1e-12)
    assert dense.memory() == sparse.memory()


def test_repeated_input_changes_nothing():
    model, ys = feed([80.0, 80.0, 80.0])
    assert ys[0] == ys[1] == ys[2]
    assert len(model.corners()) == 3


def test_staircase_grows_beyond_its_initial_capacity():
    model = Preisach(capacity=4)
    values = [170.0 - 1.0 * k if k % 2 == 0 else 1.0 + 1.0 * k for k in range(100)]
    reference = Preisach(capacity=256)
    for u in values:
        assert model.update(u) == reference.update(u)
    assert len(model.corners()) > 4
