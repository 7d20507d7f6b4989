"""The seabed estimate of `hilbert.seabed_free_*` is used only where there is a seabed (issue 16,
twelfth pass; hfrecon/mapping/seabed_free.py `_estimate`): the densest layer of hit heights is
the seabed only when no more hits lie below it than above it (or 15 % of its own, the noise's
share); else the densest layer below it that stands apart from it; else there is none. A
floating target (no seabed under it) is then not carved by the seabed's free samples, while a
target on a seabed gets the very same samples as before."""

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score
from test_hilbert import CENTRE, RADIUS, P, sphere_frames, sphere_grid, sphere_hits
from test_seabed_free import SEABED_Z
from test_seabed_free import _frames as seabed_frames  # a 2 m box on a noisy flat seabed

from hfrecon.mapping import HilbertMap, _seabed_kernels
from hfrecon.mapping.seabed_free import MIN_HITS, SEPARATE, SeabedFree

# pipelines/bayes-seabed.toml's Hilbert map (the eleventh pass's candidate)
PRESET = {"optimiser": "bayes", "bayes_prior": 1.5, "seabed_free_per_hit": 1.0,
          "seabed_free_tile": 1.0, "hit_support": 0.5, "hit_support_peak": 1,
          "hit_support_cell": 0.2}  # fmt: skip


def _sphere_auc(lowest: bool) -> tuple[float, HilbertMap]:
    hm = HilbertMap(P(**PRESET), seed=0)
    hm._seabed.lowest = lowest
    for o, p in sphere_frames(16):
        hm.update(o, p)
    spec = sphere_grid()
    r = np.linalg.norm(spec.centres() - CENTRE, axis=1)
    return roc_auc_score(np.abs(r - RADIUS) <= spec.resolution, hm.query_grid(spec).ravel()), hm


def test_a_floating_sphere_has_no_seabed_and_keeps_its_underside():
    """test_hilbert.py's sphere (no seabed under it) with the preset: no estimate, no samples,
    ROC-AUC >= 0.98; the densest-layer rule took the sphere's middle for the seabed (0.81)."""
    auc, hm = _sphere_auc(lowest=True)
    assert hm._seabed.estimate() is None and hm._seabed.hist.sum() > 20000
    assert auc >= 0.98, auc
    old, hm_old = _sphere_auc(lowest=False)
    assert hm_old._seabed.estimate() is not None and old < 0.9, old


def test_a_sphere_seen_only_from_above_has_no_seabed():
    rng = np.random.default_rng(0)
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    sb = SeabedFree(1.0, 0.15, 0.6, 0.5, tile=1.0)
    for a in np.concatenate([ang, ang]):
        origin = np.array([5 * np.cos(a), 5 * np.sin(a), 3.0])
        pts = sphere_hits(origin, 1500, rng, 0.01)
        sb.observe(pts)
        assert sb.estimate() is None
        assert len(sb.samples(pts, rng)[0]) == 0


def test_a_target_on_a_seabed_keeps_every_seabed_sample():
    """The box on the noisy seabed: the same estimate and the same samples in every frame as
    the densest-layer rule, and the ground below the seabed reads free."""
    new, old = SeabedFree(1.0, 0.15, 0.6, 0.5, tile=1.0), SeabedFree(1.0, 0.15, 0.6, 0.5, tile=1.0)
    old.lowest = False
    n = 0
    for i, (origin, pts) in enumerate(seabed_frames()):
        xs = []
        for sb in (new, old):
            sb.observe(pts)
            xs.append(sb.samples(pts, np.random.default_rng(i), origin)[0])
        assert new.estimate() == old.estimate() and np.array_equal(xs[0], xs[1])
        n += len(xs[0])
    z = new.estimate()
    assert n > 10000 and z is not None and abs(z - SEABED_Z) < 0.05
    hm = HilbertMap(P(**PRESET), seed=0)
    off = HilbertMap(P(**(PRESET | {"seabed_free_per_hit": 0.0})), seed=0)
    for origin, pts in seabed_frames():
        hm.update(origin, pts)
        off.update(origin, pts)
    xy = np.column_stack([np.linspace(-6, 6, 200), np.full(200, 3.0)])
    below = np.column_stack([xy, np.full(200, SEABED_Z - 0.35)])
    assert hm.untempered().query(below).mean() < off.untempered().query(below).mean() - 0.05
    assert hm.untempered().query(below).mean() < 0.5


