"""P_g at cell resolution from a lattice (issue 18): the flow's log-density at every `stride`-th
cell per axis, tricubic (Lagrange, 4 nodes an axis) at every cell, and the flow itself at the
cells of the blocks where that interpolation is measured to be off.

The log-density is smooth at the lattice's scale (the prior is blurry; its fourth differences at
0.1 m are ~1e-4 nats inside an aircraft), so a cubic is far closer than trilinear interpolation
of P_g (40x on a 3.3 m cube of f18-port-near's interior at stride 2, docs/dev-notes/
issue-18-pg-band-13.md); the edges use one-sided stencils (no node outside the lattice), and a
lattice node past the grid's last cell is evaluated where it lies (a little outside the box).

The check: the lattice of stride 2 x `stride` is part of the lattice, and the cubic from it
predicts the other nodes; its miss there, e, is measured with the flow's own values. A cubic's
error scales with the fourth power of the spacing, so the stride's error near a node is about
e / 16; every block (a cube of stride^3 cells between lattice nodes) whose corners (and their
neighbours) hold an estimate, in P_g, above `tol` is evaluated whole at cell resolution, as are
the blocks that hold a `focus` cell. The estimate is a measurement, not a bound, so the error
against the dense grid is measured over the whole box (`scripts/bench_pg_band.py --adaptive`).

The same inputs give the same grid: the evaluations run in a fixed order (sorted lattice
indices), and with a fixed-step solver a point's value does not depend on its batch."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage


class _Nodes:
    """Values at integer points of a padded grid, each evaluated once, in sorted order."""

    def __init__(self, evaluate: Callable[[np.ndarray], np.ndarray], padded) -> None:
        self.evaluate, self.padded = evaluate, tuple(int(n) for n in padded)
        self.val = np.full(self.padded, np.nan)
        self.count = 0

    def get(self, ijk: np.ndarray) -> np.ndarray:
        return self.get_flat(np.asarray(np.ravel_multi_index(tuple(ijk.T), self.padded), np.int64))

    def get_flat(self, flat: np.ndarray) -> np.ndarray:
        need = np.unique(flat[np.isnan(self.val.flat[flat])])
        if len(need):
            pts = np.stack(np.unravel_index(need, self.padded), axis=1)
            self.val.flat[need] = np.asarray(self.evaluate(pts), np.float64)
            self.count += len(need)
        return self.val.flat[flat]


def cubic_weights(t: np.ndarray, m: int) -> np.ndarray:
    """(len(t), m): Lagrange weights at positions t (in node units, 0..m-1) from the 4 nearest
    nodes (one-sided at the ends; all m nodes when m < 4): W @ values interpolates."""
    t = np.asarray(t, np.float64)
    k = min(4, m)
    base = np.clip(np.floor(t).astype(np.int64) - (k - 1) // 2, 0, m - k)
    w = np.zeros((len(t), m))
    for a in range(k):
        wa = np.ones(len(t))
        for b in range(k):
            if b != a:
                wa *= (t - (base + b)) / float(a - b)
        w[np.arange(len(t)), base + a] += wa
    return w


def tricubic(lattice: np.ndarray, mats: list[np.ndarray]) -> np.ndarray:
    """The separable interpolation: lattice (m0, m1, m2) -> (n0, n1, n2) with W_a (n_a, m_a)."""
    out = np.tensordot(mats[0], lattice, axes=(1, 0))
    out = np.tensordot(mats[1], out, axes=(1, 1)).transpose(1, 0, 2)
    return np.tensordot(out, mats[2], axes=(2, 1))


def axis_miss(lattice: np.ndarray, axis: int) -> np.ndarray:
    """|the cubic along `axis` from its even nodes - the value| at every node (0 at the even
    nodes; 0 everywhere when the axis has fewer than 5 nodes: no coarser cubic to test)."""
    m = lattice.shape[axis]
    if m < 5:
        return np.zeros(lattice.shape)
    even = np.take(lattice, np.arange(0, m, 2), axis=axis)
    w = cubic_weights(np.arange(m) / 2.0, even.shape[axis])
    pred = np.moveaxis(np.tensordot(w, np.moveaxis(even, axis, 0), axes=(1, 0)), 0, axis)
    return np.abs(pred - lattice)


def block_estimate(lattice: np.ndarray, strides, slope, *, reach: int = 3) -> np.ndarray:
    """(blocks an axis): the estimated error in P_g of the cubic inside each block: near each
    node the coarser lattice's miss along the worst axis / 16 (a cubic's error goes with the
    spacing's fourth power) times the slope of P_g there, the worst over the `reach`^3 nodes
    around, and a block takes the worst of its eight corners."""
    m = lattice.shape
    zero = np.zeros(m)
    miss = np.max([axis_miss(lattice, a) if strides[a] > 1 else zero for a in range(3)], axis=0)
    est = miss / 16.0 * slope(lattice)
    if reach > 1:
        est = ndimage.maximum_filter(est, size=reach, mode="nearest")
    est = ndimage.maximum_filter(est, size=2, mode="nearest", origin=-1)
    return est[tuple(slice(max(k - 1, 1)) for k in m)]


def refine(
    evaluate: Callable[[np.ndarray], np.ndarray],
    to_p: Callable[[np.ndarray], np.ndarray],
    slope: Callable[[np.ndarray], np.ndarray],
    shape,
    *,
    stride,
    tol: float,
    focus: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """(P_g (shape) float64, stats). `evaluate(ijk (M, 3) int) -> log-density (M,)` at integer
    cell coordinates (possibly past the last cell), `to_p(logp) -> P_g`, `slope(logp) -> dP_g /
    dlogp` (to put the log-density's miss in P_g); `stride` one int or one an axis."""
    st = [int(v) for v in np.broadcast_to(np.asarray(stride, np.int64), (3,))]
    if min(st) < 1:
        raise ValueError(f"strides must be >= 1, got {stride}")
    shape = tuple(int(n) for n in shape)
    m = [-(-(n - 1) // s) + 1 for n, s in zip(shape, st, strict=True)]  # nodes an axis, last >= n-1
    nodes = _Nodes(evaluate, [(k - 1) * s + 1 for k, s in zip(m, st, strict=True)])
    axes = [np.arange(k) * s for k, s in zip(m, st, strict=True)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    lat = nodes.get(g.reshape(-1, 3)).reshape(m)
    mats = [cubic_weights(np.arange(n) / float(s), k) for n, s, k in zip(shape, st, m, strict=True)]
    p = to_p(tricubic(lat, mats).reshape(-1)).reshape(shape)
    nb = [max(k - 1, 1) for k in m]  # blocks an axis
    est = block_estimate(lat, st, slope)
    bad = est > tol
    if focus is not None:
        f = np.asarray(focus, bool)
        pad = [(0, max(b * s - n, 0)) for b, s, n in zip(nb, st, shape, strict=True)]
        f = np.pad(f, pad)[tuple(slice(b * s) for b, s in zip(nb, st, strict=True))]
        bad |= f.reshape(nb[0], st[0], nb[1], st[1], nb[2], st[2]).any(axis=(1, 3, 5))
    blocks = np.argwhere(bad)
    off = np.stack(np.meshgrid(*[np.arange(s) for s in st], indexing="ij"), -1).reshape(-1, 3)
    cells = (blocks[:, None, :] * np.asarray(st) + off[None]).reshape(-1, 3)
    cells = cells[np.all(cells < np.asarray(shape), axis=1)]
    if len(cells):
        p[tuple(cells.T)] = to_p(nodes.get(cells))
    stats = dict(
        cells=int(np.prod(shape)),
        evaluated=nodes.count,
        lattice=int(np.prod(m)),
        blocks=int(np.prod(nb)),
        refined_blocks=len(blocks),
        exact_cells=len(cells),
        est_max=float(est.max()) if est.size else 0.0,
    )
    return p, stats


# ---- the hierarchy: a lattice refined to finer lattices where the coarser one misses -----------


def level_strides(stride) -> list[tuple[int, int, int]]:
    """The lattices' strides, coarsest first, down to (1, 1, 1): each axis's next stride is its
    largest divisor <= half of it (8 -> 4 -> 2 -> 1, 6 -> 3 -> 1, 5 -> 1), so every lattice's
    nodes are nodes of the next one."""
    st = [int(v) for v in np.broadcast_to(np.asarray(stride, np.int64), (3,))]
    if min(st) < 1:
        raise ValueError(f"strides must be >= 1, got {stride}")
    out = [tuple(st)]
    while max(out[-1]) > 1:
        nxt = [max([d for d in range(1, s // 2 + 1) if s % d == 0], default=1) for s in out[-1]]
        out.append(tuple(nxt))
    return out  # type: ignore[return-value]


def _lagrange4(u: np.ndarray, k: int) -> np.ndarray:
    """(..., k): Lagrange weights at offsets u from nodes 0..k-1."""
    w = np.ones(u.shape + (k,))
    for a in range(k):
        for b in range(k):
            if b != a:
                w[..., a] *= (u - b) / float(a - b)
    return w


def _block_cubic(cache: np.ndarray, blocks: np.ndarray, st, m) -> np.ndarray:
    """(B, s0, s1, s2) log-density at the cells of `blocks` (B, 3) of the lattice of strides `st`
    (m nodes an axis), from its 4^3 nodes around each block (one-sided at the ends), read from
    `cache` (padded, at cell coordinates; they must be evaluated)."""
    ws, idx = [], []
    for a in range(3):
        k = min(4, m[a])
        base = np.clip(blocks[:, a] - (k - 1) // 2, 0, m[a] - k)
        u = (blocks[:, a] - base)[:, None] + np.arange(st[a])[None, :] / float(st[a])
        ws.append(_lagrange4(u, k))  # (B, s, k)
        idx.append((base[:, None] + np.arange(k)[None, :]) * st[a])  # (B, k) cells
    v = cache[idx[0][:, :, None, None], idx[1][:, None, :, None], idx[2][:, None, None, :]]
    v = np.einsum("nkc,nabc->nabk", ws[2], v)
    v = np.einsum("njb,nabk->najk", ws[1], v)
    return np.einsum("nia,najk->nijk", ws[0], v)


def _stencil_nodes(blocks: np.ndarray, st, m, padded) -> np.ndarray:
    """(N,) the distinct lattice nodes the blocks' cubics read, as flat indices of `padded`."""
    flat = np.zeros((len(blocks), 1, 1, 1), np.int64)
    for a in range(3):
        k = min(4, m[a])
        base = np.clip(blocks[:, a] - (k - 1) // 2, 0, m[a] - k)
        pos = (base[:, None] + np.arange(k)[None, :]) * st[a]
        flat = flat * int(padded[a]) + np.expand_dims(pos, tuple(d for d in (1, 2, 3) if d != a + 1))
    return np.unique(flat)


def _scatter(grid: np.ndarray, blocks: np.ndarray, st, vals: np.ndarray) -> np.ndarray:
    """Write (B, s0, s1, s2) block values into `grid` (cells past its end dropped); returns the
    old values at the same cells, (B, s0, s1, s2), NaN past the end."""
    n = grid.shape
    off = [np.arange(s) for s in st]
    c = [blocks[:, a][:, None] * st[a] + off[a][None, :] for a in range(3)]  # (B, s)
    ci = np.broadcast_arrays(c[0][:, :, None, None], c[1][:, None, :, None], c[2][:, None, None, :])
    inside = (ci[0] < n[0]) & (ci[1] < n[1]) & (ci[2] < n[2])
    old = np.full(vals.shape, np.nan)
    sel = tuple(x[inside] for x in ci)
    old[inside] = grid[sel]
    grid[sel] = vals[inside]
    return old


def _block_max(cell_est: np.ndarray, st) -> np.ndarray:
    """(blocks an axis): the max of a (shape) field over each block of `st` cells."""
    nb = [-(-n // s) for n, s in zip(cell_est.shape, st, strict=True)]
    pad = [(0, b * s - n) for b, s, n in zip(nb, st, cell_est.shape, strict=True)]
    f = np.pad(cell_est, pad, constant_values=0.0)
    return f.reshape(nb[0], st[0], nb[1], st[1], nb[2], st[2]).max(axis=(1, 3, 5))


def refine_levels(
    evaluate: Callable[[np.ndarray], np.ndarray],
    to_p: Callable[[np.ndarray], np.ndarray],
    slope: Callable[[np.ndarray], np.ndarray],
    shape,
    *,
    stride,
    tol: float,
    focus: np.ndarray | None = None,
    order: float = 4.0,
    reach: int = 1,
) -> tuple[np.ndarray, dict]:
    """(P_g (shape) float64, stats): the log-density on the lattice of `stride`, tricubic, then,
    in each block where the estimated error in P_g exceeds `tol`, on the next finer lattice
    (`level_strides`), and so on down to the cells themselves (exact). A lattice's error in a
    block is estimated from the next coarser one: their interpolants' largest difference over
    the block's cells (the coarser one's error, measured with the finer one's nodes) over the
    cubic's gain from the finer spacing (r^4 for r times the nodes an axis), times the slope of
    P_g there; for the first lattice the coarser one is its own nodes at twice the stride.
    Blocks holding a `focus` cell go down to the cells. Arguments as `refine`."""
    levels = level_strides(stride)
    shape = tuple(int(n) for n in shape)

    def nodes_an_axis(st):
        return [-(-(n - 1) // s) + 1 for n, s in zip(shape, st, strict=True)]

    m = nodes_an_axis(levels[0])
    nodes = _Nodes(evaluate, [(k - 1) * s + 1 for k, s in zip(m, levels[0], strict=True)])
    axes = [np.arange(k) * s for k, s in zip(m, levels[0], strict=True)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    lat = nodes.get(g.reshape(-1, 3)).reshape(m)
    mats = [cubic_weights(np.arange(n) / float(s), k) for n, s, k in zip(shape, levels[0], m)]
    cur = tricubic(lat, mats)
    # the first lattice's check: its nodes at twice the stride (where it is > 1 and >= 5 nodes)
    sel, cmats = [], []
    for n, s, k in zip(shape, levels[0], m, strict=True):
        two = s > 1 and k >= 5
        sel.append(np.arange(0, k, 2) if two else np.arange(k))
        cmats.append(cubic_weights(np.arange(n) / float(2 * s if two else s), len(sel[-1])))
    coarse = tricubic(lat[np.ix_(*sel)], cmats)
    cell_est = np.abs(cur - coarse) / 2.0**order * slope(cur)
    est = _block_max(cell_est, levels[0])
    if reach > 1:
        est = ndimage.maximum_filter(est, size=reach, mode="nearest")
    forced = np.zeros(est.shape, bool)
    if focus is not None:
        forced = _block_max(np.asarray(focus, np.float64), levels[0]) > 0
    flagged = np.argwhere((est > tol) | forced)
    forced_set = forced[tuple(flagged.T)]
    counts, est_max = [], float(est.max()) if est.size else 0.0
    exact = 0
    for st, nxt in zip(levels[:-1], levels[1:], strict=False):
        counts.append(len(flagged))
        if not len(flagged):
            break
        r = np.asarray(st) // np.asarray(nxt)
        nb = np.asarray([-(-n // s) for n, s in zip(shape, nxt, strict=True)])
        off = np.stack(np.meshgrid(*[np.arange(v) for v in r], indexing="ij"), -1).reshape(-1, 3)
        sub = (flagged[:, None, :] * r + off[None]).reshape(-1, 3)
        sub_forced = np.repeat(forced_set, len(off))
        keep = np.all(sub < nb, axis=1)
        sub, sub_forced = sub[keep], sub_forced[keep]
        if max(nxt) == 1:  # the cells themselves
            cur[tuple(sub.T)] = nodes.get(sub)
            exact = len(sub)
            break
        mn = nodes_an_axis(nxt)
        nodes.get_flat(_stencil_nodes(sub, nxt, mn, nodes.padded))
        vals = _block_cubic(nodes.val, sub, nxt, mn)
        old = _scatter(cur, sub, nxt, vals)
        gain = float(min(v for v, s in zip(r, st, strict=True) if s > 1)) ** order
        e = np.abs(vals - old) / gain * slope(vals)
        e = np.nanmax(np.where(np.isnan(old), 0.0, e).reshape(len(sub), -1), axis=1)
        if reach > 1:
            grid = np.zeros(tuple(nb))
            grid[tuple(sub.T)] = e
            e = ndimage.maximum_filter(grid, size=reach, mode="nearest")[tuple(sub.T)]
        est_max = max(est_max, float(e.max()))
        hot = (e > tol) | sub_forced
        flagged, forced_set = sub[hot], sub_forced[hot]
    stats = dict(
        cells=int(np.prod(shape)),
        evaluated=nodes.count,
        lattice=int(np.prod(m)),
        levels=[list(s) for s in levels],
        refined_blocks=counts,
        exact_cells=exact,
        est_max=est_max,
    )
    return to_p(cur.reshape(-1)).reshape(shape), stats
