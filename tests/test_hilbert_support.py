"""Neighbour-supported hit steps in the Hilbert map (issue 16, eleventh pass;
hfrecon/mapping/hit_support.py, `hilbert.hit_support`): an isolated hit steps by its support
(the other hits in the 27 cells around it) / S, floored; a hit among others keeps its full step;
the gates do not depend on the order of a frame's hits, survive save/load, and off (the SGD
map of pipelines/sgd.toml) the map is the same as before, bit for bit; on in the default since
the twelfth pass (the peak form)."""

import numpy as np
import pytest
from sgd_preset import sgd_hilbert

from hfrecon.config import HilbertConfig, load_config
from hfrecon.errors import ConfigError
from hfrecon.mapping import HilbertMap, Params
from hfrecon.mapping.hit_support import HitSupport


def test_an_isolated_hit_loses_its_step_and_a_supported_one_keeps_it():
    g = HitSupport(2.0, 0.0, 0.1)
    pts = np.array([[0.05, 0.05, 0.05], [0.15, 0.05, 0.05], [0.25, 0.15, 0.05], [3.0, 3.0, 3.0]])
    w = g.scale(pts, None, 6)
    assert w is not None
    # supports: 1 (the second), 2, 1 (the second only: the first is two cells away), 0
    np.testing.assert_allclose(w, [0.5, 1.0, 0.5, 0.0, 1.0, 1.0])  # free samples: 1
    w = g.scale(np.array([[3.05, 3.0, 3.0]]), np.full(2, 0.5), 2)
    assert w is not None
    np.testing.assert_allclose(w, [0.25, 0.5])  # beside the earlier outlier: support 1
    w = HitSupport(2.0, 0.2, 0.1).scale(np.array([[9.0, 9.0, 9.0]]), None, 1)
    assert w is not None and w[0] == pytest.approx(0.2)  # the floor
    assert HitSupport(0.0, 0.0, 0.1).scale(pts, None, 6) is None


def test_the_gates_do_not_depend_on_the_order_of_a_frames_hits():
    rng = np.random.default_rng(0)
    pts = rng.normal(0, 0.5, (800, 3))
    w1 = HitSupport(3.0, 0.0, 0.1).scale(pts, None, 800)
    perm = rng.permutation(800)
    w2 = HitSupport(3.0, 0.0, 0.1).scale(pts[perm], None, 800)
    assert w1 is not None and w2 is not None
    assert 0.0 < w1.mean() < 1.0
    np.testing.assert_array_equal(w1[perm], w2)


def test_the_table_grows_and_keeps_its_counts():
    g = HitSupport(2.0, 0.0, 0.1)
    pts = np.random.default_rng(2).uniform(-20, 20, (3000, 3))
    g.scale(pts, None, 3000)
    before = g.state()
    assert g._keys.size > 1024 and before["support_hits"].sum() == 3000
    g._reserve(4 * g._keys.size)
    after = g.state()
    for name in before:
        np.testing.assert_array_equal(before[name], after[name])


def _frames(outliers):
    """A wall seen from 8 poses, with `outliers` returns a frame uniform in a 6 m box."""
    rng = np.random.default_rng(4)
    out = []
    for k in range(8):
        origin = np.array([0.0, -5.0 + 0.2 * k, 4.0])
        wall = np.column_stack([rng.uniform(-1, 1, 600), np.zeros(600), rng.uniform(0, 2, 600)])
        speckle = rng.uniform([2.0, -3.0, 0.0], [6.0, -0.5, 3.0], (outliers, 3))  # off the rays
        out.append((origin, np.vstack([wall, speckle])))
    return out, speckle


def _map(**kw):
    hm = HilbertMap(Params.from_config(sgd_hilbert(), **kw), seed=0)  # pipelines/sgd.toml
    frames, speckle = _frames(30)
    for o, p in frames:
        hm.update(o, p)
    return hm, speckle


def test_off_is_the_map_of_before_and_on_drops_the_speckle(tmp_path):
    off, speckle = _map()
    assert off._support.state() == {}
    ref = HilbertMap(Params.from_config(sgd_hilbert(), hit_ratio=0.0), seed=0)
    for o, p in _frames(30)[0]:
        ref.update(o, p)
    np.testing.assert_array_equal(off.weights, ref.weights)
    on, _ = _map(hit_support=2.0)
    wall = np.column_stack([np.linspace(-0.8, 0.8, 50), np.zeros(50), np.linspace(0.2, 1.8, 50)])
    assert on.query(wall).mean() > 0.6  # the wall still reads occupied

    def logit(q):
        return np.log(q / (1 - q))

    lone = logit(off.query(speckle))
    assert lone.min() > 0.0  # each speckle hit lifts the map where it lies
    assert np.abs(logit(on.query(speckle))).mean() < 0.3 * lone.mean()  # hardly any now
    back = HilbertMap.load(on.save(tmp_path / "m.npz"))
    o, p = _frames(30)[0][0]
    back.update(o, p)
    on.update(o, p)
    np.testing.assert_array_equal(back.weights, on.weights)  # the counts survive save/load


def test_bad_settings_are_config_errors():
    for bad in ("hilbert.hit_support=-1", "hilbert.hit_support_floor=2"):
        with pytest.raises(ConfigError):
            load_config(overrides=[bad])
    h = load_config().hilbert  # the default since the twelfth pass: the peak form
    assert (h.hit_support, h.hit_support_peak, h.hit_support_cell) == (0.5, 1, 0.2)
    assert sgd_hilbert().hit_support == 0.0


def test_the_peak_form_scales_a_hit_by_its_cell_against_the_densest_cell_near_it():
    g = HitSupport(0.5, 0.0, 0.1, peak=2)
    dense = [[0.05, 0.05, 0.05]] * 4
    pts = np.array(dense + [[0.25, 0.05, 0.05], [0.35, 0.05, 0.05], [0.95, 0.05, 0.05]])
    w = g.scale(pts, None, 7)
    assert w is not None
    # 4 hits in cell 0; cell 2 (1 hit) within 2 cells of it: 1 / (0.5 * 4); cell 3 is 3 cells
    # away (its densest neighbour: cell 2, 1 hit); cell 9 stands alone
    np.testing.assert_allclose(w, [1, 1, 1, 1, 0.5, 1, 1])


def test_a_gate_with_the_seabed_free_samples_gives_every_sample_a_weight():
    """hit_gate / hit_support / hit_ratio make step weights without per-hit weights; the seabed
    free samples appended after them need theirs too (they were left off: numba read past sw)."""
    hm = HilbertMap(Params.from_config(HilbertConfig(), hit_support=2.0, seabed_free_per_hit=2.0),
                    seed=0)  # fmt: skip
    rng = np.random.default_rng(3)
    bed = np.column_stack([rng.uniform(-3, 3, (2, 800)).T, rng.normal(0, 0.02, 800)])
    X, y, sw = hm.weighted_dataset(np.array([0.0, -6.0, 4.0]), bed, 0, None)
    assert sw is not None and len(sw) == len(X) == len(y)
    assert (y == 0).sum() > len(bed)  # the seabed's free samples are there
