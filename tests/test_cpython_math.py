"""The compiled hypot and pow of agents/drivers/cpython_math.py give CPython's bits."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from agents.drivers.cpython_math import python_hypot, python_pow


@njit(cache=True)
def hypots(xs, ys, out):
    for i in range(xs.shape[0]):
        out[i] = python_hypot(xs[i], ys[i])


def test_hypot_is_cpythons_on_road_distances_and_the_edge_cases():
    rng = np.random.default_rng(0)
    # distances on the road (metres) and far beyond, and numbers near the subnormal range
    xs = np.concatenate([rng.normal(0.0, scale, 50_000) for scale in (1.0, 30.0, 1e6, 1e-300)])
    ys = np.concatenate([rng.normal(0.0, scale, 50_000) for scale in (1.0, 30.0, 1e6, 1e-300)])
    edges = [
        0.0,
        -0.0,
        5e-324,
        1e-310,
        2.0**-1022,
        1.0,
        3.0,
        4.0,
        0.1,
        1.7e308,
        math.inf,
        -math.inf,
        math.nan,
    ]
    xs = np.concatenate([xs, np.repeat(edges, len(edges))])
    ys = np.concatenate([ys, np.tile(edges, len(edges))])
    out = np.empty_like(xs)
    hypots(xs, ys, out)
    expected = np.array([math.hypot(x, y) for x, y in zip(xs.tolist(), ys.tolist())])
    np.testing.assert_array_equal(out, expected)  # NaN where CPython gives NaN, bit for bit elsewhere
    # the C library's hypot (numpy's) differs in the last bit for some of the random pairs
    random = slice(0, 200_000)
    assert (np.hypot(xs[random], ys[random]) != expected[random]).sum() > 100


def test_pow_with_a_run_time_exponent_is_cpythons_square():
    values = np.random.default_rng(1).uniform(0.0, 4.0, 100_000).tolist()
    squares = [python_pow(value, 2.0) for value in values]
    assert squares == [value**2 for value in values]
    assert any(value**2 != value * value for value in values)  # why x * x would not do
