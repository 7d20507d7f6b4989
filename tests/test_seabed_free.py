"""Seabed-aware free space in the Hilbert map (issue 16, eighth pass; hfrecon/mapping/
seabed_free.py): the map estimates the seabed from its own hits and learns the ground below
it as free, so the shell of a noisy seabed no longer reads occupied under the seabed."""

import numpy as np
import pytest
from sgd_preset import sgd_hilbert

from hfrecon.config import HilbertConfig
from hfrecon.errors import ConfigError
from hfrecon.mapping import HilbertMap, Params
from hfrecon.mapping import seabed_free as S
from hfrecon.mapping.seabed_free import MIN_HITS, SeabedFree

SEABED_Z = -0.4


def _frames(n_frames=6, noise=0.15, seed=3):
    """A sonar 4 m above a noisy flat seabed at SEABED_Z with a 2 m box standing on it: hits
    (world) seen from above, the box's top at SEABED_Z + 1 and its sides."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_frames):
        origin = np.array([-6.0 + k, 0.0, SEABED_Z + 4.0])
        bed = np.column_stack([rng.uniform(-8, 8, (4000, 2)), np.full(4000, SEABED_Z)])
        bed = bed[~((np.abs(bed[:, 0]) < 1) & (np.abs(bed[:, 1]) < 1))]
        top = np.column_stack([rng.uniform(-1, 1, (800, 2)), np.full(800, SEABED_Z + 1.0)])
        side = np.column_stack(
            [np.full(400, -1.0), rng.uniform(-1, 1, 400), rng.uniform(SEABED_Z, SEABED_Z + 1, 400)]
        )
        pts = np.concatenate([bed, top, side])
        d = pts - origin  # range noise along the ray: a fat seabed
        pts = pts + d / np.linalg.norm(d, axis=1, keepdims=True) * rng.normal(0, noise, (len(d), 1))
        out.append((origin, pts))
    return out


def _map(per_hit, **kw):
    hm = HilbertMap(Params.from_config(HilbertConfig(), seabed_free_per_hit=per_hit, **kw), seed=0)
    for origin, pts in _frames():
        hm.update(origin, pts)
    return hm


def test_the_estimate_is_the_seabed_not_the_box_top():
    sb = SeabedFree(1.0, 0.15, 0.6, 0.5)
    assert sb.estimate() is None
    for _, pts in _frames():
        sb.observe(pts)
    z = sb.estimate()
    assert z is not None and abs(z - SEABED_Z) < 0.05


def test_no_estimate_before_enough_hits():
    sb = SeabedFree(1.0, 0.15, 0.6, 0.5)
    sb.observe(np.column_stack([np.zeros((MIN_HITS - 1, 2)), np.full(MIN_HITS - 1, 2.0)]))
    assert sb.estimate() is None
    x, hit = sb.samples(np.zeros((10, 3)), np.random.default_rng(0))
    assert x.shape == (0, 3) and hit.shape == (0,)


def test_samples_lie_below_the_seabed_under_seabed_hits_only():
    sb = SeabedFree(2.0, 0.15, 0.6, 0.5)
    frames = _frames()
    for _, pts in frames:
        sb.observe(pts)
    z = sb.estimate()
    assert z is not None
    pts = frames[0][1]
    x, hit = sb.samples(pts, np.random.default_rng(1))
    assert len(x) == len(hit) > 0
    assert np.all(x[:, 2] <= z - 0.15 + 1e-12) and np.all(x[:, 2] >= z - 0.75 - 1e-12)
    assert np.array_equal(x[:, :2], pts[hit, :2])  # straight below the hit
    assert np.all(np.abs(pts[hit, 2] - z) <= 0.5)  # seabed hits only: not the box top
    assert len(x) == 2 * len(np.unique(hit))


def test_off_in_the_sgd_map_and_the_map_without_it_is_unchanged():
    assert HilbertConfig().seabed_free_per_hit == 1.0  # on in the default since the twelfth pass
    assert sgd_hilbert().seabed_free_per_hit == 0.0  # off in pipelines/sgd.toml
    origin, pts = _frames(1)[0]
    base = HilbertMap.from_config(sgd_hilbert(), seed=0)
    X, y = base.dataset(origin, pts, 0)
    assert len(X) == len(y) and int(y.sum()) == len(pts)
    on = HilbertMap(Params.from_config(sgd_hilbert(), seabed_free_per_hit=1.0), seed=0)
    on._seabed.observe(np.concatenate([p for _, p in _frames()]))
    X2, y2 = on.dataset(origin, pts, 0)
    # the same hits and ray samples first (the seabed's draws are its own), then the seabed's
    assert np.array_equal(X2[: len(X)], X) and np.array_equal(y2[: len(y)], y)
    assert len(X2) > len(X) and not y2[len(y) :].any()


def test_the_ground_below_a_noisy_seabed_reads_less_occupied():
    off, on = _map(0.0), _map(1.0)
    xy = np.column_stack([np.linspace(-6, 6, 200), np.full(200, 3.0)])
    below = np.column_stack([xy, np.full(200, SEABED_Z - 0.35)])
    surface = np.column_stack([xy, np.full(200, SEABED_Z)])
    u_off, u_on = off.untempered(), on.untempered()
    assert u_on.query(below).mean() < u_off.query(below).mean() - 0.05
    assert u_on.query(surface).mean() > 0.5  # the seabed itself still reads occupied
    top = np.column_stack([np.zeros((20, 2)), np.full(20, SEABED_Z + 1.0)])
    assert np.allclose(u_on.query(top), u_off.query(top), atol=0.05)  # the box top: untouched


def test_tiles_follow_a_sloping_seabed():
    """Per tile (`seabed_free_tile`), the height under a hit is its tile's seabed: on a seabed
    that slopes 0.1 m a metre, the samples follow the slope; the one plane does not."""
    rng = np.random.default_rng(2)
    xy = rng.uniform(-6, 6, (20000, 2))
    pts = np.column_stack([xy, 0.1 * xy[:, 0] + rng.normal(0, 0.05, len(xy))])
    for tile, tol in ((1.0, 0.08), (0.0, None)):
        sb = SeabedFree(1.0, 0.0, 1e-9, 0.8, tile=tile)
        sb.observe(pts)
        sb.observe(pts)  # the tiles start once the plane's estimate exists
        x, hit = sb.samples(pts[:2000], np.random.default_rng(0))
        err = np.abs(x[:, 2] - 0.1 * pts[hit, 0])
        if tol is None:
            assert np.median(err) > 0.15
        else:
            assert np.percentile(err, 95) < tol


def test_no_samples_next_to_what_stands_on_the_seabed():
    """`seabed_free_clear`: the tiles around the box (its top and sides stand above the seabed
    band) get no samples, so a buried part beside it is left unknown; far seabed still does."""
    sb = SeabedFree(1.0, 0.15, 0.6, 0.5, tile=1.0, clear=0.1)
    frames = _frames()
    for _, pts in frames:
        sb.observe(pts)
    pts = frames[0][1]
    x, _ = sb.samples(pts, np.random.default_rng(1))
    near_box = np.max(np.abs(x[:, :2]), axis=1) < 1.9  # the box's tiles and the ring around
    assert len(x) > 0 and not near_box.any()
    everywhere = SeabedFree(1.0, 0.15, 0.6, 0.5, tile=1.0)
    for _, p in frames:
        everywhere.observe(p)
    y, _ = everywhere.samples(pts, np.random.default_rng(1))
    assert (np.max(np.abs(y[:, :2]), axis=1) < 1.9).sum() > 100


def test_the_estimate_survives_save_and_load(tmp_path):
    on = _map(1.0, seabed_free_tile=1.0)
    back = HilbertMap.load(on.save(tmp_path / "m.npz"))
    assert back._seabed.estimate() == on._seabed.estimate()
    assert np.array_equal(back._seabed._tiles.keys, on._seabed._tiles.keys)
    assert np.array_equal(back._seabed._sums, on._seabed._sums) and len(on._seabed._tiles) > 10
    grid = np.array([[0.0, 3.0, SEABED_Z - 0.3], [2.0, 2.0, SEABED_Z]])
    assert np.array_equal(back.query(grid), on.query(grid))


@pytest.mark.parametrize(
    "bad", [{"seabed_free_per_hit": -1.0}, {"seabed_free_depth": 0.0}, {"seabed_free_band": 0.0}]
)
def test_bad_settings_are_config_errors(bad):
    with pytest.raises((ConfigError, ValueError)):
        HilbertMap(Params.from_config(HilbertConfig(), **bad), seed=0)


def _peak_below(smooth, lo):
    """The numpy code of `_seabed_kernels._peak_below` (None for its -1), the references' own."""
    if lo <= 0:
        return None
    s = smooth[:lo]
    dip = np.minimum.accumulate(s[::-1])[::-1]  # the lowest value from each bin up to lo
    ok = np.flatnonzero(s > S.SEPARATE * dip)
    return int(ok[np.argmax(s[ok])]) if len(ok) else None


