"""Compiled math that rounds as CPython's does, for compiled ports of Python code that must give
the same bits (the gap-acceptance driver, :mod:`agents.drivers.gap_acceptance`).

Numba's ``math.hypot`` calls the C library's ``hypot``, which differs in the last bit from
CPython's ``math.hypot`` for some pairs; CPython computes a correctly rounded hypot of its own
(``vector_norm`` in Modules/mathmodule.c), ported here. CPython's ``x ** 2`` is the C library's
``pow(x, 2.0)``, which differs from ``x * x`` for some numbers; a compiled ``x ** 2.0`` with the
constant exponent becomes ``x * x``, so :func:`python_pow` takes its exponent at run time (the
compiler cannot fold it and calls the C library's ``pow``, as CPython does).
tests/test_cpython_math.py holds both to CPython's results and finds such pairs and numbers.
"""

from __future__ import annotations

import math

from numba import njit

#: The smallest normal float64, below which CPython's hypot rescales its inputs.
_DBL_MIN = 2.2250738585072014e-308
#: Veltkamp's splitting constant for float64, 2**27 + 1.
_SPLIT = 134217729.0


@njit(cache=True)
def _product_error(x, y, z):
    """x·y − z exactly, for z = fl(x·y) (Dekker's product: the same value as CPython's
    ``fma(x, y, -z)``, without an fma instruction)."""
    c = _SPLIT * x
    x_hi = c - (c - x)
    x_lo = x - x_hi
    c = _SPLIT * y
    y_hi = c - (c - y)
    y_lo = y - y_hi
    return (((x_hi * y_hi - z) + x_hi * y_lo) + x_lo * y_hi) + x_lo * y_lo


@njit(cache=True)
def python_hypot(x, y):
    """CPython's ``math.hypot(x, y)`` bit for bit (``vector_norm`` of (|x|, |y|): scaled by a power
    of two, squares summed with their exact errors, a square root with a differential correction)."""
    x, y = abs(x), abs(y)
    if math.isinf(x) or math.isinf(y):
        return math.inf
    if math.isnan(x) or math.isnan(y):
        return math.nan
    largest = x if x > y else y
    if largest == 0.0:
        return largest
    _, exponent = math.frexp(largest)
    if exponent < -1023:  # subnormal: scaled to normal numbers first
        return _DBL_MIN * python_hypot(x / _DBL_MIN, y / _DBL_MIN)
    scale = math.ldexp(1.0, -exponent)
    total, frac1, frac2 = 1.0, 0.0, 0.0
    for value in (x, y):
        value *= scale
        square = value * value
        frac1 += _product_error(value, value, square)
        new_total = total + square
        frac2 += (total - new_total) + square
        total = new_total
    h = math.sqrt(total - 1.0 + (frac1 + frac2))
    square = -h * h
    frac1 += _product_error(-h, h, square)
    new_total = total + square
    frac2 += (total - new_total) + square
    total = new_total
    h += (total - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


@njit(cache=True)
def python_pow(x, exponent):
    """CPython's ``x ** exponent`` for floats: the C library's ``pow`` (pass the exponent at run
    time, not as a constant, or the compiler may replace the call)."""
    return x**exponent
