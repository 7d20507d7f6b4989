"""The Hilbert map's evidence options (issue 16): anchors that start at a prior log-odds below 0
(`anchor_prior`), so a cell needs several hits to read occupied, and the evidence readout, so
weak hits read just above UNKNOWN and never-seen space stays exactly 0.5."""

import numpy as np
import pytest
from sgd_preset import sgd_hilbert

from hfrecon.config import HilbertConfig
from hfrecon.errors import ConfigError
from hfrecon.mapping import HilbertMap, Params
from hfrecon.mapping._kernels import _readout
from hfrecon.types import GridSpec

EVIDENCE = {"anchor_prior": -4.0, "readout": "evidence"}


def P(**overrides):
    # the seed's readout (T = 1): these tests pin the map's learning and kernel, not the default
    # readout temperature (tests/test_hilbert_temperature.py); the SGD map (pipelines/sgd.toml,
    # the seed's learning; the default's since the twelfth pass is bayes)
    return Params.from_config(sgd_hilbert(), **({"temperature": 1.0} | overrides))


def _noisy_face(rng, n, noise):
    """n hits on the plane x = 5 (|y|, |z| < 1 m) seen from the origin, range noise `noise`."""
    pts = np.column_stack([np.full(n, 5.0), rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)])
    u = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    return pts + u * rng.normal(0.0, noise, n)[:, None]


def test_one_hit_is_weak_evidence_several_hits_are_occupied():
    origin, hit = np.zeros(3), np.array([[5.05, 0.05, 0.05]])  # a lattice cell's centre
    seed_map, ev = HilbertMap(P(free_per_ray=10), seed=0), HilbertMap(P(**EVIDENCE), seed=0)
    seed_map.update(origin, hit)
    ev.update(origin, hit)
    # both read one hit above UNKNOWN; the evidence map as weak evidence, below the band's top
    assert seed_map.query(hit)[0] > 0.5 + HilbertConfig().weak_band
    p1 = ev.query(hit)[0]
    assert 0.5 < p1 < 0.5 + HilbertConfig().weak_band
    for _ in range(30):  # the same cell hit again and again (a surface seen for a while)
        ev.update(origin, hit)
    assert ev.query(hit)[0] > 0.9
    # free space in front of the hit and space no ray reached
    assert ev.query(np.array([[2.0, 0.02, 0.02]]))[0] < 0.5
    assert ev.query(np.array([[20.0, 20.0, 20.0], [-3.0, 0.0, 0.0]])).tolist() == [0.5, 0.5]


def test_sparse_noise_around_a_surface_is_not_a_fat_shell():
    """The diagnosis of issue 16: with the seed's map, scattered noise hits sum over the 27
    anchors in reach into a thick occupied slab; with the anchor prior the slab stays below
    the meshing level while the surface, hit many times, stays above it."""
    rng = np.random.default_rng(3)
    frames = [(np.zeros(3), _noisy_face(rng, 4000, 0.01)) for _ in range(6)]
    noise = rng.uniform([5.3, -1, -1], [6.3, 1, 1], (600, 3))  # a 1 m slab of single hits
    frames.append((np.zeros(3), noise))
    seed_map, ev = HilbertMap(P(), seed=0), HilbertMap(P(**EVIDENCE), seed=0)
    for o, p in frames:
        seed_map.update(o, p)
        ev.update(o, p)
    yz = rng.uniform(-0.8, 0.8, (500, 2))
    surface = np.column_stack([np.full(500, 5.0), yz])
    slab = np.column_stack([rng.uniform(5.5, 6.1, 500), yz])
    assert np.mean(seed_map.query(slab) > 0.6) > 0.5  # the seed's map: a slab
    assert np.mean(ev.query(slab) > 0.6) < 0.05
    assert np.mean(ev.query(surface) > 0.6) > 0.9


def test_readout_is_continuous_increasing_and_half_without_anchors():
    prior, band = -4.0, 0.02
    assert _readout(0.0, 0.0, prior, band) == 0.5  # no anchor in reach: UNKNOWN
    for m in (0.3, 1.0, 6.0):
        z = np.linspace(prior * m - 5, 6, 4001)
        p = np.array([_readout(v, m, prior, band) for v in z])
        assert np.all(np.diff(p) >= 0) and np.all((p > 0) & (p < 1))
        assert np.abs(np.diff(p)).max() < 0.01  # no jump anywhere
        weak = (z < 0) & (z > prior * m)
        assert np.all((p[weak] > 0.5) & (p[weak] < 0.5 + band))
    # band 0: the seed's sigmoid
    assert _readout(1.3, 2.0, prior, 0.0) == pytest.approx(1 / (1 + np.exp(-1.3)))


def test_grid_splat_equals_point_queries_with_the_evidence_readout():
    hm = HilbertMap(P(**EVIDENCE), seed=0)
    rng = np.random.default_rng(0)
    for _ in range(4):
        hm.update(np.zeros(3), _noisy_face(rng, 1500, 0.03))
    spec = GridSpec(origin=np.array([3.43, -1.21, -1.17]), resolution=0.07, shape=(40, 36, 35))
    g = hm.query_grid(spec)
    expect = hm.query(spec.centres()).astype(np.float32).reshape(spec.shape)
    np.testing.assert_allclose(g, expect, rtol=0, atol=1e-6)
    assert np.array_equal(g == 0.5, expect == 0.5) and (g > 0.6).any() and (g < 0.5).any()
    weak = (g > 0.5) & (g < 0.52)
    assert weak.any()


def test_options_survive_save_and_load(tmp_path):
    hm = HilbertMap(P(**EVIDENCE), seed=1)
    rng = np.random.default_rng(1)
    hm.update(np.zeros(3), _noisy_face(rng, 500, 0.02))
    back = HilbertMap.load(hm.save(tmp_path / "m.npz"))
    assert back.params == hm.params
    q = _noisy_face(rng, 200, 0.1)
    np.testing.assert_array_equal(back.query(q), hm.query(q))


def test_kdtree_and_hash_agree_with_the_options():
    rng = np.random.default_rng(5)
    frames = [(np.zeros(3), _noisy_face(rng, 800, 0.02)) for _ in range(3)]
    h = HilbertMap(P(**EVIDENCE, neighbour_search="hash"), seed=0)
    k = HilbertMap(P(**EVIDENCE, neighbour_search="kdtree"), seed=0)
    for o, p in frames:
        h.update(o, p)
        k.update(o, p)
    np.testing.assert_array_equal(h.weights, k.weights)
    q = _noisy_face(rng, 500, 0.2) + 0.013
    np.testing.assert_array_equal(h.query(q), k.query(q))


@pytest.mark.parametrize(
    "bad", [{"anchor_prior": 0.5}, {"readout": "tanh"}, {"weak_band": 0.0}, {"weak_band": 0.5}]
)
def test_bad_options_are_config_errors(bad):
    with pytest.raises(ConfigError):
        HilbertMap(P(**bad), seed=0)
