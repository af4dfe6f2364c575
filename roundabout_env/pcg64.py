"""numpy's PCG64 random streams drawn in compiled code, on a state array instead of a Generator.

A ``numpy.random.Generator`` handed to a numba function is unboxed at every call (its bit
generator's ctypes interface, three ``ctypes.cast`` calls): about 20 µs, as long as drawing a
whole two-car encounter. The compiled samplers draw on a :data:`STATE_WORDS` uint64 array
instead (:func:`load` it from a Generator, :func:`store` it back, a few µs each), with numpy's
own algorithms, so that the draws, and the generator's state afterwards, are numpy's bit for bit
(tests/test_scenario_sampler.py, tests/test_pcg64.py):

* the bit generator: PCG64 (XSL-RR 128/64, numpy's default), its 32-bit outputs halves of a
  64-bit one, the upper half kept for the next call, as numpy's ``pcg64_next32`` does;
* :func:`uniform`, :func:`bounded` and :func:`interval`: numpy's ``random_uniform``,
  ``buffered_bounded_lemire_uint32`` (``Generator.integers`` of a range up to 2³²) and
  ``random_interval`` (``Generator.permutation``'s and ``shuffle``'s index draws, of arrays
  up to 2³² long);
* :func:`seeded_state`: the state of ``numpy.random.default_rng(seed)`` (as
  ``gymnasium.utils.seeding.np_random(seed)`` makes it: ``SeedSequence(seed)``'s pool,
  ``generate_state(4, uint64)``, PCG64's seeding), without building the SeedSequence (~25 µs).

The draws are inlined into the kernels that call them (``inline="always"``: no reference counted
on the state array per draw). State array (uint64): [state high 64 bits, state low, increment
high, increment low, has_uint32 (0 or 1), uinteger (the kept upper half)], the fields of
``bit_generator.state``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Length of a state array.
STATE_WORDS = 6
_MASK64 = (1 << 64) - 1
#: PCG's 128-bit multiplier (PCG_DEFAULT_MULTIPLIER_128), high and low 64 bits.
_MULT_HIGH, _MULT_LOW = np.uint64(0x2360ED051FC65DA4), np.uint64(0x4385DF649FCCF645)
_LOW32 = np.uint64(0xFFFFFFFF)
#: SeedSequence's hash constants (numpy/random/bit_generator.pyx).
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_MULT_L, _MIX_MULT_R = 0xCA01F9DD, 0x4973F715
_POOL_SIZE = 4


def load(rng: np.random.Generator) -> np.ndarray:
    """The state array of ``rng``'s PCG64 bit generator (a TypeError for any other)."""
    state = _pcg64_state(rng)
    pcg = state["state"]
    words = (pcg["state"] >> 64, pcg["state"] & _MASK64, pcg["inc"] >> 64, pcg["inc"] & _MASK64)
    return np.array([*words, state["has_uint32"], state["uinteger"]], dtype=np.uint64)


def store(rng: np.random.Generator, state: np.ndarray) -> None:
    """Set ``rng``'s PCG64 bit generator to the state array ``state``."""
    high, low, inc_high, inc_low, has_uint32, uinteger = state.tolist()
    rng.bit_generator.state = {
        "bit_generator": "PCG64",
        "state": {"state": high << 64 | low, "inc": inc_high << 64 | inc_low},
        "has_uint32": has_uint32,
        "uinteger": uinteger,
    }


def _pcg64_state(rng) -> dict:
    """``rng.bit_generator.state``, or a TypeError naming what was given unless it is PCG64."""
    bit_generator = getattr(rng, "bit_generator", None)
    if not isinstance(bit_generator, np.random.PCG64):
        raise TypeError(
            "the scenario sampler draws numpy's PCG64 streams: give a numpy.random.Generator on PCG64 "
            f"(numpy.random.default_rng(seed)), got {type(rng).__name__}"
            + ("" if bit_generator is None else f" on {type(bit_generator).__name__}")
        )
    return bit_generator.state


def seeded_state(seed: int) -> np.ndarray:
    """The state array of ``numpy.random.default_rng(seed)``, ``seed`` a non-negative int."""
    words = []
    while True:  # SeedSequence's entropy: the int's 32-bit words, least significant first
        words.append(seed & 0xFFFFFFFF)
        seed >>= 32
        if not seed:
            break
    state = np.empty(STATE_WORDS, dtype=np.uint64)
    _seed(np.array(words, dtype=np.uint32), state)
    return state


@njit(cache=True)
def _hashmix(value, hash_const):
    """SeedSequence's ``hashmix`` (uint32 arithmetic in uint64): (hashed value, next constant)."""
    value = (value ^ hash_const) & _LOW32
    hash_const = (hash_const * np.uint64(_MULT_A)) & _LOW32
    value = (value * hash_const) & _LOW32
    return value ^ (value >> np.uint64(16)), hash_const


@njit(cache=True)
def _mix(x, y):
    result = (np.uint64(_MIX_MULT_L) * x - np.uint64(_MIX_MULT_R) * y) & _LOW32
    return result ^ (result >> np.uint64(16))


