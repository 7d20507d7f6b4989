"""`Generator.permutation(n)` of numpy's PCG64 generator in a numba kernel, the same bits
(issue 18, fourteenth pass): the Hilbert map's learning step draws a permutation of its ~5000
points a frame (hilbert.py `_learn`), which numpy's own shuffle makes at ~9-16 ns a point
(45-77 us, 4-7 % of the default map's update on the side pass).

numpy (random/_generator.pyx `shuffle`, `_shuffle_raw`; distributions.c `random_interval`;
pcg64.h) shuffles `arange(n)` from the end: for i = n-1 .. 1 it swaps a[i] with a[j], j =
random_interval(i): the smallest all-ones mask >= i, then 32-bit draws (i < 2^32) ANDed with
it until one is <= i. A 32-bit draw is the low half of a 64-bit PCG64 output, the next one its
high half (`has_uint32`, `uinteger`). PCG64 (XSL-RR 128/64): state = state * MULT + inc mod
2^128, output rotr64(hi ^ lo, hi >> 58) of the new state. This module does the same in 128-bit
integers (two uint64 halves) on the generator's state, and writes the state back, so the
generator's next draw is the one numpy's permutation would have left (tests/test_perm.py).
Any other generator than PCG64, or n >= 2^32, takes numpy's own permutation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

_MULT_HI = np.uint64(0x2360ED051FC65DA4)  # PCG_DEFAULT_MULTIPLIER_128
_MULT_LO = np.uint64(0x4385DF649FCCF645)
_M64 = (1 << 64) - 1


_U32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)


@njit(cache=True, nogil=True, inline="always")
def _step(hi, lo, inc_hi, inc_lo):
    """(hi, lo) of (hi:lo) * MULT + (inc_hi:inc_lo) mod 2^128, in uint64 halves: lo * MULT_LO
    in full (32-bit limbs), the cross products mod 2^64, then the increment with its carry."""
    a0, a1 = lo & _U32, lo >> _S32
    b0, b1 = _MULT_LO & _U32, _MULT_LO >> _S32
    ll, lh, hl = a0 * b0, a0 * b1, a1 * b0
    mid = (ll >> _S32) + (lh & _U32) + (hl & _U32)
    p_lo = (ll & _U32) | (mid << _S32)
    p_hi = a1 * b1 + (lh >> _S32) + (hl >> _S32) + (mid >> _S32)
    p_hi += hi * _MULT_LO + lo * _MULT_HI
    n_lo = p_lo + inc_lo
    n_hi = p_hi + inc_hi + (np.uint64(1) if n_lo < p_lo else np.uint64(0))
    return n_hi, n_lo


@njit(cache=True, nogil=True)
def _shuffled(orders, st):
    """Each row of `orders` (rows, n) int64 := numpy's permutation(n), the rows drawn in turn
    from the PCG64 state st (6,) uint64 = (state hi, state lo, inc hi, inc lo, has_uint32,
    uinteger), which is left as the generator's state after them."""
    hi, lo, inc_hi, inc_lo = st[0], st[1], st[2], st[3]
    has32, u32 = st[4], st[5]
    n = orders.shape[1]
    low32 = np.uint64(0xFFFFFFFF)
    for e in range(orders.shape[0]):
        a = orders[e]
        for i in range(n):
            a[i] = i
        for i in range(n - 1, 0, -1):
            mask = np.uint64(i)
            mask |= mask >> np.uint64(1)
            mask |= mask >> np.uint64(2)
            mask |= mask >> np.uint64(4)
            mask |= mask >> np.uint64(8)
            mask |= mask >> np.uint64(16)
            while True:
                if has32:
                    has32 = np.uint64(0)
                    v = u32
                else:
                    hi, lo = _step(hi, lo, inc_hi, inc_lo)
                    x = hi ^ lo
                    rot = hi >> np.uint64(58)
                    out = (x >> rot) | (x << ((np.uint64(64) - rot) & np.uint64(63)))
                    has32 = np.uint64(1)
                    u32 = out >> np.uint64(32)
                    v = out & low32
                v &= mask
                if v <= np.uint64(i):
                    break
            j = np.int64(v)
            t = a[i]
            a[i] = a[j]
            a[j] = t
    st[0], st[1], st[4], st[5] = hi, lo, has32, u32


def permutations(rng: np.random.Generator, rows: int, n: int) -> np.ndarray:
    """(rows, n) int64: `rng.permutation(n)` drawn `rows` times, with numpy's bits; `rng` left
    as numpy leaves it."""
    orders = np.empty((rows, n), dtype=np.int64)
    bg = rng.bit_generator
    if type(bg) is not np.random.PCG64 or n >= 2**32:
        for e in range(rows):
            orders[e] = rng.permutation(n)
        return orders
    s = bg.state
    state, inc = s["state"]["state"], s["state"]["inc"]
    st = np.array(
        [state >> 64, state & _M64, inc >> 64, inc & _M64, s["has_uint32"], s["uinteger"]],
        dtype=np.uint64,
    )
    _shuffled(orders, st)
    s["state"]["state"] = (int(st[0]) << 64) | int(st[1])
    s["has_uint32"], s["uinteger"] = int(st[4]), int(st[5])
    bg.state = s
    return orders