def _numpy_estimate(sb):
    """`SeabedFree._estimate` in numpy (its code before the thirteenth pass's kernel)."""
    a, b = sb._span
    if a == b:
        return None
    k = int(round(S.SMOOTH / S.BIN))
    off = max(a - k, 0)
    hist = sb.hist[off : min(b + k, sb.hist.size)]
    if hist.size < 2 * k + 1:  # "same" would return the kernel's length
        off, hist = 0, sb.hist
    smooth = np.convolve(hist, np.ones(2 * k + 1, dtype=np.int64), mode="same")
    mode: int | None = int(np.argmax(smooth))
    w = int(round(sb.band / S.BIN))
    while mode is not None:
        lo, hi = max(mode - w, 0), min(mode + w + 1, hist.size)
        layer = hist[lo:hi]
        total = int(layer.sum())
        if total < MIN_HITS:
            return None
        below, above = int(hist[:lo].sum()), int(hist[hi:].sum())
        if not sb.lowest or below <= max(S.BELOW_ABOVE * above, S.BELOW_LAYER * total):
            median = off + lo + int(np.searchsorted(np.cumsum(layer), 0.5 * total))
            return (median + 0.5) * S.BIN - S.LIMIT
        mode = _peak_below(smooth, lo)
    return None


def _full_estimate(sb):
    """The estimate with the whole histogram smoothed (the code before the twelfth session's
    trimmed smoothing), the reference for `SeabedFree._estimate`."""
    from hfrecon.mapping import seabed_free as S

    hist = sb.hist
    if not hist.any():
        return None
    k = int(round(S.SMOOTH / S.BIN))
    smooth = np.convolve(hist, np.ones(2 * k + 1, dtype=np.int64), mode="same")
    mode, b = int(np.argmax(smooth)), int(round(sb.band / S.BIN))
    while mode is not None:
        lo, hi = max(mode - b, 0), min(mode + b + 1, hist.size)
        total = int(hist[lo:hi].sum())
        if total < S.MIN_HITS:
            return None
        below, above = int(hist[:lo].sum()), int(hist[hi:].sum())
        if below <= max(S.BELOW_ABOVE * above, S.BELOW_LAYER * total):
            median = lo + int(np.searchsorted(np.cumsum(hist[lo:hi]), 0.5 * total))
            return (median + 0.5) * S.BIN - S.LIMIT
        mode = _peak_below(smooth, lo)
    return None


