"""The Hilbert map's Bayesian optimiser (issue 16, tenth pass; hfrecon/mapping/_bayes.py,
`hilbert.optimiser = "bayes"`): diagonal-Laplace Newton steps whose precision counts the evidence,
the row-sum curvature that keeps a point's overlapping weights from over-counting it, the
precision saved with the map, and the SGD map unchanged."""

from pathlib import Path

import numpy as np
import pytest
from numba import njit
from sgd_preset import sgd_hilbert

from hfrecon.config import HilbertConfig, load_config
from hfrecon.errors import ConfigError, InputError
from hfrecon.mapping import HilbertMap, Params
from hfrecon.mapping import _bayes as B
from hfrecon.mapping import _kernels as K


def _frames(noise=0.05, n=8):
    rng = np.random.default_rng(4)
    out = []
    for k in range(n):
        origin = np.array([0.0, -5.0 + 0.2 * k, 4.0])
        wall = np.column_stack([rng.uniform(-1, 1, 600), np.zeros(600), rng.uniform(0, 2, 600)])
        d = wall - origin
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        out.append((origin, wall + u * rng.normal(0, noise, (600, 1))))
    return out


def _map(search="hash", neighbours=27, **kw):
    p = Params.from_config(
        HilbertConfig(), optimiser="bayes", neighbour_search=search, neighbours=neighbours, **kw
    )
    hm = HilbertMap(p, seed=0)
    for o, pts in _frames():
        hm.update(o, pts)
    return hm


def test_the_default_is_bayes_and_an_sgd_file_has_no_precision(tmp_path):
    assert load_config().hilbert.optimiser == "bayes"  # since the twelfth pass
    hm = HilbertMap(Params.from_config(sgd_hilbert()), seed=0)  # pipelines/sgd.toml
    for o, pts in _frames(n=2):
        hm.update(o, pts)
    assert "precision" not in np.load(hm.save(tmp_path / "m.npz"))


def test_bayes_learns_the_wall_and_the_free_space_before_it():
    hm = _map()
    wall = np.column_stack([np.linspace(-0.8, 0.8, 20), np.zeros(20), np.full(20, 1.0)])
    o = _frames()[-1][0]
    before = o + 0.6 * (wall - o)  # 2.4 m short of the wall on the last frame's rays
    assert hm.query(wall).min() > 0.6
    q = hm.query(before)  # free anchors are sparse: some of these points have none in reach
    assert q.max() <= 0.5 and (q < 0.45).mean() > 0.5
    assert hm.query(np.array([[30.0, 30.0, 30.0]]))[0] == 0.5


def test_the_precision_counts_the_evidence():
    hm = _map()
    prec = hm._prec[: hm.num_anchors]
    assert prec.min() >= 1.0  # the prior precision, never less
    near = np.abs(hm.anchor_positions()[:, 1]) < 0.06  # the wall's anchors: every frame's hits
    assert np.median(prec[near]) > 3 * np.median(prec[~near])
    again = _map()
    np.testing.assert_array_equal(hm.weights, again.weights)  # deterministic
    np.testing.assert_array_equal(prec, again._prec[: again.num_anchors])


def test_the_hash_and_table_paths_give_the_same_weights():
    a, b = _map(), _map(search="kdtree")
    np.testing.assert_allclose(a.weights, b.weights, rtol=0, atol=1e-12)


def test_one_hit_moves_its_logit_no_further_than_a_newton_step():
    # a pure diagonal curvature (sum s (1 - s) phi_a^2) would let each of the ~27 weights in
    # reach take the whole step: the logit would move ~ m / s; the row sum keeps it <= 1 / s
    p = Params.from_config(HilbertConfig(), optimiser="bayes", bayes_prior=1e-9, free_per_metre=0.0)
    hm = HilbertMap(p, seed=0)
    hm.update(np.zeros(3), np.array([[2.0, 0.0, 0.0]]))
    hm.update(np.zeros(3), np.array([[2.0, 0.1, 0.0], [2.0, -0.1, 0.0], [2.0, 0.0, 0.1]]))
    z = hm.untempered().query(np.array([[2.0, 0.0, 0.0]]))
    logit = float(np.log(z[0] / (1.0 - z[0])))
    assert 0.5 < logit <= 4 * 2.0 + 1e-9  # four hits, each at most 1 / s <= 2 in logit


