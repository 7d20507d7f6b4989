import numpy as np
import pytest

from hfrecon.errors import ConfigError
from hfrecon.fusion import RULES, check_experts, fuse, get_rule, poe, product


def test_product_is_the_hadamard_product():
    h = np.array([0.9, 0.5, 0.2])
    g = np.array([0.5, 0.4, 1.0])
    np.testing.assert_allclose(product({"hilbert": h, "prior": g}), [0.45, 0.2, 0.2])


def test_poe_is_the_normalised_product():
    h = np.array([0.9, 0.2])
    g = np.array([0.8, 0.6])
    want = h * g / (h * g + (1 - h) * (1 - g))
    np.testing.assert_allclose(poe({"hilbert": h, "prior": g}), want)
    np.testing.assert_allclose(want, [0.72 / 0.74, 0.12 / 0.44])


def test_poe_treats_one_half_as_no_information():
    h = np.array([0.1, 0.7, 0.95])
    np.testing.assert_allclose(poe({"hilbert": h, "prior": np.full(3, 0.5)}), h)


def test_three_experts_fuse():
    p = {"hilbert": np.array([0.5]), "prior": np.array([0.5]), "mirror": np.array([0.5])}
    np.testing.assert_allclose(product(p), [0.125])
    np.testing.assert_allclose(poe(p), [0.5])


def test_unknown_rule_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="valid rules: counts_x_fused, poe, poe_x_prior, product"):
        get_rule("hadamard")  # pyright: ignore[reportArgumentType] (a name not in RuleName on purpose)
    assert {"product", "poe"} <= set(RULES)


@pytest.mark.parametrize(
    "names, match",
    [([], "empty"), (["hilbert", "octomap"], "octomap"), (["prior", "prior"], "twice")],
)
def test_bad_expert_lists(names, match):
    with pytest.raises(ConfigError, match=match):
        check_experts(names)


def test_fuse_uses_the_rule_inside_the_box_and_hilbert_outside():
    h = np.full((2, 2, 1), 0.8, np.float32)
    g = np.full((2, 2, 1), 0.5, np.float32)
    mask = np.zeros((2, 2, 1), bool)
    mask[0, 0, 0] = True
    out = fuse({"hilbert": h, "prior": g}, mask, product, ["hilbert", "prior"])
    assert out.dtype == np.float32
    assert out[0, 0, 0] == pytest.approx(0.4)
    np.testing.assert_array_equal(out[~mask], np.float32(0.8))


def test_fuse_leaves_out_missing_experts():
    h = np.full((1, 1, 2), 0.7, np.float32)
    out = fuse({"hilbert": h}, np.ones((1, 1, 2), bool), product, ["hilbert"])
    np.testing.assert_allclose(out, 0.7)
