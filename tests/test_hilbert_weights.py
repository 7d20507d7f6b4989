"""Per-sample weights of HilbertMap.update (the FLS images' ambiguous returns)."""

import numpy as np
import pytest
from sgd_preset import sgd_hilbert

from hfrecon.config import HilbertConfig
from hfrecon.errors import InputError
from hfrecon.mapping import HilbertMap, Params
from hfrecon.types import GridSpec


def P(**overrides):
    return Params.from_config(HilbertConfig(), **overrides)


def _frames(k, n, seed=0):
    """k frames of n noisy hits on a 2 m box face seen from 5 m, origins around it."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(k):
        a = 0.4 * i
        o = np.array([5 * np.cos(a), 5 * np.sin(a), 1.0 + 0.5 * (i % 2)])
        face = rng.uniform(-1, 1, (n, 3))
        face[:, 0] = 1.0 + rng.normal(0, 0.01, n)
        c, s_ = np.cos(a), np.sin(a)
        out.append((o, face @ np.array([[c, s_, 0], [-s_, c, 0], [0, 0, 1.0]])))
    return out


def _grid_around(centre, res=0.05, n=64):
    return GridSpec(origin=centre - res * (n - 1) / 2, resolution=res, shape=(n, n, n))


def _arc(origin, centre, n, half_angle_deg):
    """n points at the range of `centre`, spread over +-half_angle_deg in elevation."""
    d = centre - origin
    r = np.linalg.norm(d)
    u = d / r
    side = np.cross(u, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, u)
    a = np.deg2rad(np.linspace(-half_angle_deg, half_angle_deg, n))
    dirs = np.cos(a)[:, None] * u + np.sin(a)[:, None] * up
    return origin + r * dirs


def _logits(hm, q):
    p = np.clip(hm.query(q), 1e-12, 1 - 1e-12)
    return np.log(p / (1 - p))


def test_weights_of_one_give_the_unweighted_map_bit_for_bit():
    frames = _frames(4, 600)
    a, b = HilbertMap(P(), seed=3), HilbertMap(P(), seed=3)
    for o, p in frames:
        a.update(o, p)
        b.update(o, p, weights=np.ones(len(p)))
    np.testing.assert_array_equal(a.weights, b.weights)
    c = HilbertMap(P(), seed=3)
    c.update_batch([(o, p, None) for o, p in frames])
    d = HilbertMap(P(), seed=3)
    d.update_batch(frames)
    np.testing.assert_array_equal(c.weights, d.weights)


def test_an_arc_of_n_points_weighted_one_over_n_moves_the_map_like_one_hit():
    origin = np.array([0.0, 0.0, 0.0])
    centre = np.array([6.05, 0.05, 0.05])  # a lattice cell's centre (anchor spacing 0.1 m)
    n = 40
    arc = _arc(origin, centre, n, 0.4)  # +-4 cm: inside the hit's cell
    params = P(free_per_ray=8)  # the same number of free samples on every ray
    one = HilbertMap(params, seed=0)
    one.update(origin, centre[None])
    weighted = HilbertMap(params, seed=0)
    weighted.update(origin, arc, weights=np.full(n, 1.0 / n))
    plain = HilbertMap(params, seed=0)
    plain.update(origin, arc)
    q = _grid_around(centre).centres()
    l1, lw, lp = _logits(one, q), _logits(weighted, q), _logits(plain, q)
    # the total step (sum of the weight changes) and the logit at the hit agree within 10 %
    assert abs(weighted.weights.sum() - one.weights.sum()) < 0.1 * abs(one.weights.sum())
    at = np.argmin(np.linalg.norm(q - centre, axis=1))
    assert lw[at] == pytest.approx(l1[at], rel=0.1)
    # near the hit (the free samples stop 1 m short, on 40 rays instead of one, so the free
    # region is smoother but carries the same total step, checked by the sum above)
    near = np.linalg.norm(q - centre, axis=1) < 0.2
    assert np.abs(lw - l1)[near].max() < 0.15 * np.abs(l1[near]).max()
    # unweighted, the same arc is n hits: the map moves far more than for one hit
    assert lp[at] > 3 * l1[at] > 0


def test_weights_scale_free_samples_too():
    origin = np.zeros(3)
    hit = np.array([[5.0, 0.0, 0.0]])
    # the SGD map (pipelines/sgd.toml): a Newton step (bayes) is not linear in the weights
    params = Params.from_config(sgd_hilbert(), free_per_ray=20, free_margin=0.3)
    full, half = HilbertMap(params, seed=1), HilbertMap(params, seed=1)
    full.update(origin, hit)
    half.update(origin, hit, weights=[0.5])
    # one minibatch step from w = 0 is linear in the weights: every weight exactly halves
    np.testing.assert_allclose(half.weights, 0.5 * full.weights, rtol=1e-12, atol=1e-15)
    assert (half.weights < 0).any()  # free-sample anchors moved (halved) as well


@pytest.mark.parametrize(
    "bad, match",
    [
        ([0.5, 0.0], r"\(0, 1\]"),
        ([0.5, 1.5], r"\(0, 1\]"),
        ([0.5, np.nan], r"\(0, 1\]"),
        ([0.5], "shape"),
        ("x", "numbers"),
    ],
)
def test_bad_weights_are_input_errors(bad, match):
    hm = HilbertMap(P(), seed=0)
    with pytest.raises(InputError, match=match):
        hm.update(np.zeros(3), np.ones((2, 3)), weights=bad)
    assert hm.frames == 0 and hm.num_anchors == 0
