"""Issue 16, fourth pass: the ridge test on P's log-odds (`meshing.ridge_space`)."""

import numpy as np
import pytest

from hfrecon.config import MeshConfig, load_config
from hfrecon.errors import ConfigError
from hfrecon.meshing import Mesher, ridge_field, ridge_thin


def _slab(hits):
    """A flat shell along x: the count expert of these hits per x (scale 1.5, the rules' clip),
    the same on every (y, z)."""
    p = np.clip(1.0 - np.exp(-np.asarray(hits, float) / 1.5), 1e-3, 1.0 - 1e-3)
    return np.repeat(np.repeat(p[:, None, None], 8, 1), 8, 2).astype(np.float32)


def test_the_logit_ridge_sits_on_the_hit_peak_where_p_saturates():
    # 9 hits at x = 6, a noise bump of 7 at x = 8: P 0.9975 / 0.98 / 0.99 is nearly flat there
    grid = _slab([0, 0, 1, 2, 4, 6, 9, 6, 7, 5, 3, 1, 0, 0, 0, 0])
    kept = {}
    for space in ("p", "logit"):
        out = Mesher.from_config(MeshConfig(ridge_space=space)).surface_grid(grid)
        kept[space] = np.nonzero(out[:, 4, 4] > 0.6 + 1e-6)[0].tolist()
    assert kept == {"p": [7], "logit": [6]}


def test_ridge_space_p_is_the_ridge_of_p_bit_for_bit_and_logit_its_log_odds():
    rng = np.random.default_rng(0)
    grid = rng.uniform(0.0, 1.0, (12, 10, 9)).astype(np.float32)
    assert ridge_field(grid, "p") is None
    np.testing.assert_array_equal(
        Mesher.from_config(MeshConfig(ridge_space="p")).surface_grid(grid),
        ridge_thin(grid, 0.6, 1.2),
    )
    q = np.clip(grid.astype(np.float64), 1e-3, 1 - 1e-3)
    logit = ridge_field(grid, "logit")
    assert logit is not None
    np.testing.assert_allclose(logit, np.log(q / (1 - q)))
    got = Mesher.from_config(MeshConfig(ridge_space="logit")).surface_grid(grid)
    np.testing.assert_array_equal(got, ridge_thin(grid, 0.6, 1.2, None, np.log(q / (1 - q))))
    # only cells above 0.5 change, as with P
    np.testing.assert_array_equal(got[grid <= 0.5], grid[grid <= 0.5])
    with pytest.raises(ConfigError, match="ridge_space"):
        ridge_field(grid, "sqrt")


def test_ridge_space_is_configured_and_logit_by_default():
    assert load_config().meshing.ridge_space == "logit"  # the default since the lead's suite run
    assert load_config(overrides=["meshing.ridge_space=p"]).meshing.ridge_space == "p"
    with pytest.raises(ConfigError):
        load_config(overrides=["meshing.ridge_space=log"])