def test_save_load_keeps_the_precision_and_an_old_state_loads(tmp_path):
    hm = _map()
    path = hm.save(tmp_path / "b.npz")
    back = HilbertMap.load(path)
    np.testing.assert_array_equal(back._prec[: back.num_anchors], hm._prec[: hm.num_anchors])
    pts = np.random.default_rng(1).uniform(-1, 2, (200, 3))
    np.testing.assert_array_equal(back.query(pts), hm.query(pts))
    o, f = _frames(n=9)[-1]
    hm.update(o, f)
    back.update(o, f)
    np.testing.assert_array_equal(back.weights, hm.weights)  # learning goes on the same
    state = dict(np.load(path))
    del state["precision"]
    np.savez(tmp_path / "old.npz", **state)
    old = HilbertMap.load(tmp_path / "old.npz")
    assert np.all(old._prec[: old.num_anchors] == old.params.bayes_prior)
    state["precision"] = np.full(hm.num_anchors - 1, 2.0)
    np.savez(tmp_path / "bad.npz", **state)
    with pytest.raises(InputError, match="precision"):
        HilbertMap.load(tmp_path / "bad.npz")


def test_bad_options_are_config_errors():
    with pytest.raises(ConfigError):
        HilbertMap(Params.from_config(HilbertConfig(), optimiser="newton"), seed=0)
    with pytest.raises(ConfigError):
        HilbertMap(Params.from_config(HilbertConfig(), bayes_prior=0.0), seed=0)
    with pytest.raises(Exception, match="bayes_prior"):
        load_config(overrides=["hilbert.bayes_prior=-1"])


def test_the_moderated_readout_pulls_weak_evidence_to_half_and_grid_equals_query():
    from hfrecon.types import GridSpec

    p = Params.from_config(HilbertConfig(), optimiser="bayes_moderated")
    hm = HilbertMap(p, seed=0)
    for o, pts in _frames():
        hm.update(o, pts)
    plain = _map()
    np.testing.assert_array_equal(hm.weights, plain.weights)  # the same posterior
    pts = np.random.default_rng(2).uniform([-1, -2, 0], [1, 0.5, 2], (3000, 3))
    qm, qp = hm.query(pts), plain.query(pts)
    assert np.all(np.abs(qm - 0.5) <= np.abs(qp - 0.5) + 1e-12)  # never further from 0.5
    seen = qp != 0.5  # points with an anchor in reach
    assert seen.sum() > 300 and np.all(qm[~seen] == 0.5)
    assert np.mean(np.abs(qm - 0.5)[seen] < np.abs(qp - 0.5)[seen] - 1e-6) > 0.9
    spec = GridSpec(np.array([-1.0, -1.0, 0.0]), 0.1, (20, 15, 20))
    g = hm.query_grid(spec)
    np.testing.assert_allclose(g.ravel(), hm.query(spec.centres()), atol=1e-6)


@njit(cache=False)
def _former_bayes_hash(X, s, M, cutoff2, norm, keys, vals, blocks, y, sw, orders, mu, prec, grad,
                       curv, mark, minibatch):  # fmt: skip
    """`_bayes.bayes_hash` as it was before issue 18's pass (main 8446160): the reference."""
    weighted = sw.size > 0
    n = X.shape[0]
    touched = np.empty(min(n, minibatch) * 27, dtype=np.int64)
    top_v = np.empty(27, dtype=np.float64)
    top_i = np.empty(27, dtype=np.int32)
    ax = np.empty((3, 3, 3), dtype=np.float64)
    diag = M[0, 1] == 0.0 and M[0, 2] == 0.0 and M[1, 2] == 0.0
    cache = K.new_cache()
    for e in range(orders.shape[0]):
        for b0 in range(0, n, minibatch):
            b1 = min(n, b0 + minibatch)
            nt = 0
            for ii in range(b0, b1):
                i = orders[e, ii]
                m = K._hash_all(
                    X[i], s, M, diag, cutoff2, keys, vals, blocks, top_v, top_i, cache, ax
                )
                K._normalise(top_v, m, norm)
                z = 0.0
                mass = 0.0
                for j in range(m):
                    z += mu[top_i[j]] * top_v[j]
                    mass += top_v[j]
                err, cur = B._visit(z, mass, y[i], sw[i] if weighted else 1.0, weighted)
                for j in range(m):
                    a = top_i[j]
                    if not mark[a]:
                        mark[a] = True
                        touched[nt] = a
                        nt += 1
                    grad[a] += err * top_v[j]
                    curv[a] += cur * top_v[j]
            B._newton(touched, nt, mu, prec, grad, curv, mark)


def former_kernel(X, s, M, c2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot, mb):
    """The former kernel behind the new one's signature (its map-sized sums made here)."""
    n = mu.size
    _former_bayes_hash(X, s, M, c2, norm, keys, vals, blocks, y, sw, orders, mu, prec,
                       np.zeros(n), np.zeros(n), np.zeros(n, np.bool_), mb)  # fmt: skip


