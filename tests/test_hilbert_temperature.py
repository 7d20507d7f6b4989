"""The Hilbert map's readout temperature (issue 16): P = sigmoid(w . phi / T), a calibration of
the map's probability that moves its `meshing.level` surface off the noise shell without
changing the order of the cells (the ROC-AUC); T = 1 is the seed's readout bit for bit."""

import numpy as np
import pytest

from hfrecon.config import HilbertConfig, PipelineConfig
from hfrecon.errors import ConfigError
from hfrecon.mapping import HilbertMap, Params
from hfrecon.types import GridSpec


def _map(**overrides) -> HilbertMap:
    rng = np.random.default_rng(5)
    hm = HilbertMap(Params.from_config(HilbertConfig(), **overrides), seed=0)
    for _ in range(4):  # a noisy face at x = 5 seen from the origin
        pts = np.column_stack([np.full(3000, 5.0), rng.uniform(-1, 1, (3000, 2))])
        hm.update(np.zeros(3), pts + rng.normal(0.0, 0.05, pts.shape))
    return hm


SPEC = GridSpec(np.array([3.0, -1.0, -1.0]), 0.1, (40, 20, 20))


def _logit(p):
    return np.log(p / (1.0 - p))


def test_temperature_one_is_the_seed_readout_bit_for_bit():
    a, b = _map(), _map(temperature=1.0)
    assert np.array_equal(a.query_grid(SPEC), b.query_grid(SPEC))


@pytest.mark.parametrize("T", [0.5, 2.0, 4.0])
def test_temperature_divides_the_logit_and_keeps_the_order(T):
    base, hot = _map(), _map(temperature=T)
    np.testing.assert_array_equal(base.weights, hot.weights)  # learning is unchanged
    x = SPEC.centres()
    p0, pT = base.query(x), hot.query(x)
    known = np.abs(p0 - 0.5) > 1e-6
    assert known.sum() > 1000
    ok = known & (np.minimum(p0, pT) > 1e-4) & (np.maximum(p0, pT) < 1 - 1e-4)  # logit precision
    np.testing.assert_allclose(_logit(pT[ok]), _logit(p0[ok]) / T, rtol=1e-6, atol=1e-6)
    assert np.all(pT[~known] == p0[~known])  # UNKNOWN (no anchor in reach) stays 0.5
    assert hot.query(np.array([[30.0, 30.0, 30.0]]))[0] == 0.5
    # the same order of the cells (up to rounding in ties): the ROC-AUC does not change
    order = np.argsort(p0[known], kind="stable")
    assert np.all(np.diff(pT[known][order]) >= -1e-12)
    # the grid splat and the point query agree
    np.testing.assert_allclose(hot.query_grid(SPEC).ravel(), pT, atol=1e-6)
    # T > 1 thins the shell above a level, T < 1 fattens it
    above0, aboveT = (p0 > 0.6).sum(), (pT > 0.6).sum()
    assert (aboveT < above0) if T > 1 else (aboveT > above0)


def test_temperature_survives_save_and_load(tmp_path):
    hm = _map(temperature=3.0)
    back = HilbertMap.load(hm.save(tmp_path / "m.npz"))
    assert back.params.temperature == 3.0
    np.testing.assert_array_equal(back.query_grid(SPEC), hm.query_grid(SPEC))


def test_a_bad_temperature_is_a_config_error():
    with pytest.raises(ConfigError, match="temperature"):
        HilbertMap(Params.from_config(HilbertConfig(), temperature=0.0), seed=0)
    with pytest.raises(ValueError):
        PipelineConfig.model_validate({"hilbert": {"temperature": -1.0}})