def test_the_trimmed_histogram_and_the_bulk_tile_index_give_the_same_answers():
    """The estimate smoothed over the occupied bins only, and the tiles found by `searchsorted`
    (issue 18), against the whole histogram's smoothing and a dict: layers floating, stacked,
    at the histogram's ends."""
    rng = np.random.default_rng(3)
    found = tiled = 0
    for trial in range(60):
        sb, ref = SeabedFree(1, 0.15, 0.6, 0.5, tile=1.0), {}
        for _ in range(4):
            zs = rng.uniform(-5, 5, rng.integers(1, 4)) if trial % 5 else [-1023.95, 1023.9]
            P = np.concatenate([
                np.column_stack([rng.uniform(-9, 9, (n, 2)), z + rng.normal(0, 0.2, n)])
                for z, n in zip(zs, rng.integers(50, 900, len(zs)), strict=True)
            ])  # fmt: skip
            sb.observe(P)
            assert sb.estimate() == _full_estimate(sb)
            found += sb.estimate() is not None
        for i, k in enumerate(sb._tiles.keys.tolist()):
            ref.setdefault(k, i)
        q = sb._keys(rng.uniform(-11, 11, (300, 3)))
        assert np.array_equal(sb._tiles.find(q), [ref.get(k, -1) for k in q.tolist()])
        assert len(ref) == len(sb._tiles) == len(sb._sums)
        tiled += len(sb._tiles) > 100
    assert found > 50 and tiled > 20


