"""Issue 18: the pass tally's cell look-ups (`counts.PassTally._region_passes`) as box slices.

`_region_passes` reads, at every cell of a sub-grid, the tally's cell holding the cell's centre
and the one holding its mirror image: `floor((centre @ R.T + t - lower) / res)` per point, the
general look-up (`counts._lookup`, ~0.15 s for 1.2 M cells). When the affine map (R, t) is
diagonal, each axis maps on its own, i -> floor(u_a(i)); here that is computed once per axis
(a few hundred values) with a bound on how far the per-point arithmetic can be from it, and
used only where every u_a(i) is farther than that bound from an integer: then the general
look-up's floor is the same integer at every cell (both values lie within the bound of the
exact one, and no integer lies between them). When, moreover, each axis maps to consecutive
cells (a step of +1 or -1: a translation or a lattice flip), the look-up is a pair of box
slices, and the sums are `out[box] += tally[slices]`: the same float64 additions, in the same
order, as the general path's gathers."""

from __future__ import annotations

import numpy as np

from hfrecon.types import GridSpec

_EPS = float(np.finfo(np.float64).eps)


def axis_boxes(
    sub: GridSpec, region: GridSpec, R: np.ndarray, t: np.ndarray
) -> tuple[tuple[slice, ...], tuple[slice, ...]] | None:
    """(dst, src): the cells `sub[dst]` whose point `centre @ R.T + t` lies in `region`, and the
    slices `region[src]` of the cells holding them, cell for cell (an empty dst when none
    does); None when the map is not such a box (not diagonal, not a step of +-1 on some axis,
    or some point too near a cell face to be sure of its floor: use `counts._lookup`)."""
    R = np.asarray(R, np.float64)[:3, :3]
    t = np.asarray(t, np.float64).reshape(3)
    res = float(region.resolution)
    n = np.asarray(sub.shape, np.int64)
    lower = np.asarray(region.lower, np.float64)
    c_lo = np.asarray(sub.origin, np.float64)
    c_hi = c_lo + res * (n - 1)
    cmax = np.maximum(np.abs(c_lo), np.abs(c_hi))  # |centre| per axis, over the sub-grid
    dst: list[slice] = []
    src: list[slice] = []
    for a in range(3):
        off = float(sum(abs(R[a, b]) * cmax[b] for b in range(3) if b != a))
        i = np.arange(int(n[a]))
        c = c_lo[a] + res * i  # `GridSpec.centres`'s values along axis a
        u = (R[a, a] * c + t[a] - lower[a]) / res
        # the general path's rounding (centres, a 3-term dot product, + t, - lower, / res) and
        # this one's: 16 ulps of every term's magnitude is far above either
        scale = (float(np.abs(R[a]) @ cmax) + abs(t[a]) + abs(lower[a])) / res
        bound = off / res + 16 * _EPS * (scale + float(np.abs(u).max(initial=0.0))) + 1e-12
        f = np.floor(u)
        if np.any(u - f <= 2 * bound) or np.any(f + 1 - u <= 2 * bound):
            return None
        idx = f.astype(np.int64)
        inside = np.flatnonzero((idx >= 0) & (idx < region.shape[a]))
        if len(inside) == 0:
            return (slice(0, 0),) * 3, (slice(0, 0),) * 3
        lo, hi = int(inside[0]), int(inside[-1]) + 1
        if hi - lo != len(inside):
            return None
        run = idx[lo:hi]
        step = 1 if len(run) == 1 else int(run[1] - run[0])
        if step not in (1, -1) or np.any(np.diff(run) != step):
            return None
        first, last = int(run[0]), int(run[-1])
        dst.append(slice(lo, hi))
        src.append(slice(first, last + 1) if step == 1 else slice(first, _stop_down(last), -1))
    return tuple(dst), tuple(src)


def _stop_down(last: int) -> int | None:
    """The stop of a slice stepping down to index `last` (None past index 0)."""
    return None if last == 0 else last - 1


def add_box(out: np.ndarray, tally: np.ndarray, box: tuple[tuple[slice, ...], tuple[slice, ...]]):
    """out[dst] += tally[src] (float64 += float32, as the general path's gathers add)."""
    out[box[0]] += tally[box[1]]
