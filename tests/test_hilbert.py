import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from hfrecon.config import HilbertConfig
from hfrecon.errors import ConfigError, InputError
from hfrecon.mapping import HilbertMap, Params, UpdateStats
from hfrecon.mapping.anchors import REACH
from hfrecon.types import GridSpec


def P(**overrides):
    """The default parameters with some changed."""
    # the seed's readout (T = 1): these tests pin the map's learning and kernel, not the default
    # readout temperature (tests/test_hilbert_temperature.py)
    return Params.from_config(HilbertConfig(), **({"temperature": 1.0} | overrides))


CENTRE = np.array([0.0, 0.0, 1.0])
RADIUS = 1.0


def sphere_hits(origin, n, rng, noise=0.0):
    """Ray-cast `n` random rays from `origin` inside the cone that sees the sphere."""
    d0 = CENTRE - origin
    dist = np.linalg.norm(d0)
    d0 = d0 / dist
    cos_a = rng.uniform(np.sqrt(1 - (RADIUS / dist) ** 2), 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    a = np.cross(d0, [0.3, 0.2, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(d0, a)
    sin_a = np.sqrt(1 - cos_a**2)
    u = d0 * cos_a[:, None] + (a * np.cos(phi)[:, None] + b * np.sin(phi)[:, None]) * sin_a[:, None]
    oc = origin - CENTRE
    bq = u @ oc
    disc = bq**2 - (oc @ oc - RADIUS**2)
    ok = disc > 0
    t = -bq[ok] - np.sqrt(disc[ok]) + rng.normal(0.0, noise, ok.sum())
    return origin + u[ok] * t[:, None]


def poses(k):
    """k sensor origins around the sphere at 5 m, alternating above and level."""
    ang = 2 * np.pi * np.arange(k) / k
    z = np.where(np.arange(k) % 2 == 0, 3.0, 1.0)
    return np.stack([5 * np.cos(ang), 5 * np.sin(ang), z], axis=1)


def sphere_frames(n_frames, n_rays=1500, seed=0, n_poses=8):
    rng = np.random.default_rng(seed)
    origins = poses(n_poses)
    return [(o, sphere_hits(o, n_rays, rng, 0.01)) for o in origins[np.arange(n_frames) % n_poses]]


def sphere_grid(res=0.05):
    lo = CENTRE - 1.6
    n = int(round(3.2 / res))
    return GridSpec(origin=lo + res / 2, resolution=res, shape=(n, n, n))


@pytest.fixture(scope="module")
def trained():
    hm = HilbertMap(P(), seed=0)
    frames = sphere_frames(16)
    for o, p in frames:
        hm.update(o, p)
    return hm, frames


def test_single_ray_free_samples_below_half_and_hit_above():
    params = P(free_per_ray=10, free_margin=0.3, epochs=20)
    hm = HilbertMap(params, seed=3)
    origin, hit = np.zeros(3), np.array([[4.0, 0.3, -0.2]])
    for _ in range(5):
        hm.update(origin, hit)
    X, y = hm.dataset(origin, hit, 0)
    assert y.tolist() == [1.0] + [0.0] * 10
    # free samples lie on the segment, at least free_margin short of the hit
    t = np.linalg.norm(X[1:], axis=1)
    assert np.all(t <= np.linalg.norm(hit) - 0.3 + 1e-12)
    p = hm.query(X)
    assert p[0] > 0.5
    assert np.all(p[1:] < 0.5)


@pytest.mark.parametrize(
    "options",
    [
        {"preconditioner": "adagrad"},
        {"regulariser": "elastic_net", "reg_lambda": 1e-3},
        {"feature_norm": "sum"},
        {"minibatch": 1, "epochs": 3},
        {"free_margin": 0.1, "free_margin_range": 0.035},
    ],
    ids=lambda o: ",".join(o),
)
def test_single_ray_under_every_option(options):
    hm = HilbertMap(P(free_per_ray=8, **options), seed=1)
    origin, hit = np.array([1.0, 2.0, 3.0]), np.array([[1.0, 7.0, 3.0]])
    for _ in range(10):
        hm.update(origin, hit)
    X, _ = hm.dataset(origin, hit, 0)
    p = hm.query(X)
    assert p[0] > 0.5 and np.all(p[1:] < 0.5)


def test_far_from_every_anchor_is_exactly_half(trained):
    hm, _ = trained
    assert np.all(HilbertMap(P(), seed=0).query(np.zeros((4, 3))) == 0.5)
    far = np.array([[50.0, 0, 0], [0, -80.0, 3], [1e4, 1e4, -1e4]])
    assert np.all(hm.query(far) == 0.5)
    # just beyond the reach of the outermost anchor along +x: nothing contributes
    a = hm.anchor_positions()
    edge = a[np.argmax(a[:, 0])] + [REACH * hm.params.anchor_spacing + 1e-6, 0, 0]
    assert hm.query(edge[None])[0] == 0.5


def test_sphere_scene_reaches_auc_095(trained):
    hm, _ = trained
    spec = sphere_grid()
    p = hm.query_grid(spec)
    assert p.dtype == np.float32 and p.shape == spec.shape
    assert p.min() >= 0 and p.max() <= 1
    r = np.linalg.norm(spec.centres() - CENTRE, axis=1)
    band = np.abs(r - RADIUS) <= spec.resolution
    auc = roc_auc_score(band, p.ravel())
    assert auc >= 0.95, auc


def test_kernel_is_the_rbf_of_the_nearest_anchors():
    # one hit, no free samples: every anchor is the hit's cell, phi = exp(-1/2 d^T L^-1 d)
    L = np.array([[0.04, 0.01, 0.0], [0.01, 0.02, 0.005], [0.0, 0.005, 0.03]])
    hm = HilbertMap(P(free_per_ray=0, free_per_metre=0.0, length_scale_full=L.tolist()), seed=0)
    hm.update(np.zeros(3), np.array([[2.03, 1.07, 0.52]]))
    assert hm.num_anchors == 1
    t = hm.anchor_positions()[0]
    np.testing.assert_allclose(t, [2.05, 1.05, 0.55])
    x = t + np.array([[0.04, -0.03, 0.02], [0.0, 0.1, -0.05]])
    d = x - t
    k = np.exp(-0.5 * np.einsum("ni,ij,nj->n", d, np.linalg.inv(L), d))
    expect = 1 / (1 + np.exp(-hm.weights[0] * k))
    np.testing.assert_allclose(hm.query(x), expect, rtol=0, atol=1e-15)


def test_full_matrix_equal_to_diagonal_gives_identical_maps():
    frames = sphere_frames(3, n_rays=400)
    ls = (0.15, 0.1, 0.2)
    a = HilbertMap(P(length_scale=ls), seed=0)
    b = HilbertMap(P(length_scale_full=np.diag(np.square(ls)).tolist()), seed=0)
    for o, p in frames:
        a.update(o, p)
        b.update(o, p)
    q = sphere_grid(0.1).centres()
    np.testing.assert_array_equal(a.query(q), b.query(q))


def test_frame_by_frame_equals_batch_within_tolerance():
    frames = sphere_frames(8, n_rays=800)
    one = HilbertMap(P(), seed=5)
    for o, p in frames:
        one.update(o, p)
    batch = HilbertMap(P(), seed=5)
    stats = batch.update_batch(frames)
    # same datasets in the same order: the same anchors with the same ids
    assert stats.hits == sum(len(p) for _, p in frames)
    np.testing.assert_array_equal(one.anchor_positions(), batch.anchor_positions())
    assert one.frames == batch.frames == 8
    # only difference: early frames already see (and train) the later frames' anchors.
    # Tolerance: mean |dP| < 0.01, 99% of cells within 0.1, max < 0.5, P > 0.5 agrees on 99%
    # (measured with the defaults: 0.0027, 0.070, 0.32, 100%).
    q = sphere_grid(0.1).centres()
    a, b = one.query(q), batch.query(q)
    diff = np.abs(a - b)
    assert diff.mean() < 0.01 and np.quantile(diff, 0.99) < 0.1 and diff.max() < 0.5
    assert np.mean((a > 0.5) == (b > 0.5)) >= 0.99


def test_memory_grows_with_volume_not_frames():
    # 3000 hits a frame, as a sonar gives; measured: 1.16x anchors, 1.02x bytes
    hm = HilbertMap(P(), seed=0)
    for o, p in sphere_frames(10, n_rays=3000, seed=1):
        hm.update(o, p)
    n10, b10 = hm.num_anchors, hm.nbytes
    for o, p in sphere_frames(90, n_rays=3000, seed=2):
        hm.update(o, p)
    assert hm.num_anchors <= 1.2 * n10, (hm.num_anchors, n10)
    assert hm.nbytes <= 1.2 * b10, (hm.nbytes, b10)


def test_same_seed_same_map_other_seed_other_free_samples():
    frames = sphere_frames(3, n_rays=300)
    a, b, c = HilbertMap(P(), seed=7), HilbertMap(P(), seed=7), HilbertMap(P(), seed=8)
    for o, p in frames:
        a.update(o, p)
        b.update(o, p)
        c.update(o, p)
    np.testing.assert_array_equal(a.weights, b.weights)
    assert not np.array_equal(a.anchor_positions(), c.anchor_positions())


def test_kdtree_and_hash_give_the_same_map():
    frames = sphere_frames(4, n_rays=600)
    h = HilbertMap(P(neighbour_search="hash"), seed=0)
    k = HilbertMap(P(neighbour_search="kdtree"), seed=0)
    for o, p in frames:
        h.update(o, p)
        k.update(o, p)
    np.testing.assert_array_equal(h.weights, k.weights)
    q = sphere_grid(0.1).centres() + 0.013  # off the lattice: no distance ties
    np.testing.assert_array_equal(h.query(q), k.query(q))


def test_save_load_round_trip_and_resume(tmp_path, trained):
    hm, frames = trained
    path = hm.save(tmp_path / "map.npz")
    assert not (tmp_path / "map.npz.partial").exists()
    back = HilbertMap.load(path)
    assert back.num_anchors == hm.num_anchors and back.frames == hm.frames
    q = sphere_grid(0.1).centres()
    np.testing.assert_array_equal(back.query(q), hm.query(q))
    # resuming from the file learns exactly what the live map learns
    live = HilbertMap.load(path)
    o, p = frames[3]
    live.update(o, p)
    back.update(o, p)
    np.testing.assert_array_equal(back.weights, live.weights)


def test_load_rejects_foreign_and_corrupt_files(tmp_path, trained):
    hm, _ = trained
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip at all")
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    good = hm.save(tmp_path / "good.npz")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[:2000])
    s = dict(np.load(good))
    s["weights"] = s["weights"][:-1]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **s)
    for path in (junk, other, cut, bad, tmp_path / "missing.npz"):
        with pytest.raises(InputError) as e:
            HilbertMap.load(path)
        assert "\n" not in str(e.value)


def test_bad_input_and_bad_parameters():
    hm = HilbertMap(P(), seed=0)
    with pytest.raises(InputError, match="NaN"):
        hm.update(np.zeros(3), np.array([[1.0, np.nan, 0.0]]))
    with pytest.raises(InputError, match="shape"):
        hm.update(np.zeros(3), np.zeros((4, 2)))
    with pytest.raises(InputError, match="shape"):
        hm.query(np.zeros(3))
    with pytest.raises(InputError, match="origin_world"):
        hm.update(np.zeros(2), np.ones((1, 3)))
    with pytest.raises(InputError, match="origin_world"):
        hm.update([0.0, np.inf, 0.0], np.ones((1, 3)))
    with pytest.raises(ConfigError, match="positive definite"):
        HilbertMap(P(length_scale_full=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]), seed=0)
    assert hm.num_anchors == 0 and hm.frames == 0
    # an empty frame is a frame: nothing learned, the count (and the seed stream) moves on
    assert hm.update(np.zeros(3), np.zeros((0, 3))) == UpdateStats(0, 0, 0)
    assert hm.frames == 1 and hm.num_anchors == 0


