"""Count-gated hit steps in the Hilbert map (issue 16, ninth pass; hfrecon/mapping/hit_gate.py,
`hilbert.hit_gate`): a cell's first hits step by n / K, later ones fully, the free samples of
their rays are not scaled, and off (0) the map is the same as before, bit for bit."""

import numpy as np
import pytest

from hfrecon.config import HilbertConfig, load_config
from hfrecon.errors import ConfigError
from hfrecon.mapping import HilbertMap, Params
from hfrecon.mapping.hit_gate import HitGate


def test_the_gate_scales_a_cells_first_hits_only():
    g = HitGate(3.0, 0.1)
    a = np.array([[0.05, 0.05, 0.05], [0.05, 0.05, 0.05], [1.05, 0.05, 0.05]])
    w = g.scale(a, None, 5)
    assert w is not None
    np.testing.assert_allclose(w, [2 / 3, 2 / 3, 1 / 3, 1.0, 1.0])  # free samples: 1
    w = g.scale(a[:1], np.full(2, 0.5), 2)
    assert w is not None
    np.testing.assert_allclose(w, [0.5, 0.5])  # the cell's third hit: full weight
    assert HitGate(0.0, 0.1).scale(a, None, 5) is None


def test_the_gate_does_not_depend_on_the_order_of_a_frames_hits():
    pts = np.random.default_rng(0).normal(0, 0.2, (500, 3))
    w1 = HitGate(3.0, 0.1).scale(pts, None, 500)
    perm = np.random.default_rng(1).permutation(500)
    w2 = HitGate(3.0, 0.1).scale(pts[perm], None, 500)
    assert w1 is not None and w2 is not None
    np.testing.assert_array_equal(w1[perm], w2)


def _frames(noise):
    rng = np.random.default_rng(4)
    out = []
    for k in range(8):
        origin = np.array([0.0, -5.0 + 0.2 * k, 4.0])
        wall = np.column_stack([rng.uniform(-1, 1, 600), np.zeros(600), rng.uniform(0, 2, 600)])
        d = wall - origin
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        out.append((origin, wall + u * rng.normal(0, noise, (600, 1))))
    return out


def _map(gate, noise=0.15):
    hm = HilbertMap(Params.from_config(HilbertConfig(), hit_gate=gate), seed=0)
    for o, p in _frames(noise):
        hm.update(o, p)
    return hm


def test_off_is_the_map_of_before_and_on_thins_the_noise_shell(tmp_path):
    off, on = _map(0.0), _map(3.0)
    ref = HilbertMap(Params.from_config(HilbertConfig()), seed=0)
    for o, p in _frames(0.15):
        ref.update(o, p)
    np.testing.assert_array_equal(off.weights, ref.weights)
    shell = np.column_stack([np.zeros(50), np.full(50, 0.35), np.linspace(0.5, 1.5, 50)])
    core = shell * [1, 0, 1]

    def logit(p):
        return np.log(p / (1 - p)).mean()

    assert logit(on.query(shell)) < 0.75 * logit(off.query(shell))  # 2.3 sigma off the wall
    assert on.query(core).mean() > 0.6  # the wall itself still reads occupied
    back = HilbertMap.load(on.save(tmp_path / "m.npz"))
    o, p = _frames(0.15)[0]
    back.update(o, p)
    on.update(o, p)
    np.testing.assert_array_equal(back.weights, on.weights)  # the counts survive save/load


def test_a_bad_gate_is_a_config_error():
    with pytest.raises(ConfigError):
        load_config(overrides=["hilbert.hit_gate=-1"])
    assert load_config().hilbert.hit_gate == 0.0