@njit(cache=True)
def _seed(entropy, state):
    """``state`` of PCG64 seeded by ``SeedSequence`` of the uint32 words ``entropy``: the pool
    (``mix_entropy``), ``generate_state(4, uint64)``, then ``pcg64_set_seed``."""
    pool = np.empty(_POOL_SIZE, dtype=np.uint64)
    hash_const = np.uint64(_INIT_A)
    for i in range(_POOL_SIZE):
        word = np.uint64(entropy[i]) if i < entropy.shape[0] else np.uint64(0)
        pool[i], hash_const = _hashmix(word, hash_const)
    for source in range(_POOL_SIZE):
        for target in range(_POOL_SIZE):
            if source != target:
                hashed, hash_const = _hashmix(pool[source], hash_const)
                pool[target] = _mix(pool[target], hashed)
    for source in range(_POOL_SIZE, entropy.shape[0]):
        for target in range(_POOL_SIZE):
            hashed, hash_const = _hashmix(np.uint64(entropy[source]), hash_const)
            pool[target] = _mix(pool[target], hashed)
    words = np.empty(4, dtype=np.uint64)  # generate_state(4, uint64): 8 uint32, paired little-endian
    hash_const = np.uint64(_INIT_B)
    for i in range(8):
        value = (pool[i % _POOL_SIZE] ^ hash_const) & _LOW32
        hash_const = (hash_const * np.uint64(_MULT_B)) & _LOW32
        value = (value * hash_const) & _LOW32
        value ^= value >> np.uint64(16)
        if i % 2 == 0:
            words[i // 2] = value
        else:
            words[i // 2] |= value << np.uint64(32)
    # pcg_setseq_128_srandom_r: state 0, inc = (seq << 1) | 1, step, state += seed, step
    state[0], state[1] = 0, 0
    state[2] = (words[2] << np.uint64(1)) | (words[3] >> np.uint64(63))
    state[3] = (words[3] << np.uint64(1)) | np.uint64(1)
    _step(state)
    low = state[1] + words[1]
    state[0] = state[0] + words[0] + (np.uint64(1) if low < state[1] else np.uint64(0))
    state[1] = low
    _step(state)
    state[4], state[5] = 0, 0


@njit(cache=True, inline="always")
def _mul_high(a, b):
    """The upper 64 bits of the 128-bit product of the uint64 ``a`` and ``b``."""
    a0, a1, b0, b1 = a & _LOW32, a >> np.uint64(32), b & _LOW32, b >> np.uint64(32)
    cross0, cross1 = a0 * b1, a1 * b0
    middle = ((a0 * b0) >> np.uint64(32)) + (cross0 & _LOW32) + (cross1 & _LOW32)
    return a1 * b1 + (cross0 >> np.uint64(32)) + (cross1 >> np.uint64(32)) + (middle >> np.uint64(32))


@njit(cache=True, inline="always")
def _step(state):
    """PCG's LCG step on the 128-bit state: state = state × multiplier + increment."""
    high, low = state[0], state[1]
    product_low = low * _MULT_LOW
    product_high = _mul_high(low, _MULT_LOW) + low * _MULT_HIGH + high * _MULT_LOW
    new_low = product_low + state[3]
    state[0] = product_high + state[2] + (np.uint64(1) if new_low < product_low else np.uint64(0))
    state[1] = new_low


@njit(cache=True, inline="always")
def next_uint64(state):
    """numpy's ``pcg64_next64``: step, then the XSL-RR output of the new state."""
    _step(state)
    value = state[0] ^ state[1]
    rotation = state[0] >> np.uint64(58)
    return (value >> rotation) | (value << ((np.uint64(64) - rotation) & np.uint64(63)))


@njit(cache=True, inline="always")
def next_uint32(state):
    """numpy's ``pcg64_next32``: the kept upper half of the last 64-bit output if there is one,
    else the lower half of a new one (its upper half kept)."""
    if state[4]:
        state[4] = 0
        return state[5]
    value = next_uint64(state)
    state[4], state[5] = 1, value >> np.uint64(32)
    return value & _LOW32


@njit(cache=True, inline="always")
def uniform(state, low, high):
    """``Generator.uniform(low, high)``: low + (high − low) × a double of 53 random bits."""
    return low + (high - low) * (np.float64(next_uint64(state) >> np.uint64(11)) * (1.0 / 9007199254740992.0))


@njit(cache=True, inline="always")
def bounded(state, span):
    """A uint64 uniform in 0..``span`` (``span`` < 2³² − 1): numpy's
    ``buffered_bounded_lemire_uint32``, Lemire's multiply-and-reject on 32-bit outputs."""
    excluded = np.uint64(span) + np.uint64(1)
    product = next_uint32(state) * excluded
    leftover = product & _LOW32
    if leftover < excluded:
        threshold = (np.uint64(0x100000000) - excluded) % excluded
        while leftover < threshold:
            product = next_uint32(state) * excluded
            leftover = product & _LOW32
    return product >> np.uint64(32)


@njit(cache=True, inline="always")
def interval(state, top):
    """A uint64 uniform in 0..``top`` (``top`` < 2³²): numpy's ``random_interval``, masked
    rejection on 32-bit outputs (0 without a draw for ``top`` = 0)."""
    top = np.uint64(top)
    if top == 0:
        return np.uint64(0)
    mask = top
    for shift in (1, 2, 4, 8, 16):
        mask |= mask >> np.uint64(shift)
    value = next_uint32(state) & mask
    while value > top:
        value = next_uint32(state) & mask
    return value
