"""hfrecon.fusion_blind: the prior where no other expert looked, on its own ridge."""

import numpy as np
import pytest

from hfrecon.errors import ConfigError
from hfrecon.fusion_blind import blind_cells, prior_in_blind

N, R = 32, 10.0


def _shell():
    """A sphere of radius R cells: P_g 0.97 on it, falling off as a Gaussian of 1.5 cells."""
    g = np.indices((N, N, N)).astype(np.float64) - (N - 1) / 2
    d = np.sqrt((g**2).sum(axis=0))
    pg = (0.97 * np.exp(-0.5 * ((d - R) / 1.5) ** 2)).astype(np.float32)
    return pg, d


def _grids(shape):
    return {"hilbert": np.full(shape, 0.5, np.float32), "mirror": np.full(shape, 0.5, np.float32)}


def test_raises_the_ridge_only_with_the_prior_as_a_log_odds_expert():
    pg, d = _shell()
    grids, mask, cell = _grids(pg.shape), np.ones(pg.shape, bool), np.ones(pg.shape, bool)
    fused = np.full(pg.shape, 0.3, np.float32)
    out = prior_in_blind(fused, grids, mask, pg, cell, prior_weight=1.0)
    up = out != fused
    assert up.sum() > 500  # the shell is raised ...
    assert np.all(np.abs(d[up] - R) <= 1.0)  # ... on its ridge only, one cell either way
    assert np.all(pg[up] >= 0.9)
    np.testing.assert_allclose(out[up], pg[up], atol=1e-6)  # floor 0.5, weight 1: P = P_g
    # floor 0.3 and the gate's weight 0.5: sigmoid(logit 0.3 + 0.5 logit P_g)
    out2 = prior_in_blind(fused, grids, mask, pg, cell, prior_weight=0.5, floor=0.3)
    z = np.log(0.3 / 0.7) + 0.5 * np.log(pg[up] / (1 - pg[up]))
    np.testing.assert_allclose(out2[up], np.maximum(0.3, 1 / (1 + np.exp(-z))), atol=1e-6)


def test_only_blind_exact_sure_cells_and_never_lowers():
    pg, d = _shell()
    grids, mask = _grids(pg.shape), np.ones(pg.shape, bool)
    cell = np.ones(pg.shape, bool)
    cell[: N // 2] = False  # half the box not evaluated at cell resolution
    grids["hilbert"][:, : N // 2] = 0.51  # a quarter seen by the Hilbert map
    fused = np.full(pg.shape, 0.3, np.float32)
    fused[..., : N // 2] = 0.99  # already surface there: stays
    out = prior_in_blind(fused, grids, mask, pg, cell, prior_weight=1.0)
    assert np.all(out >= fused)
    changed = out != fused
    assert changed.any()
    assert not changed[: N // 2].any() and not changed[:, : N // 2].any()
    assert np.array_equal(blind_cells(grids, mask)[:, : N // 2], np.zeros_like(mask[:, : N // 2]))
    # no gate weight, no evaluated cells or P_g below min_p anywhere: unchanged
    assert np.array_equal(prior_in_blind(fused, grids, mask, pg, cell, prior_weight=0.0), fused)
    none = np.zeros(pg.shape, bool)
    assert np.array_equal(prior_in_blind(fused, grids, mask, pg, none, prior_weight=1.0), fused)
    low = prior_in_blind(fused, grids, mask, pg, cell, prior_weight=1.0, min_p=0.98)
    assert np.array_equal(low, fused)


def test_bad_settings():
    pg, _ = _shell()
    grids, ones = _grids(pg.shape), np.ones(pg.shape, bool)
    with pytest.raises(ConfigError):
        prior_in_blind(pg, grids, ones, pg, ones, prior_weight=1.0, floor=1.0)
    with pytest.raises(ConfigError):
        prior_in_blind(pg, grids, ones, pg, ones, prior_weight=1.0, min_p=0.3)


def test_the_ridge_at_the_cells_only_is_ridge_thins_to_the_bit():
    from hfrecon.fusion_blind import _logit, on_prior_ridge
    from hfrecon.meshing import ridge_thin

    def dense(p, where):  # the definition: ridge_thin on the whole grid's log-odds
        thin = ridge_thin(p, 0.6, 2.0, region=where, field=_logit(p))
        return where & (thin == p) & (p > 0.5)

    pg, _ = _shell()
    rng = np.random.default_rng(3)
    noisy = np.clip(pg + 0.05 * rng.standard_normal(pg.shape), 0, 0.999).astype(np.float32)
    inner = np.zeros(pg.shape, bool)
    inner[4:-4, 4:-4, 4:-4] = True
    for field in (pg, noisy):
        for where in (field >= 0.9, (field >= 0.7) & inner & (rng.random(pg.shape) < 0.5)):
            sparse = on_prior_ridge(field, where, 2.0, 0.6)
            assert sparse.any()
            np.testing.assert_array_equal(sparse, dense(field, where))
    edge = np.zeros(pg.shape, bool)
    edge[0, N // 2, N // 2] = True  # at the grid's face
    np.testing.assert_array_equal(on_prior_ridge(noisy, edge, 2.0, 0.6), dense(noisy, edge))
