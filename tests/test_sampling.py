"""The optimisers' samples of the unit cube (``core.sampling``) are scipy's own to the bit -
scrambled Sobol and Latin hypercube - for every tabulated dimension, seeds and counts, so
``auto`` draws the same points without importing ``scipy.stats`` (0.5 s in every worker)."""

import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy.stats import qmc

from sma_nodes.core.sampling import SOBOL_MAX_SIZE, latin_hypercube, sobol


def seeds():
    """Fresh every time: scipy counts a spawn in a given SeedSequence."""
    return [0, 1, 2**40 + 7, np.random.SeedSequence(5, spawn_key=(3,)),
            np.random.SeedSequence(11, spawn_key=(1002,))]


@pytest.mark.parametrize("size", range(1, SOBOL_MAX_SIZE + 3))
def test_sobol_and_latin_hypercube_equal_scipys(size):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy: counts that are not powers of two
        for k in range(len(seeds())):
            for count in (1, 2, 5, 32, 100):
                scipy_sobol = qmc.Sobol(d=size, scramble=True,
                                        rng=np.random.default_rng(seeds()[k])).random(count)
                scipy_lhs = qmc.LatinHypercube(d=size,
                                               rng=np.random.default_rng(seeds()[k])).random(count)
                assert np.array_equal(sobol(count, size, seeds()[k]), scipy_sobol)
                assert np.array_equal(latin_hypercube(count, size, seeds()[k]), scipy_lhs)


def test_a_seed_gives_the_same_sample_every_time_and_the_samples_fill_the_cube():
    seed = np.random.SeedSequence(7, spawn_key=(2,))
    first, again = sobol(64, 3, seed), sobol(64, 3, seed)
    assert np.array_equal(first, again)
    assert not np.array_equal(first, sobol(64, 3, np.random.SeedSequence(8)))
    # 64 = 2**6 Sobol points: every dyadic box of volume 1/64 (4 x 4 x 4) holds exactly one
    boxes = np.floor(first * 4).astype(int)
    assert len({tuple(b) for b in boxes}) == 64
    lhs = latin_hypercube(10, 4, 3)
    for axis in range(4):  # one point in each tenth of every axis
        assert sorted(np.floor(lhs[:, axis] * 10).astype(int)) == list(range(10))


def test_auto_never_imports_scipy_stats():
    code = ("import sys\n"
            "from sma_nodes.core import Gains, RunConfig, SquareWave\n"
            "from sma_nodes.core.optimise import optimise\n"
            "from sma_nodes.core.simulate import RunCost\n"
            "config = RunConfig(SquareWave(0.5, 1), Gains())\n"
            "result = optimise(RunCost(config, 'j1'), config.space(), [], method='auto', "
            "seed=1)\n"
            "print(sum(s.phase == 'search' for s in result.starts), "
            "'scipy.stats' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert int(out[0]) >= 3  # differential evolution is one of the first three searches
    assert out[1] == "False"
