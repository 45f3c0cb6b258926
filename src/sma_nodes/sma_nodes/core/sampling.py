# Copyright 2026 sma_nodes developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Samples of the unit cube for the optimisers' global phases: a scrambled Sobol sequence and
a Latin hypercube, equal to the bit to scipy's ``qmc.Sobol(d, scramble=True, rng=...)`` and
``qmc.LatinHypercube(d, rng=...)`` for the same generator (tested against scipy).

Why not scipy's own: ``scipy.stats`` takes 0.5 s to import beyond ``scipy.optimize`` (it
builds the docstrings of its distributions), in every process that draws a sample - each
worker of an optimisation's pool, a quarter of the main job's optimisation. The samples are
small (tens of points), so plain numpy does them in microseconds. Beyond the dimensions
tabulated here the Sobol sample comes from scipy after all."""

from __future__ import annotations

import numpy as np

Seed = int | np.random.SeedSequence | None

SOBOL_BITS = 30  # scipy's default: points are multiples of 2**-30
# Joe and Kuo's direction numbers (new-joe-kuo-6.21201, search criterion D(6), the set scipy
# ships) for dimensions 2, 3, ...: the degree s of the primitive polynomial, its coefficients
# a (as bits) and the initial numbers m_1 .. m_s. Dimension 1 is van der Corput's (all ones).
SOBOL_DIRECTIONS = (
    (1, 0, (1,)), (2, 1, (1, 3)), (3, 1, (1, 3, 1)), (3, 2, (1, 1, 1)),
    (4, 1, (1, 1, 3, 3)), (4, 4, (1, 3, 5, 13)), (5, 2, (1, 1, 5, 5, 17)),
    (5, 4, (1, 1, 5, 5, 5)), (5, 7, (1, 1, 7, 11, 19)), (5, 11, (1, 1, 5, 1, 1)),
    (5, 13, (1, 1, 1, 3, 11)), (5, 14, (1, 3, 5, 5, 31)), (6, 1, (1, 3, 3, 9, 7, 49)),
    (6, 13, (1, 1, 1, 15, 21, 21)), (6, 16, (1, 3, 1, 13, 27, 49)),
)
SOBOL_MAX_SIZE = len(SOBOL_DIRECTIONS) + 1


def _copy(seed: Seed) -> Seed:
    """``seed`` itself, or a copy of a ``SeedSequence`` (scipy counts a spawn in it)."""
    if not isinstance(seed, np.random.SeedSequence):
        return seed
    return np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key,
                                  pool_size=seed.pool_size,
                                  n_children_spawned=seed.n_children_spawned)


def _own(seed: Seed) -> np.random.Generator:
    """The generator scipy's samplers draw from: ``np.random.default_rng(seed)``'s first
    spawned child (a generator of their own), made without counting the spawn in a given
    ``SeedSequence``, so that the same seed always gives the same sample."""
    return np.random.default_rng(_copy(seed)).spawn(1)[0]


def _directions(size: int) -> np.ndarray:
    """The generator matrices' columns: ``v[d, j]``, the j-th direction number of dimension d
    as a ``SOBOL_BITS``-bit integer (Bratley and Fox's recurrence from the initial m)."""
    m = np.zeros((size, SOBOL_BITS), dtype=np.int64)
    m[0, :] = 1
    for d in range(1, size):
        s, a, initial = SOBOL_DIRECTIONS[d - 1]
        m[d, :s] = initial
        for j in range(s, SOBOL_BITS):
            value = m[d, j - s] ^ (m[d, j - s] << s)
            for k in range(1, s):
                if (a >> (s - 1 - k)) & 1:
                    value ^= m[d, j - k] << k
            m[d, j] = value
    return m << (SOBOL_BITS - 1 - np.arange(SOBOL_BITS))


def _bits(values: np.ndarray) -> np.ndarray:
    """The ``SOBOL_BITS`` bits of each value, the most significant first (last axis)."""
    return (values[..., None] >> (SOBOL_BITS - 1 - np.arange(SOBOL_BITS))) & 1


def sobol(count: int, size: int, seed: Seed) -> np.ndarray:
    """``count`` points of a Sobol sequence in ``size`` dimensions, scrambled by a random
    lower-triangular linear matrix and a random digital shift (Matousek's LMS + shift, drawn
    in scipy's order), in Gray-code order: scipy's ``qmc.Sobol(size, scramble=True,
    rng=np.random.default_rng(seed)).random(count)``."""
    if size > SOBOL_MAX_SIZE:
        from scipy.stats import qmc  # beyond the table

        return qmc.Sobol(d=size, scramble=True, rng=np.random.default_rng(_copy(seed))).random(
            count)
    rng = _own(seed)
    weights = np.int64(1) << np.arange(SOBOL_BITS)
    shift = rng.integers(2, size=(size, SOBOL_BITS), dtype=np.uint32).astype(np.int64) @ weights
    lower = np.tril(rng.integers(2, size=(size, SOBOL_BITS, SOBOL_BITS), dtype=np.uint32))
    lower[:, np.arange(SOBOL_BITS), np.arange(SOBOL_BITS)] = 1
    # each direction number's bits times the scrambling matrix, mod 2 (row p: bit 29 - p)
    scrambled = (_bits(_directions(size)) @ lower.transpose(0, 2, 1).astype(np.int64)) & 1
    v = scrambled @ weights[::-1]
    points = np.empty((count, size), dtype=np.int64)
    quasi = shift
    for i in range(count):
        points[i] = quasi
        zero = (~i & (i + 1)).bit_length() - 1  # the lowest 0 bit of i
        quasi = quasi ^ v[:, zero]
    return points * 2.0 ** -SOBOL_BITS


def latin_hypercube(count: int, size: int, seed: Seed) -> np.ndarray:
    """``count`` points of the unit cube, one in each of ``count`` equal slices of every
    axis, at a uniform place in its slice: scipy's ``qmc.LatinHypercube(size,
    rng=np.random.default_rng(seed)).random(count)``."""
    rng = _own(seed)
    place = rng.uniform(size=(count, size))
    slices = np.tile(np.arange(1, count + 1), (size, 1))
    for axis in range(size):
        rng.shuffle(slices[axis, :])
    return (slices.T - place) / count