def _side_pass_frames(n):
    """The side-pass sample log's first n frames, cropped as the pipeline crops them."""
    from itertools import islice

    from hfrecon.geometry import TargetFrame
    from hfrecon.io.mcap_source import open_frames
    from hfrecon.workspace import Workspace

    log = Path(__file__).parents[1] / "sample_logs" / "side_pass.mcap"
    cfg = load_config([log.with_suffix(".target.toml")], [])
    t, w = cfg.target, cfg.workspace
    ws = Workspace.from_config(TargetFrame.from_pose(t.center, t.rpy_deg, t.size), w)
    out = []
    for f in islice(open_frames(log), n):
        r = np.linalg.norm(f.points, axis=1)
        pts = f.points_world()[(r >= w.min_range) & (r <= w.max_range)]
        out.append((np.array(f.origin_world), pts[ws.inside(pts)]))
    return out


def test_the_fused_kernels_give_the_bits_of_the_table_path_on_real_frames(monkeypatch):
    """pipelines/bayes-seabed.toml's map (its values of 2026-12-24) on the side pass's frames:
    the Bayesian update with each point's features on the fly and the minibatch's sums in their
    own table (issue 18), and the hit support's blocked grid, against the table path
    (`features_hash` + `bayes`) with the hit support's former table
    (test_hilbert_speed._RefSupport), and against the former kernel: the same means,
    precisions and hit counts, bit for bit."""
    from test_hilbert_speed import _RefSupport

    preset = {"optimiser": '"bayes"', "bayes_prior": 1.5, "seabed_free_per_hit": 1.0,
              "seabed_free_tile": 1.0, "hit_support": 0.5, "hit_support_peak": 1,
              "hit_support_cell": 0.2}  # fmt: skip
    cfg = load_config(overrides=[f"hilbert.{k}={v}" for k, v in preset.items()])
    frames = _side_pass_frames(70)
    new = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
    for o, p in frames:
        new.update(o, p)

    def table_path(X, s, M, c2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot, mb):
        assert not slot.any()  # the fused kernel's slots are 0 between calls
        idx, val = K.features_hash(X, s, M, c2, 27, norm, keys, vals, blocks)
        n = mu.size
        B.bayes(idx, val, y, sw, orders, mu, prec, np.zeros(n), np.zeros(n), np.zeros(n, bool), mb)

    monkeypatch.setattr(B, "bayes_hash", table_path)
    ref = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
    h = cfg.hilbert
    gate = _RefSupport(h.hit_support, h.hit_support_floor, h.hit_support_cell, h.hit_support_peak)
    setattr(ref, "_support", gate)  # noqa: B010 (another class than HitSupport)
    for o, p in frames:
        ref.update(o, p)
    n = new.num_anchors
    assert n == ref.num_anchors > 10000 and new._seabed.estimate() is not None
    assert np.array_equal(new._w[:n], ref._w[:n]) and np.array_equal(new._prec[:n], ref._prec[:n])
    assert np.any(new._prec[:n] > 1.5) and not new._grad.any()
    for name, value in gate.state().items():
        assert np.array_equal(new._support.state()[name], value)
    monkeypatch.setattr(B, "bayes_hash", former_kernel)  # and the kernel it replaced
    old = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
    for o, p in frames:
        old.update(o, p)
    assert np.array_equal(new._w[:n], old._w[:n]) and np.array_equal(new._prec[:n], old._prec[:n])


@pytest.mark.parametrize(("full", "norm"), [(False, "none"), (False, "sum"), (True, "none")])
def test_each_compiled_loop_gives_the_table_paths_bits(monkeypatch, full, norm):
    """`bayes_hash` runs a full L, a diagonal one and a diagonal one without normalisation
    (the default: `_bayes_fused`, written out) each in its own kernel
    (issue 18, fourteenth pass): all three against the table path (`features_hash` + `bayes`),
    bit for bit; the full L's off-diagonal terms and the sum normalisation move the weights (a
    loop taking another case's features would not match)."""
    L = [[0.03, 0.01, 0.0], [0.01, 0.02, 0.004], [0.0, 0.004, 0.025]] if full else None
    kw: dict[str, object] = (
        {"length_scale_full": L} if full else {"length_scale": (0.15, 0.12, 0.18)}
    )
    kw["feature_norm"] = norm
    new = _map(**kw)  # pyright: ignore[reportArgumentType]

    def table_path(X, s, M, c2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot, mb):
        assert (M[0, 1] != 0.0) == full
        idx, val = K.features_hash(X, s, M, c2, 27, norm, keys, vals, blocks)
        n = mu.size
        B.bayes(idx, val, y, sw, orders, mu, prec, np.zeros(n), np.zeros(n), np.zeros(n, bool), mb)

    monkeypatch.setattr(B, "bayes_hash", table_path)
    ref = _map(**kw)  # pyright: ignore[reportArgumentType]
    n = new.num_anchors
    assert n == ref.num_anchors > 100 and np.any(new._prec[:n] != new.params.bayes_prior)
    assert np.array_equal(new._w[:n], ref._w[:n]) and np.array_equal(new._prec[:n], ref._prec[:n])