def test_from_config_unpacks_the_hilbert_section():
    cfg = HilbertConfig(neighbours=5, anchor_spacing=0.2, preconditioner="adagrad")
    hm = HilbertMap.from_config(cfg, seed=4)
    assert (hm.params.neighbours, hm.params.anchor_spacing) == (5, 0.2)
    assert hm.params.preconditioner == "adagrad" and hm.seed == 4
    assert set(Params.__dataclass_fields__) <= set(HilbertConfig.model_fields)


@pytest.mark.parametrize("norm", ["none", "sum"])
def test_grid_splat_equals_point_queries(norm):
    hm = HilbertMap(P(neighbours=27, feature_norm=norm), seed=0)
    for o, p in sphere_frames(4, n_rays=600):
        hm.update(o, p)
    # a grid off the anchor lattice, partly beyond the data
    spec = GridSpec(origin=np.array([-1.63, -1.61, -0.6]), resolution=0.07, shape=(47, 46, 45))
    g = hm.query_grid(spec)
    expect = hm.query(spec.centres()).astype(np.float32).reshape(spec.shape)
    np.testing.assert_allclose(g, expect, rtol=0, atol=1e-6)
    assert np.array_equal(g == 0.5, expect == 0.5) and 0 < np.mean(g == 0.5) < 1


