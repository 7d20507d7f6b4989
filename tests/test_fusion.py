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
    out = fuse({"hilbert": h, "prior": g}, mask, product, ["hilbert", "prior"], prior_weight=1.0)
    assert out.dtype == np.float32
    assert out[0, 0, 0] == pytest.approx(0.4)
    np.testing.assert_array_equal(out[~mask], np.float32(0.8))


def test_fuse_leaves_out_missing_experts():
    h = np.full((1, 1, 2), 0.7, np.float32)
    out = fuse({"hilbert": h}, np.ones((1, 1, 2), bool), product, ["hilbert"], prior_weight=1.0)
    np.testing.assert_allclose(out, 0.7)


def _three(n=5, seed=0):
    rng = np.random.default_rng(seed)
    return {
        k: rng.uniform(0.01, 0.99, (n, 1, 1)).astype(np.float32)
        for k in ("hilbert", "prior", "mirror")
    }


@pytest.mark.parametrize("rule", ["product", "poe", "poe_x_prior", "counts_x_fused"])
def test_prior_weight_one_is_the_prior_as_it_is_and_zero_leaves_it_out(rule):
    grids = _three()
    mask = np.ones((5, 1, 1), bool)
    mask[0] = False
    names = ["hilbert", "prior", "mirror"]
    full = fuse(grids, mask, RULES[rule], names, prior_weight=1.0)
    want = np.array(grids["hilbert"])
    want[mask] = np.clip(RULES[rule]({k: v[mask] for k, v in grids.items()}), 0, 1)
    np.testing.assert_array_equal(full, want)  # bit for bit: no tempering at 1
    none = fuse(grids, mask, RULES[rule], names, prior_weight=0.0)
    without = fuse(grids, mask, RULES[rule], ["hilbert", "mirror"], prior_weight=1.0)
    np.testing.assert_array_equal(none, without)
    # in between: continuous at both ends and between the two
    near0 = fuse(grids, mask, RULES[rule], names, prior_weight=1e-6)
    near1 = fuse(grids, mask, RULES[rule], names, prior_weight=1 - 1e-6)
    np.testing.assert_allclose(near0, none, atol=1e-4)
    np.testing.assert_allclose(near1, full, atol=1e-4)
    half = fuse(grids, mask, RULES[rule], names, prior_weight=0.5)
    lo, hi = np.minimum(full, none), np.maximum(full, none)
    assert np.all((half >= lo - 1e-6) & (half <= hi + 1e-6))


def test_prior_weight_scales_the_log_odds_in_poe_and_the_log_in_products():
    h, g = np.array([0.7]), np.array([0.2])
    mask = np.ones(1, bool)
    grids = {"hilbert": h, "prior": g}
    z = np.log(0.7 / 0.3) + 0.5 * np.log(0.2 / 0.8)
    out = fuse(grids, mask, RULES["poe"], ["hilbert", "prior"], prior_weight=0.5)
    np.testing.assert_allclose(out, 1 / (1 + np.exp(-z)), rtol=1e-6)
    out = fuse(grids, mask, RULES["product"], ["hilbert", "prior"], prior_weight=0.5)
    np.testing.assert_allclose(out, 0.7 * np.sqrt(0.2), rtol=1e-6)


@pytest.mark.parametrize("w", [-0.1, 1.5])
def test_prior_weight_outside_0_1_is_refused(w):
    with pytest.raises(ConfigError, match=r"\[0, 1\]"):
        fuse(_three(), np.ones((5, 1, 1), bool), poe, ["hilbert", "prior"], prior_weight=w)
