"""A low wing under the seabed-noise cut: the span from raised seabed cells.

The cluster is what stands more than `cut` (max(min_height, 3 sigma of the seabed's spread))
above the seabed. On a noisy log the cut is high (dr400-lawnmower-noisy: sigma 0.49 m, cut
1.48 m) and a low wing, 0.5-1 m above the seabed, is left out: the box is the fuselage's width
(3.1 m of an 8.8 m span). The wing is still in the points: where it is, the seabed "stands
higher" than the open seabed around.

Method (seen from around, where the plane of symmetry is known): the points in the box's
frame on a grid of `cell` cells in (x, y); per cell (at least `MIN_POINTS` points) the
`QUANTILE` percentile of the height above the seabed. The open seabed's level: the cells in
front of the nose and behind the tail (`REF_GAP` beyond the box's length, where no wing is);
a cell is raised when above their `REF_QUANTILE` percentile. A wing is symmetric: a cell counts
only when its mirror cell across the plane is raised too (the noise is not). The raised cells
connected (8-neighbours) to the box's own footprint, within its length, give the half span:
the farthest one's outer edge from the plane. The box is widened to it when that is more than
`WIDEN_CELLS` cells beyond its half width (never narrowed).

One side seen (`side`): the sensors' side only (the far side is the fuselage's shadow), and a
raised cell counts when a neighbour along x is raised too (a wing has a chord; single noisy
cells do not). The box is symmetric about the plane: both sides take that half span.

On the suite (box width as found -> widened, true): dr400-lawnmower-noisy 3.1 -> 9.1 m
(8.8), citation-port-roll 7.1 -> 14.1 (15.0), e90-stbd-near-high 12.0 -> 15.1 (14.3),
t38-port-far-noisy 5.1 -> 7.1 (7.4); the 16 others kept (their raised span within 2 cells of
the box). Fused F with the detected box: dr400 +0.135, e90 +0.004, citation +0.000, t38-port
-0.018 (docs/dev-notes/issue-17-detect-7.md).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

MIN_POINTS = 5  # points a cell needs for its height statistic
QUANTILE = 75.0  # a cell's height: this percentile of its points' heights above the seabed
REF_GAP = 2.0  # m beyond the box's length: the open seabed's reference cells
REF_QUANTILE = 95.0  # raised: above this percentile of the reference cells' heights
REF_MIN = 50  # reference cells needed (else no widening)
REACH = 8.0  # m beyond the box's half width searched
WIDEN_CELLS = 2  # the box is widened when the raised span is more than this many cells wider


def widen(points, n, d, c0, R, lo, hi, off: float, *, cell: float, origins=None):
    """The box [lo, hi] (local frame: world = c0 + R @ local; plane at local y = `off`; seabed
    n.x + d = 0) widened to the raised span (`raised_half_span`): seen from around when
    `origins` is None, else one side seen (the sensors' side, from the origins (N, 3))."""
    half = max(abs(float(lo[1]) - off), abs(float(hi[1]) - off))
    side = 0.0
    if origins is not None:
        side = 1.0 if float(np.median((origins - c0) @ R[:, 1])) > off else -1.0
    local = (points - c0) @ R
    hs = raised_half_span(local, points @ n + d, lo, hi, off, cell=cell, side=side)
    if hs is None or hs <= half + WIDEN_CELLS * cell:
        return lo, hi
    lo, hi = lo.copy(), hi.copy()
    lo[1], hi[1] = off - hs, off + hs
    return lo, hi


def raised_half_span(
    local, height, lo, hi, off: float, *, cell: float, side: float = 0.0
) -> float | None:
    """The half span (from the plane of symmetry at local y = `off`) of the raised cells
    connected to the box's footprint, or None (too few reference cells, none raised).
    `local` (N, 3): every measured point in the box's frame; `height` (N,): its height above
    the seabed; `lo`, `hi`: the box's corners in that frame."""
    half = max(abs(float(lo[1]) - off), abs(float(hi[1]) - off))
    reach_y = half + REACH
    x0, x1 = float(lo[0]) - REF_GAP - 4.0, float(hi[0]) + REF_GAP + 4.0
    n_y = int(np.ceil(reach_y / cell))  # cells each side of the plane: symmetric grid
    n_x = int(np.ceil((x1 - x0) / cell))
    y = local[:, 1] - off
    sel = (local[:, 0] >= x0) & (local[:, 0] < x0 + n_x * cell) & (np.abs(y) < n_y * cell)
    if not sel.any():
        return None
    i = np.floor((local[sel, 0] - x0) / cell).astype(np.int64)
    j = np.floor(y[sel] / cell).astype(np.int64) + n_y
    key = i * (2 * n_y) + j
    order = np.argsort(key, kind="stable")
    key, h = key[order], height[sel][order]
    cells, start, count = np.unique(key, return_index=True, return_counts=True)
    stat = np.full(n_x * 2 * n_y, np.nan)
    for k, s, c in zip(cells, start, count, strict=True):
        if c >= MIN_POINTS:
            stat[k] = np.percentile(h[s : s + c], QUANTILE)
    stat = stat.reshape(n_x, 2 * n_y)
    xc = x0 + (np.arange(n_x) + 0.5) * cell
    yc = (np.arange(2 * n_y) - n_y + 0.5) * cell
    ref_rows = (xc < float(lo[0]) - REF_GAP) | (xc > float(hi[0]) + REF_GAP)
    ref = stat[ref_rows]
    ref = ref[np.isfinite(ref)]
    if len(ref) < REF_MIN:
        return None
    raised = np.isfinite(stat) & (stat > float(np.percentile(ref, REF_QUANTILE)))
    if not side:
        raised &= raised[:, ::-1]  # its mirror cell across the plane too
    else:  # one side seen: a wing has a chord, its raised neighbour along x too
        along = np.zeros_like(raised)
        along[1:] |= raised[:-1]
        along[:-1] |= raised[1:]
        raised &= along
    in_len = (xc >= float(lo[0])) & (xc <= float(hi[0]))
    raised[~in_len] = False
    labels, _ = ndimage.label(raised, structure=np.ones((3, 3), bool))  # pyright: ignore[reportGeneralTypeIssues]
    foot = np.abs(yc) <= half
    touching = np.unique(labels[:, foot][raised[:, foot]])
    keep = np.isin(labels, touching[touching > 0])
    if not keep.any():
        return None
    cols = keep.any(axis=0) & (side * yc >= 0)  # one side seen (`side` +1: +y): that side's
    return float(np.abs(yc[cols]).max() + 0.5 * cell) if cols.any() else None


SLICE_MIN_CELLS = 2  # a slice across the heading is the target's when it holds this many cells
SLICE_GAP = 1  # empty slices bridged


def slice_extent(local, cell: float) -> tuple[float, float] | None:
    """(x_lo, x_hi) of the cluster (M, 3; box frame, x along the heading) from the slices
    across the heading that hold at least `SLICE_MIN_CELLS` occupied `cell` cells, walked out
    from the median's slice (gaps of `SLICE_GAP` slices bridged): a tapering nose or tail
    holds few points (the points' 0.5-99.5 percentiles cut 4-10 % off the aircraft's length)
    but still occupies cells."""
    if len(local) == 0:
        return None
    ijk = np.unique(np.floor(np.asarray(local, float) / cell).astype(np.int64), axis=0)
    x0 = int(ijk[:, 0].min())
    ok = np.bincount(ijk[:, 0] - x0) >= SLICE_MIN_CELLS
    start = int(np.floor(float(np.median(local[:, 0])) / cell)) - x0
    ends = []
    for step in (-1, 1):
        i = end = start
        gap = 0
        while 0 <= i + step < len(ok) and gap <= SLICE_GAP:
            i += step
            gap = 0 if ok[i] else gap + 1
            end = i if ok[i] else end
        ends.append(end)
    return (x0 + ends[0]) * cell, (x0 + ends[1] + 1) * cell