def test_noise_aware_margin_grows_with_range():
    hm = HilbertMap(P(free_per_ray=50, free_margin=0.1, free_margin_range=0.05), seed=2)
    hits = np.array([[4.0, 0.0, 0.0], [0.0, 12.0, 0.0]])
    X, y = hm.dataset(np.zeros(3), hits, 0)
    free = X[y == 0]
    near = free[:, 0] > 0  # the 4 m ray's samples
    assert near.sum() == 50 and (~near).sum() == 50
    for sel, r in ((near, 4.0), (~near, 12.0)):
        stop = r - 0.1 - 0.05 * r
        dist = np.linalg.norm(free[sel], axis=1)
        assert dist.max() <= stop + 1e-12 and dist.max() > stop - 0.1  # up to the stop
        assert dist.min() >= stop - 3.0 - 1e-12  # the 3 m window below it


def test_free_cone_spreads_samples_off_the_ray_by_about_the_angle():
    origin, hit = np.zeros(3), np.array([[10.0, 0.0, 0.0]])
    on_ray = HilbertMap(P(free_per_ray=2000, free_margin=0.1), seed=4).dataset(origin, hit, 0)[0]
    assert np.allclose(on_ray[1:, 1:], 0.0)
    hm = HilbertMap(P(free_per_ray=2000, free_margin=0.1, free_cone_deg=2.0), seed=4)
    X = hm.dataset(origin, hit, 0)[0][1:]
    angle = np.degrees(np.arctan2(np.linalg.norm(X[:, 1:], axis=1), X[:, 0]))
    # |offset| of a 2-D Gaussian of std 2 deg per axis: mean 2 sqrt(pi / 2) = 2.5 deg
    assert 2.2 < angle.mean() < 2.8
    # the cone only turns the direction: the distances along the ray are those without it
    np.testing.assert_allclose(np.linalg.norm(X, axis=1), np.linalg.norm(on_ray[1:], axis=1))