class _NumpySeabed(SeabedFree):
    """The numpy code that `_seabed_kernels` replaced (issue 18, thirteenth pass): the
    reference of its bits."""

    def observe(self, points):
        i = np.floor((points[:, 2] + S.LIMIT) / S.BIN).astype(np.int64)
        i = i[(i >= 0) & (i < self.hist.size)]
        if len(i):
            lo, hi = int(i.min()), int(i.max()) + 1
            self.hist[lo:hi] += np.bincount(i - lo, minlength=hi - lo)
            a, b = self._span
            self._span = (lo, hi) if a == b else (min(a, lo), max(b, hi))
        self._z = _numpy_estimate(self)
        self._observe_tiles(points)

    def _observe_tiles(self, points):
        z = self.estimate()
        if z is None or self.tile <= 0:
            return
        bed = np.abs(points[:, 2] - z) <= self.band
        sel = bed | (points[:, 2] > z + self.band)
        bed, pts = bed[sel].astype(np.float64), points[sel]
        keys, inv = np.unique(self._keys(pts), return_inverse=True)
        add = [np.bincount(inv, w) for w in (pts[:, 2] * bed, bed, 1.0 - bed)]
        rows = self._tiles.add(keys)
        if len(self._tiles) > len(self._sums):
            grow = np.zeros((len(self._tiles) - len(self._sums), 3))
            self._sums = np.concatenate([self._sums, grow])
        self._sums[rows] += np.column_stack(add)

    def samples(self, points, rng, origin=None):
        assert self.above <= 0
        z = self.estimate()
        if z is None or len(points) == 0:
            return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        near = np.flatnonzero(np.abs(points[:, 2] - z) <= self.band)
        n = np.floor(self.per_hit + rng.random(len(near))).astype(np.int64)
        n[~self.cleared(points[near])] = 0
        hit = np.repeat(near, n)
        out = points[hit].copy()
        floor = np.repeat(self.local(points[near], z), n)
        out[:, 2] = floor - self.cut - self.depth * rng.random(len(hit))
        return out, hit


@pytest.mark.parametrize("tile, clear, per_hit, lowest", [
    (1.0, 0.0, 1.0, True), (0.5, 0.3, 2.5, True), (0.0, 0.0, 1.0, True), (1.0, 0.0, 0.7, False),
])  # fmt: skip
def test_the_kernels_give_the_bits_of_the_numpy_code(tile, clear, per_hit, lowest):
    """The seabed's numba kernels (the histogram, the estimate, the tiles' tallies, the
    samples) against the numpy code they replaced, frame by frame: the same state arrays, the
    same samples and the same random draws taken. A seabed with a box on it, a floating layer,
    tiles across 0 (negative keys) and tiles that reach `TILE_MIN` hits."""
    rng = np.random.default_rng(11)
    new, ref = (
        c(per_hit, 0.15, 0.6, 0.5, tile=tile, clear=clear) for c in (SeabedFree, _NumpySeabed)
    )
    new.lowest = ref.lowest = lowest
    seen = 0
    for f, (_, pts) in enumerate(_frames(n_frames=8, seed=5)):
        if f % 3 == 2:  # a floating layer over the seabed: the lowest-layer rule's other paths
            layer = np.column_stack([rng.uniform(-3, 3, (700, 2)), rng.normal(2.0, 0.1, 700)])
            pts = np.concatenate([pts, layer])
        new.observe(pts)
        ref.observe(pts)
        assert new.estimate() == ref.estimate() == _numpy_estimate(new)
        for k in ("seabed_hist", "seabed_tiles", "seabed_sums"):
            assert np.array_equal(new.state()[k], ref.state()[k]), k
        r1, r2 = np.random.default_rng([f, 2]), np.random.default_rng([f, 2])
        (a, ha), (b, hb) = new.samples(pts, r1), ref.samples(pts, r2)
        assert np.array_equal(a, b) and np.array_equal(ha, hb)
        assert r1.random() == r2.random()  # the same draws taken
        seen += len(a)
    assert seen > 1000
    assert tile == 0 or (new._sums[:, 1] >= S.TILE_MIN).sum() > 10
