"""Hit-ratio gated hit steps in the Hilbert map (issue 16, eleventh pass;
hfrecon/mapping/hit_ratio.py, `hilbert.hit_ratio`): a hit in a cell that many rays crossed
steps by its cell's h / (h + passes) / ratio (floored), a hit in a cell no ray crossed keeps
its full step, the tally does not depend on the order of a frame's hits and survives save/load,
and off (0, the default) the map is the same as before, bit for bit."""

import numpy as np
import pytest
from test_hit_gate import _frames  # the noisy wall seen from 8 poses

from hfrecon.config import HilbertConfig, load_config
from hfrecon.errors import ConfigError
from hfrecon.mapping import HilbertMap, Params
from hfrecon.mapping.hit_ratio import HitRatio

ORIGIN = np.zeros(3)


def _ratio(**kw):
    args = {"ratio": 0.3, "floor": 0.1, "stop": 0.15, "window": 6.0, "free": "off"}
    return HitRatio(spacing=0.1, **(args | kw))


def _crossing():
    """40 rays along +x to a wall at x = 5.05 (they cross the cells at x = 4.0-4.1), and one hit
    in the cell (40, 0, 0) that they cross; one more hit, off every ray, in a cell of its own."""
    wall = np.column_stack([np.full(40, 5.05), np.full(40, 0.05), np.full(40, 0.05)])
    return np.vstack([wall, [[4.05, 0.05, 0.05], [4.05, 3.05, 0.05]]])


def test_a_hit_in_a_crossed_cell_is_scaled_and_one_in_an_uncrossed_cell_is_not():
    pts = _crossing()
    y = np.ones(len(pts))
    _, _, sw = _ratio().apply(ORIGIN, pts, pts, y, None, None)
    assert sw is not None
    # the crossed cell: h 1, p 40 -> r = 1/41, r / 0.3 < 0.1: the floor
    assert sw[40] == pytest.approx(0.1)
    assert sw[41] == 1.0  # r = 1: the full step
    assert sw[0] == 1.0  # the wall: 40 hits, no pass (the rays stop 0.15 m short)
    _, _, sw = _ratio(floor=0.0).apply(ORIGIN, pts, pts, y, None, None)
    assert sw is not None and sw[40] == pytest.approx((1 / 41) / 0.3)
    _, _, sw = _ratio(count=2.0).apply(ORIGIN, pts, pts, y, None, None)
    assert sw is not None and sw[40] == pytest.approx(0.5)  # h / count lifts it


def test_passes_stop_short_of_the_hit_and_start_a_window_before_it():
    r = _ratio(window=0.5)
    pts = _crossing()
    _, _, sw = r.apply(ORIGIN, pts, pts, np.ones(len(pts)), None, None)
    assert sw is not None and sw[40] == 1.0  # the cell lies 1 m before the wall: no pass
    st = r.state()
    assert st["ratio_passes"].sum() > 0 and st["ratio_hits"].sum() == len(pts)


def test_the_gates_do_not_depend_on_the_order_of_a_frames_hits():
    rng = np.random.default_rng(0)
    pts = rng.normal([4.0, 0.0, 0.0], 0.3, (800, 3))
    y = np.ones(len(pts))
    _, _, w1 = _ratio().apply(ORIGIN, pts, pts, y, None, None)
    perm = rng.permutation(len(pts))
    _, _, w2 = _ratio().apply(ORIGIN, pts[perm], pts[perm], y, None, None)
    assert w1 is not None and w2 is not None
    assert w1.min() < 1.0
    np.testing.assert_array_equal(w1[perm], w2)


def test_free_mode_adds_free_samples_at_low_ratio_passes():
    pts = _crossing()
    y = np.ones(len(pts))
    w = np.full(len(pts), 0.5)
    X, y2, sw = _ratio(free="pass").apply(ORIGIN, pts, pts, y, w.copy(), w)
    assert sw is not None and len(X) == len(y2) == len(sw)
    extra = X[len(pts) :]
    assert len(extra) == 40  # one per ray through the crossed cell (h 1, r 1/41 < 0.3)
    assert np.all(np.floor(extra / 0.1).astype(int) == [40, 0, 0])
    assert np.all(y2[len(pts) :] == 0) and np.all(sw[len(pts) :] == 0.5)


def _map(**kw):
    hm = HilbertMap(Params.from_config(HilbertConfig(), **kw), seed=0)
    for o, p in _frames(0.15):
        hm.update(o, p)
    return hm


def test_off_is_the_map_of_before_and_on_survives_save_load(tmp_path):
    off = _map()
    assert off._ratio.state() == {}
    ref = HilbertMap(Params.from_config(HilbertConfig(), hit_gate=0.0), seed=0)
    for o, p in _frames(0.15):
        ref.update(o, p)
    np.testing.assert_array_equal(off.weights, ref.weights)
    on = _map(hit_ratio=0.3, hit_ratio_window=6.0, hit_ratio_stop=0.15)
    assert not np.array_equal(on.weights, off.weights)
    back = HilbertMap.load(on.save(tmp_path / "m.npz"))
    for name, a in on._ratio.state().items():
        np.testing.assert_array_equal(back._ratio.state()[name], a)
    o, p = _frames(0.15)[0]
    back.update(o, p)
    on.update(o, p)
    np.testing.assert_array_equal(back.weights, on.weights)  # the tally survives save/load


def test_the_table_grows_and_keeps_its_tallies():
    r = _ratio()
    rng = np.random.default_rng(2)
    pts = rng.uniform(-20, 20, (3000, 3))
    r.apply(ORIGIN, pts, pts, np.ones(len(pts)), None, None)
    before = r.state()
    assert r._keys.size > 1024  # rehashed at least once
    r._reserve(4 * r._keys.size)
    after = r.state()
    for name in before:
        np.testing.assert_array_equal(before[name], after[name])


def test_bad_settings_are_config_errors():
    for bad in ("hilbert.hit_ratio=-0.1", "hilbert.hit_ratio=2", "hilbert.hit_ratio_window=0"):
        with pytest.raises(ConfigError):
            load_config(overrides=[bad])
    with pytest.raises(ConfigError):
        HilbertMap(Params.from_config(HilbertConfig(), hit_ratio_stop=2.0), seed=0)
    assert load_config().hilbert.hit_ratio == 0.0


def test_free_cell_mode_adds_one_free_sample_a_cell_at_its_centre():
    pts = _crossing()
    X, y2, sw = _ratio(free="cell").apply(ORIGIN, pts, pts, np.ones(len(pts)), None, None)
    assert sw is not None and len(X) == len(pts) + 1
    np.testing.assert_allclose(X[-1], [4.05, 0.05, 0.05])
    assert y2[-1] == 0 and sw[-1] == 1.0
    X, _, _ = _ratio(free="cell", count=1.0).apply(ORIGIN, pts, pts, np.ones(len(pts)), None, None)
    assert len(X) == len(pts)  # the cell has had 1 hit, not fewer than hit_ratio_count
