"""hfrecon.mapping._perm: numpy's `Generator.permutation(n)` in a kernel, the same bits."""

import numpy as np
import pytest

from hfrecon.mapping._perm import permutations


@pytest.mark.parametrize("n", [0, 1, 2, 3, 5, 64, 65, 1000, 4850, 65537, 300001])
@pytest.mark.parametrize("rows", [1, 3])
def test_the_permutations_and_the_generator_after_them_are_numpys(n, rows):
    for seed in ([0, 7, 1], [3, 0, 1], 12345):
        ref, rng = np.random.default_rng(seed), np.random.default_rng(seed)
        want = np.stack([ref.permutation(n) for _ in range(rows)]).reshape(rows, n)
        got = permutations(rng, rows, n)
        assert got.dtype == np.int64 and got.shape == (rows, n)
        assert np.array_equal(got, want)
        assert rng.bit_generator.state == ref.bit_generator.state
        assert rng.integers(0, 2**32, 5).tolist() == ref.integers(0, 2**32, 5).tolist()


def test_a_half_used_32_bit_draw_is_taken_first():
    """numpy keeps the high half of a 64-bit draw for the next 32-bit one (`has_uint32`)."""
    ref, rng = np.random.default_rng(5), np.random.default_rng(5)
    for g in (ref, rng):
        g.integers(0, 7, dtype=np.uint32)  # one 32-bit draw: the other half is kept
    assert rng.bit_generator.state["has_uint32"] == 1
    want = np.stack([ref.permutation(777), ref.permutation(777)])
    assert np.array_equal(permutations(rng, 2, 777), want)
    assert rng.bit_generator.state == ref.bit_generator.state


def test_another_bit_generator_takes_numpys_own_permutation():
    ref, rng = np.random.Generator(np.random.MT19937(4)), np.random.Generator(np.random.MT19937(4))
    assert np.array_equal(
        permutations(rng, 2, 500), np.stack([ref.permutation(500) for _ in range(2)])
    )
    assert rng.random() == ref.random()


def test_the_kernel_is_not_the_identity():
    got = permutations(np.random.default_rng(0), 1, 1000)[0]
    assert sorted(got.tolist()) == list(range(1000)) and (got != np.arange(1000)).sum() > 900