def test_single_ray_with_a_free_cone_keeps_its_axis_free_and_its_hit_occupied():
    origin, hit = np.array([1.0, 2.0, 3.0]), np.array([[1.0, 7.0, 3.0]])
    opts = {"free_per_ray": 8, "free_margin": 0.1, "free_margin_range": 0.035}
    hm = HilbertMap(P(**opts, free_cone_deg=1.0), seed=0)
    for _ in range(10):
        hm.update(origin, hit)
    X, _ = HilbertMap(P(**opts), seed=0).dataset(origin, hit, 0)
    p = hm.query(X)
    assert p[0] > 0.5 and np.all(p[1:] < 0.5)


def test_new_free_sample_options_at_zero_give_the_old_samples():
    hits = np.array([[6.0, 1.0, 0.5], [2.0, -3.0, 1.0]])
    a, _ = HilbertMap(P(), seed=5).dataset(np.zeros(3), hits, 3)
    # today's samples written out: stratified on [r - 4, r - 1] along each ray, 1 per metre
    rng = np.random.default_rng([5, 3])
    r = np.linalg.norm(hits, axis=1)
    end = r - 1.0
    start = np.maximum(end - 3.0, 0.0)  # the 3.7 m ray's window is cut at the sensor
    n = np.floor(1.0 * (end - start) + rng.random(2)).astype(int)
    t = [
        start[i] + (j + rng.random()) / n[i] * (end[i] - start[i])
        for i in range(2)
        for j in range(n[i])
    ]
    ray = np.repeat(np.arange(2), n)
    want = hits[ray] / r[ray, None] * np.asarray(t)[:, None]
    np.testing.assert_allclose(a[2:], want, rtol=1e-12)


@pytest.mark.parametrize("bad", [{"free_margin_range": -0.1}, {"free_cone_deg": 45.0}])
def test_bad_free_sample_options_are_config_errors(bad):
    with pytest.raises(ConfigError, match="hilbert: free_"):
        HilbertMap(P(**bad), seed=0)


def test_maps_saved_before_the_new_options_load_with_them_at_zero():
    new = ("free_margin_range", "free_cone_deg")
    values = {k: v for k, v in P().__dict__.items() if k not in new}
    p = Params.from_dict(values)
    assert p.free_margin_range == 0.0 and p.free_cone_deg == 0.0 and p == P()
