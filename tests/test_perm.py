"""hfrecon.mapping._perm: numpy's `Generator.permutation(n)` in a kernel, the same bits."""

import numpy as np
import pytest

from hfrecon.mapping._perm import permutations, reseed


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


@pytest.mark.parametrize(
    "entropy",
    [
        [0],
        [0, 0],
        [0, 5],
        [0, 5, 1],
        [0, 5, 2],
        [7, 250, 1],
        [2**32 - 1, 12345, 2],
        [1, 2, 3, 4, 5, 6],
    ],
)
def test_reseed_gives_default_rngs_state_and_draws(entropy):
    rng = np.random.default_rng(99)
    rng.integers(0, 7, dtype=np.uint32)  # a half-used 32-bit draw: reseed clears it
    got, want = reseed(rng, entropy), np.random.default_rng(entropy)
    assert got is rng and got.bit_generator.state == want.bit_generator.state
    assert got.random(3).tolist() == want.random(3).tolist()


def test_reseed_over_many_frames_and_outside_its_words():
    rng = np.random.default_rng(0)
    for f in range(0, 5000, 7):
        for k in ([0, f], [3, f, 1], [3, f, 2]):
            assert (
                reseed(rng, k).bit_generator.state == np.random.default_rng(k).bit_generator.state
            )
    big = reseed(rng, [2**40, 3])  # a word beyond 32 bits: numpy's own default_rng
    assert big is not rng and big.random() == np.random.default_rng([2**40, 3]).random()
    with pytest.raises(ValueError):
        reseed(rng, [-1, 3])  # as default_rng