# -- default_rng([a, b, ...]) without its objects: SeedSequence and PCG64's seeding -------------
# numpy/random/bit_generator.pyx (SeedSequence: `mix_entropy`, `generate_state`) and pcg64.c
# (`pcg64_set_seed`: state 0, inc = 2 initseq + 1, a step, state += initstate, a step): the
# same state as `np.random.default_rng(entropy)` for words in [0, 2^32), at ~1/10 of its
# ~10 us (three a frame in the map's update).
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R, _M32 = 0xCA01F9DD, 0x4973F715, 0xFFFFFFFF


@njit(cache=True, nogil=True)
def _seed_state(words, out):
    """out (4,) uint64 := PCG64's (state hi, state lo, inc hi, inc lo) seeded by SeedSequence
    (entropy `words` (k,) uint64, each < 2^32, pool size 4, no spawn key)."""
    pool = np.zeros(4, dtype=np.uint64)
    h = np.uint64(_INIT_A)
    m32 = np.uint64(_M32)
    for i in range(4):  # hashmix of the entropy (or of 0) into the pool
        v = words[i] if i < words.size else np.uint64(0)
        v ^= h
        h = (h * np.uint64(_MULT_A)) & m32
        v = (v * h) & m32
        pool[i] = v ^ (v >> np.uint64(16))
    for i_src in range(4):
        for i_dst in range(4):
            if i_src != i_dst:
                v = pool[i_src] ^ h
                h = (h * np.uint64(_MULT_A)) & m32
                v = (v * h) & m32
                v ^= v >> np.uint64(16)
                r = (np.uint64(_MIX_L) * pool[i_dst] - np.uint64(_MIX_R) * v) & m32
                pool[i_dst] = r ^ (r >> np.uint64(16))
    for i_src in range(4, words.size):
        for i_dst in range(4):
            v = words[i_src] ^ h
            h = (h * np.uint64(_MULT_A)) & m32
            v = (v * h) & m32
            v ^= v >> np.uint64(16)
            r = (np.uint64(_MIX_L) * pool[i_dst] - np.uint64(_MIX_R) * v) & m32
            pool[i_dst] = r ^ (r >> np.uint64(16))
    hb = np.uint64(_INIT_B)
    w = np.zeros(8, dtype=np.uint64)  # generate_state(4, uint64): 8 words, 2 a uint64 (LE)
    for i in range(8):
        v = pool[i % 4] ^ hb
        hb = (hb * np.uint64(_MULT_B)) & m32
        v = (v * hb) & m32
        w[i] = v ^ (v >> np.uint64(16))
    s_hi, s_lo = w[0] | (w[1] << np.uint64(32)), w[2] | (w[3] << np.uint64(32))
    q_hi, q_lo = w[4] | (w[5] << np.uint64(32)), w[6] | (w[7] << np.uint64(32))
    inc_hi = (q_hi << np.uint64(1)) | (q_lo >> np.uint64(63))
    inc_lo = (q_lo << np.uint64(1)) | np.uint64(1)
    hi, lo = _step(np.uint64(0), np.uint64(0), inc_hi, inc_lo)
    lo2 = lo + s_lo
    hi = hi + s_hi + (np.uint64(1) if lo2 < lo else np.uint64(0))
    hi, lo = _step(hi, lo2, inc_hi, inc_lo)
    out[0], out[1], out[2], out[3] = hi, lo, inc_hi, inc_lo


def reseed(rng: np.random.Generator, entropy: list[int]) -> np.random.Generator:
    """`rng` (a PCG64 Generator) put in the state of `np.random.default_rng(entropy)` and
    returned; a new `default_rng(entropy)` where a word is not in [0, 2^32) or rng not PCG64."""
    if type(rng.bit_generator) is not np.random.PCG64 or not all(
        isinstance(e, int) and 0 <= e <= _M32 for e in entropy
    ):
        return np.random.default_rng(entropy)
    st = np.empty(4, dtype=np.uint64)
    _seed_state(np.array(entropy, dtype=np.uint64), st)
    state = {"state": (int(st[0]) << 64) | int(st[1]), "inc": (int(st[2]) << 64) | int(st[3])}
    new: Any = {"bit_generator": "PCG64", "state": state, "has_uint32": 0, "uinteger": 0}
    rng.bit_generator.state = new
    return rng
