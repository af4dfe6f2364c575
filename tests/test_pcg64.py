"""The compiled PCG64 draws are numpy's: the same seeded states, the same values and the same
generator state afterwards as ``numpy.random.Generator`` itself."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from roundabout_env import pcg64

SEEDS = [*range(200), 2**31 - 1, 2**32 - 1, 2**32, 2**40 + 7, 2**64 + 3, 10**30 + 11, 2**200 + 12345]


@pytest.mark.parametrize("seed", SEEDS)
def test_seeded_state_is_default_rng_s(seed):
    assert pcg64.seeded_state(seed).tolist() == pcg64.load(np.random.default_rng(seed)).tolist()


@njit
def _uniforms(state, low, high, count):
    out = np.empty(count)
    for i in range(count):
        out[i] = pcg64.uniform(state, low, high)
    return out


@njit
def _integers(state, span, count):
    out = np.empty(count, dtype=np.int64)
    for i in range(count):
        out[i] = pcg64.bounded(state, span)
    return out


@njit
def _permutation(state, n):
    out = np.arange(n)
    for i in range(n - 1, 0, -1):
        j = pcg64.interval(state, i)
        out[i], out[j] = out[j], out[i]
    return out


def _same_state(state, rng) -> bool:
    return state.tolist() == pcg64.load(rng).tolist()


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_draws_and_state_afterwards_are_numpy_s(seed):
    """Interleaved uniform, bounded-integer and permutation draws (32-bit halves kept between
    calls, 64-bit draws beside them) give numpy's values and leave numpy's state."""
    rng = np.random.default_rng(seed)
    state = pcg64.load(rng)
    for round_ in range(50):
        span = (1, 2, 3, 6, 1000, 2**31, 2**32 - 2)[round_ % 7]
        assert _integers(state, span, 3).tolist() == rng.integers(0, span + 1, size=3).tolist()
        assert _uniforms(state, -2.0, 3.5, 5).tolist() == rng.uniform(-2.0, 3.5, size=5).tolist()
        n = 2 + round_ % 9
        assert _permutation(state, n).tolist() == rng.permutation(n).tolist()
        assert _same_state(state, rng)
    assert _permutation(state, 3).tolist() == rng.permutation(3).tolist()  # an odd 32-bit count
    assert _same_state(state, rng)


def test_store_sets_the_generator_and_other_bit_generators_are_refused():
    source, target = np.random.default_rng(5), np.random.default_rng(6)
    source.integers(0, 3)  # a 32-bit draw: the upper half of its 64-bit output is kept
    assert source.bit_generator.state["has_uint32"] == 1
    pcg64.store(target, pcg64.load(source))
    assert target.bit_generator.state == source.bit_generator.state
    assert target.uniform() == source.uniform()
    with pytest.raises(TypeError, match="PCG64.*MT19937"):
        pcg64.load(np.random.Generator(np.random.MT19937(0)))
