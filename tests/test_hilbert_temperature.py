"""The Hilbert map's readout temperature (issue 16): P = sigmoid(w . phi / T), a calibration of
the map's probability that moves its `meshing.level` surface off the noise shell without
changing the order of the cells (the ROC-AUC); T = 1 is the seed's readout bit for bit, and
`untempered()` reads any map at T = 1 (the mirror's seabed estimate; the fusion reads it through
fusion.hilbert_weight = T). The default is T = 4 with both fusion weights 4 (seventh pass)."""

from pathlib import Path

import numpy as np
import pytest

from hfrecon import mirror
from hfrecon.config import FusionConfig, HilbertConfig, PipelineConfig, load_config
from hfrecon.errors import ConfigError
from hfrecon.geometry import TargetFrame
from hfrecon.mapping import HilbertMap, Params
from hfrecon.types import GridSpec

REPO = Path(__file__).resolve().parents[1]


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


def test_the_untempered_view_is_the_seed_readout_bit_for_bit():
    seed, hot = _map(temperature=1.0), _map()  # the default: T = 4
    assert hot.params.temperature == 4.0
    x = SPEC.centres()
    assert not np.array_equal(hot.query(x), seed.query(x))
    assert np.array_equal(hot.untempered().query(x), seed.query(x))
    assert np.array_equal(seed.untempered().query(x), seed.query(x))
    assert hot.query(x[:1]).dtype == hot.untempered().query(x[:1]).dtype
    assert hot._scale == 0.25  # the view does not change the map it reads


@pytest.mark.parametrize(
    "preset", ["seed", "mirror", "sgd", "hilbert-only", "poe-x-prior", "mirror-prior", "prior-poe"]
)
def test_the_method_presets_read_the_map_untempered_and_the_default_sharper(preset):
    """The presets of earlier methods read the untempered map (weight = T, as measured then); the
    default since the thirteenth pass reads its log-odds 1.5 x (issue 16, docs/fusion.md)."""
    T = HilbertConfig().temperature
    assert FusionConfig().hilbert_weight == 1.5 * T and T > 1
    cfg = load_config([REPO / "pipelines" / f"{preset}.toml"])
    assert cfg.fusion.hilbert_weight == cfg.hilbert.temperature == T
    assert FusionConfig().mirror_weight == 1.0  # the mirror expert reads the map untempered


def test_the_mirror_seabed_estimate_reads_the_map_untempered():
    """A sparsely seen seabed (z = 0.3): the map read at T = 4 stays below 0.6 on it, so an
    estimate reading the tempered map finds no seabed; it reads the map at T = 1 instead."""
    target = TargetFrame.from_pose((2.0, 1.0, 1.5), (0.0, 0.0, 30.0), (6.0, 4.0, 2.0))
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-6, 10, (3000, 2)), np.full(3000, 0.3)])
    maps = {
        T: HilbertMap(Params.from_config(HilbertConfig(), temperature=T), seed=0) for T in (1, 4)
    }
    for m in maps.values():
        m.update(np.array([2.0, 1.0, 8.0]), pts)
    seed_height = mirror.seabed_height(maps[1], target, 0.1)
    assert seed_height is not None and abs(seed_height - 0.3) < 0.1
    assert mirror.seabed_height(maps[4], target, 0.1) == seed_height

    class TemperedOnly:  # the map as the Hilbert-only grid reads it
        def query(self, points):
            return maps[4].query(points)

    assert mirror.seabed_height(TemperedOnly(), target, 0.1) is None


@pytest.mark.parametrize("T", [0.5, 2.0, 4.0])
def test_temperature_divides_the_logit_and_keeps_the_order(T):
    base, hot = _map(temperature=1.0), _map(temperature=T)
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


def test_the_mirror_expert_reads_the_map_untempered():
    """The mirror grid of a map at T = 4 is the seed readout's: exactly where it queries the map,
    to float32 rounding where it flips the tempered Hilbert grid (`Mirror.from_grid`)."""
    seed, hot = _map(temperature=1.0), _map()
    target = TargetFrame.from_pose((5.0, 0.0, 0.0), (0.0, 0.0, 0.0), (2.0, 2.0, 2.0))
    full = (slice(0, 40), slice(0, 20), slice(0, 20))
    expert = mirror.Mirror(seabed_clearance=None)
    plane = (np.array([0.0, 1.0, 0.0]), 0.0)
    want = expert(seed, SPEC, target, *plane)
    assert np.array_equal(expert(hot, SPEC, target, *plane), want)
    assert mirror.lattice_flip(mirror.reflection(target, *plane), SPEC) is not None
    flipped = expert.from_grid(hot, hot.query_grid(SPEC), SPEC, full, target, *plane)
    np.testing.assert_allclose(flipped, want, rtol=0, atol=1e-6)
    assert np.array_equal(flipped == 0.5, want == 0.5)
    assert not np.allclose(hot.query_grid(SPEC), seed.query_grid(SPEC), atol=1e-3)
