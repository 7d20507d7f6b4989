"""Issue 18 (tally-17): whole hits are added as a float32 one, the same bits as numpy's add.at
of the int 1 (which it casts to float32), on a grid already holding fractions."""

import numpy as np

from hfrecon.counts import HitCountGrid


def test_whole_hits_add_the_same_bits_as_add_at_of_the_int_one():
    rng = np.random.default_rng(7)
    g = HitCountGrid(lower=np.array([-1.0, -2.0, 0.5]), resolution=0.1, shape=(20, 30, 10),
                     reflection=np.diag([1.0, -1.0, 1.0, 1.0]))  # fmt: skip
    pts = rng.uniform([-1.2, -2.2, 0.4], [1.2, 1.2, 1.6], (3000, 3))
    g.add(pts[:1000], weights=rng.random(1000).astype(np.float32) * 0.37)  # fractions first
    want = g._hits.copy()
    g.add(pts[1000:])
    for p in (pts[1000:], pts[1000:] @ np.diag([1.0, -1.0, 1.0])):  # the hits, their images
        idx = np.floor((p - g.lower) / g.resolution).astype(np.int64)
        ok = np.all((idx >= 0) & (idx < np.asarray(g.shape)), axis=1)
        np.add.at(want.reshape(-1), np.ravel_multi_index(tuple(idx[ok].T), g.shape), 1)
    assert g._hits.dtype == np.float32 and g._hits.tobytes() == want.tobytes()
    assert np.any(want != np.round(want)) and want.max() >= 2  # fractions and repeated cells