def test_a_box_top_denser_than_the_seabed_is_not_the_seabed():
    """A tall box seen from above with a narrow ring of seabed around it (box-orbit-buried):
    its top is the densest layer, but its walls and the seabed lie below; the estimate is the
    seabed, the layer below that stands apart."""
    rng = np.random.default_rng(1)
    top = np.column_stack([rng.uniform(-3, 3, (9000, 2)), rng.normal(3.0, 0.05, 9000)])
    wall = np.column_stack([np.full(6000, 3.0), rng.uniform(-3, 3, 6000), rng.uniform(0, 3, 6000)])
    bed = np.column_stack([rng.uniform(-4.5, 4.5, (12000, 2)), rng.normal(0.0, 0.1, 12000)])
    bed = bed[np.abs(bed[:, :2]).max(axis=1) > 3.0]
    sb = SeabedFree(1.0, 0.15, 0.6, 0.5)
    sb.observe(np.concatenate([top, wall, bed]))
    z = sb.estimate()
    assert z is not None and abs(z) < 0.05
    old = SeabedFree(1.0, 0.15, 0.6, 0.5)
    old.lowest = False
    old.observe(np.concatenate([top, wall, bed]))
    assert abs(old.estimate() - 3.0) < 0.05  # type: ignore[operator]  # the top, before


@pytest.mark.parametrize("sigma", [0.1, 0.4])
def test_a_bare_noisy_seabed_is_the_seabed(sigma):
    """Noise alone (as many hits below the seabed as above it, a tenth of them beyond the band
    at 0.4 m: the far noisy dives) does not reject a seabed; on a sharp seabed, a one-sided tail
    below it of 12 % of its hits does not either."""
    rng = np.random.default_rng(2)
    bed = np.column_stack([rng.uniform(-6, 6, (20000, 2)), rng.normal(0.0, sigma, 20000)])
    sb = SeabedFree(1.0, 0.15, 0.6, 0.5)
    sb.observe(bed)
    z = sb.estimate()
    assert z is not None and abs(z) < 0.05
    if sigma > 0.2:
        return
    tail = np.column_stack([rng.uniform(-6, 6, (2400, 2)), rng.uniform(-2.0, -0.6, 2400)])
    sb.observe(tail)
    assert sb.estimate() is not None


def _peak_below(smooth, lo):
    """The estimate's kernel (`_seabed_kernels._peak_below`), None for its -1."""
    best = _seabed_kernels._peak_below(smooth, lo, SEPARATE)
    return None if best < 0 else best


def test_a_peak_below_must_stand_apart_from_the_layer_above():
    ramp = np.arange(100, dtype=np.int64)  # rising to the layer above: its foot, no layer
    assert _peak_below(ramp, 100) is None and _peak_below(ramp, 0) is None
    two = np.concatenate([np.full(10, 5), np.full(10, 50), np.full(10, 5), np.full(5, 80)])
    assert _peak_below(two, 30) in range(10, 20)
    assert _peak_below(two.astype(np.int64) * 0, 30) is None


def test_too_few_hits_in_a_lower_layer_is_no_seabed():
    """A box top with sparse walls below it (so not the seabed) and a thin layer under them
    that stands apart but holds fewer than `MIN_HITS` hits in its band: no estimate."""
    rng = np.random.default_rng(3)
    top = np.column_stack([rng.uniform(-3, 3, (5000, 2)), rng.normal(3.0, 0.05, 5000)])
    low = np.column_stack([rng.uniform(-3, 3, (MIN_HITS // 2, 2)), np.zeros(MIN_HITS // 2)])
    under = np.column_stack(
        [np.full(1000, 3.0), rng.uniform(-3, 3, 1000), rng.uniform(0.5, 3, 1000)]
    )
    sb = SeabedFree(1.0, 0.15, 0.6, 0.5)
    sb.observe(np.concatenate([top, low, under]))
    assert sb.estimate() is None


def test_a_restored_map_reads_the_same_rule(tmp_path):
    hm = HilbertMap(P(seabed_free_per_hit=1.0), seed=0)
    for o, p in sphere_frames(4):
        hm.update(o, p)
    back = HilbertMap.load(hm.save(tmp_path / "m.npz"))
    assert hm._seabed.estimate() is None and back._seabed.estimate() is None
    assert np.array_equal(back._seabed.hist, hm._seabed.hist)
