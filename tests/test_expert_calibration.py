"""The fusion's own calibration of the Hilbert and mirror experts (issue 16, sixth pass):
logit P -> w * (G_sigma * logit P) before the rule, unknown cells kept at 0.5, and with the map's
temperature T and weights T the fused map of the untempered map. The default since the seventh
pass: hilbert.temperature 4 with both weights 4; weights 1 and no blur leave the rule unwrapped."""

import numpy as np
import pytest
from pydantic import ValidationError

from hfrecon import expert_calibration as ec
from hfrecon.config import FusionConfig
from hfrecon.errors import ConfigError
from hfrecon.fusion import SpatialRule, fuse, order_ties, rule_from_config

NAMES = ["hilbert", "prior", "mirror", "counts"]


def _logit(p):
    p = np.asarray(p, np.float64)
    return np.log(p / (1.0 - p))


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-np.asarray(z, np.float64)))


def _grids(seed: int = 3, shape=(16, 14, 12)) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, 2.5, shape)
    h = _sigmoid(z).astype(np.float32)
    h[:, :, :3] = 0.5  # a slab no ray came near (UNKNOWN)
    m = _sigmoid(rng.normal(0.0, 2.0, shape)).astype(np.float32)
    m[:2] = 0.5
    counts = (1.0 - np.exp(-rng.poisson(0.3, shape) / 1.5)).astype(np.float32)
    prior = rng.uniform(0.05, 0.95, shape).astype(np.float32)
    return {"hilbert": h, "mirror": m, "prior": prior, "counts": counts}


def _temper(p, T):
    return _sigmoid(_logit(np.clip(p, 1e-7, 1 - 1e-7)) / T).astype(np.float32)


def test_weights_one_and_no_blur_do_not_wrap_the_rule_and_the_default_does():
    default = rule_from_config(FusionConfig())
    assert isinstance(default, ec.Calibrated) and default.weights == {"hilbert": 6.0, "mirror": 1.0}
    rule = rule_from_config(FusionConfig(hilbert_weight=1.0, mirror_weight=1.0))
    assert not isinstance(rule, ec.Calibrated)
    assert type(ec.inner(default)) is type(rule)
    assert ec.inner(rule) is rule
    g, mask = _grids(), np.ones((16, 14, 12), bool)
    same, r = ec.unwrap(g, mask, rule)
    assert same is g and r is rule


def test_weights_scale_the_log_odds_and_keep_unknown_cells():
    g = _grids()
    mask = np.zeros(g["hilbert"].shape, bool)
    mask[2:-2, 2:-2, 2:-2] = True
    for w in (0.5, 2.0, 3.0):
        out = ec.calibrate(g["hilbert"], w, 0.0, mask)
        assert out.dtype == np.float32
        known = g["hilbert"] != 0.5
        ok = known & (np.abs(w * _logit(g["hilbert"])) < 6)  # float32 precision
        np.testing.assert_allclose(_logit(out[ok]), w * _logit(g["hilbert"][ok]), rtol=1e-4,
                                   atol=1e-4)  # fmt: skip
        assert np.all(out[~known] == 0.5)
        # the same order of the cells: a monotone map of P
        order = np.argsort(g["hilbert"].ravel(), kind="stable")
        assert np.all(np.diff(out.ravel()[order].astype(np.float64)) >= 0)
    assert ec.calibrate(g["hilbert"], 1.0, 0.0, mask) is g["hilbert"]  # weight 1: the array


def test_temperature_and_equal_weights_give_the_untempered_fused_map():
    g = _grids()
    mask = np.zeros(g["hilbert"].shape, bool)
    mask[1:-1, 1:-1, :] = True
    base = rule_from_config(FusionConfig(hilbert_weight=1.0, mirror_weight=1.0))
    want = fuse(g, mask, base, NAMES, prior_weight=1.0)
    for T in (2.0, 4.0):
        hot = dict(g, hilbert=_temper(g["hilbert"], T), mirror=_temper(g["mirror"], T))
        hot["hilbert"][g["hilbert"] == 0.5] = 0.5
        hot["mirror"][g["mirror"] == 0.5] = 0.5
        cal = rule_from_config(FusionConfig(hilbert_weight=T, mirror_weight=T))
        assert isinstance(cal, ec.Calibrated) and isinstance(ec.inner(cal), SpatialRule)
        got = fuse(hot, mask, cal, NAMES, prior_weight=1.0)
        np.testing.assert_allclose(got, want, atol=2e-5)
        # without the fusion's weights the tempered map fuses to something else
        plain = fuse(hot, mask, base, NAMES, prior_weight=1.0)
        assert np.abs(plain - want).max() > 0.05
        # the tie order still runs through the wrapper (the same grid as the inner rule's)
        np.testing.assert_array_equal(
            order_ties(cal, got, hot, mask), order_ties(ec.inner(cal), got, hot, mask)
        )


def test_the_blur_smooths_the_log_odds_in_the_box_and_leaves_the_callers_grids():
    shape = (30, 30, 30)
    h = np.full(shape, _sigmoid(-2.0), np.float32)
    h[15, 15, 15] = _sigmoid(6.0)
    h[:, :, 27:] = 0.5
    mask = np.zeros(shape, bool)
    mask[8:22, 8:22, 8:22] = True
    keep = h.copy()
    rule = rule_from_config(
        FusionConfig(expert_blur_cells=1.5, hilbert_weight=1.0, mirror_weight=1.0)
    )
    grids, inner = ec.unwrap({"hilbert": h, "mirror": h.copy()}, mask, rule)
    assert inner is ec.inner(rule)
    np.testing.assert_array_equal(h, keep)  # the caller's array is untouched
    b = grids["hilbert"]
    assert b[15, 15, 15] < h[15, 15, 15] and b[15, 15, 16] > h[15, 15, 16]
    # the log-odds' mass is kept (a Gaussian of unit mass), the spike spreads over its neighbours
    z = _logit(b[8:22, 8:22, 8:22]) - (-2.0)
    assert abs(z.sum() - 8.0) < 0.05
    assert np.all(b[:, :, 27:] == 0.5)  # unknown cells stay unknown
    np.testing.assert_array_equal(b[:2], h[:2])  # far outside the box: as it was
    flat = np.full(shape, 0.3, np.float32)
    np.testing.assert_allclose(ec.calibrate(flat, 1.0, 2.0, mask), flat, atol=1e-6)


def test_bad_weights_are_config_errors():
    with pytest.raises(ValidationError):
        FusionConfig(hilbert_weight=0.0)
    with pytest.raises(ValidationError):
        FusionConfig(mirror_weight=-1.0)
    with pytest.raises(ValidationError):
        FusionConfig(expert_blur_cells=-0.5)
    with pytest.raises(ConfigError):
        ec.Calibrated(lambda e: e["hilbert"], hilbert_weight=float("nan"), mirror_weight=1.0,
                      blur=0.0)  # fmt: skip
    with pytest.raises(ConfigError):
        ec.Calibrated(lambda e: e["hilbert"], hilbert_weight=1.0, mirror_weight=1.0, blur=-1.0)
