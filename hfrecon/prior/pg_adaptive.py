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


def _d4(src: np.ndarray, blocks: np.ndarray, st, m) -> np.ndarray:
    """(B,) the largest, over a block's 8 corner nodes, of the sum over the axes (stride > 1) of
    |the lattice's 4th difference| along the axis there (5 nodes, shifted inwards at the ends):
    h^4 times the 4th derivative the cubic's error goes with."""
    corners = blocks[:, None, :] + np.stack(np.meshgrid(*[[0, 1]] * 3, indexing="ij"), -1).reshape(-1, 3)
    total = np.zeros(corners.shape[:2])
    for a in range(3):
        if st[a] == 1 or m[a] < 5:
            continue
        c = np.clip(corners[..., a], 2, m[a] - 3)
        pos = [np.broadcast_to(corners[..., b, None] * st[b], c.shape + (5,)) for b in range(3)]
        pos[a] = (c[..., None] + np.arange(-2, 3)) * st[a]
        v = src[tuple(pos)]
        total += np.abs(v[..., 0] - 4 * v[..., 1] + 6 * v[..., 2] - 4 * v[..., 3] + v[..., 4])
    return total.max(axis=1)


def _mark(shape, idx: np.ndarray) -> np.ndarray:
    out = np.zeros(shape, bool)
    out[tuple(idx.T)] = True
    return out


def refine_levels(
    evaluate: Callable[[np.ndarray], np.ndarray],
    to_p: Callable[[np.ndarray], np.ndarray],
    slope: Callable[[np.ndarray], np.ndarray],
    shape,
    *,
    stride,
    tol: float,
    focus: np.ndarray | None = None,
    gain: float = 1.0 / 16.0,
    screen: float | None = None,
    grow: bool = False,
    spread: float = np.inf,
    order: float = 4.0,
) -> tuple[np.ndarray, dict]:
    """(P_g (shape) float64, stats): the log-density on the lattice of `stride`, tricubic; then,
    in each block whose estimated error in P_g exceeds `tol`, on the next finer lattice
    (`level_strides`: the flow at its nodes in the block, the coarser interpolant's values at
    its nodes outside, which the block's cubics read with small weights), and so on down to the
    cells themselves (exact). A block's estimate: `gain` x the lattice's 4th differences at its
    corners (`_d4`) x the largest slope of P_g in it. Blocks holding a `focus` cell go down to
    the cells. Arguments as `refine`."""
    levels = level_strides(stride)
    shape = tuple(int(n) for n in shape)
    n = np.asarray(shape)
    m = [(k - 1) // s + 2 for k, s in zip(shape, levels[0], strict=True)]  # last node > n - 1
    padded = [(k - 1) * s + 1 for k, s in zip(m, levels[0], strict=True)]
    nodes = _Nodes(evaluate, padded)
    axes = [np.arange(k) * s for k, s in zip(m, levels[0], strict=True)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    lat = nodes.get(g.reshape(-1, 3)).reshape(m)
    mats = [cubic_weights(np.arange(p) / float(s), k) for p, s, k in zip(padded, levels[0], m)]
    cur = tricubic(lat, mats)  # (padded): the current log-density, nodes and cells
    nb = [-(-k // s) for k, s in zip(shape, levels[0], strict=True)]
    flagged = np.argwhere(np.ones(nb, bool))
    sl = _block_max(slope(cur[: shape[0], : shape[1], : shape[2]]), levels[0])
    est = gain * _d4(cur, flagged, levels[0], m) * sl[tuple(flagged.T)]
    forced = np.zeros(len(flagged), bool)
    if focus is not None:
        forced = (_block_max(np.asarray(focus, np.float64), levels[0]) > 0)[tuple(flagged.T)]
    est_max = float(est.max()) if len(est) else 0.0
    probes = 0
    if screen is None:
        hot = (est > tol) | forced
    else:  # the flow at the centres of the blocks the screen passes: the cubic's miss there
        grid_shape = tuple(nb)
        probed = np.zeros(grid_shape, bool)
        hot_grid = np.zeros(grid_shape, bool)
        if focus is not None:
            hot_grid[tuple(flagged[forced].T)] = True
        step = np.asarray(levels[0])

        def probe(blocks: np.ndarray) -> np.ndarray:
            c = np.minimum(blocks * step + step // 2, n - 1)
            probed[tuple(blocks.T)] = True
            return np.abs(to_p(cur[tuple(c.T)]) - to_p(nodes.get(c)))

        todo = flagged[(est > screen) & ~forced]
        while len(todo):
            probes += len(todo)
            miss = probe(todo)
            new = todo[miss > tol]
            hot_grid[tuple(new.T)] = True
            big = todo[miss > spread * tol]  # a miss this large rings into the neighbours
            hot_grid |= ndimage.binary_dilation(_mark(grid_shape, big), np.ones((3, 3, 3), bool))
            if not grow:
                break
            ring = ndimage.binary_dilation(np.zeros(grid_shape, bool) | _mark(grid_shape, new), np.ones((3, 3, 3), bool))
            todo = np.argwhere(ring & ~probed & ~hot_grid)
        hot = hot_grid[tuple(flagged.T)]
    flagged, forced = flagged[hot], forced[hot]
    counts, exact = [], 0
    for st, nxt in zip(levels[:-1], levels[1:], strict=False):
        counts.append(len(flagged))
        if not len(flagged):
            break
        r = np.asarray(st) // np.asarray(nxt)
        if max(nxt) == 1:  # the cells themselves
            off = np.stack(np.meshgrid(*[np.arange(v) for v in r], indexing="ij"), -1)
            cells = (flagged[:, None, :] * r + off.reshape(-1, 3)[None]).reshape(-1, 3)
            cells = cells[np.all(cells < n, axis=1)]
            cur[tuple(cells.T)] = nodes.get(cells)
            exact = len(cells)
            break
        # the finer lattice's nodes in the flagged blocks (their closed hulls): the flow
        hull = np.stack(np.meshgrid(*[np.arange(v + 1) for v in r], indexing="ij"), -1)
        real = ((flagged[:, None, :] * r + hull.reshape(-1, 3)[None]) * np.asarray(nxt)).reshape(-1, 3)
        nodes.get_flat(np.unique(np.ravel_multi_index(tuple(real.T), nodes.padded)))
        src = np.where(np.isnan(nodes.val), cur, nodes.val)
        off = np.stack(np.meshgrid(*[np.arange(v) for v in r], indexing="ij"), -1).reshape(-1, 3)
        sub = (flagged[:, None, :] * r + off[None]).reshape(-1, 3)
        sub_forced = np.repeat(forced, len(off))
        keep = np.all(sub * np.asarray(nxt) < n, axis=1)
        sub, sub_forced = sub[keep], sub_forced[keep]
        mn = [(p - 1) // s + 1 for p, s in zip(padded, nxt, strict=True)]
        vals = _block_cubic(src, sub, nxt, mn)
        old = _scatter(cur, sub, nxt, vals)
        if screen is None:
            src = np.where(np.isnan(nodes.val), cur, nodes.val)
            e = gain * _d4(src, sub, nxt, mn) * slope(vals).reshape(len(sub), -1).max(axis=1)
        else:  # the coarser interpolant's miss (measured) over the cubic's gain at r x the nodes
            r_min = float(min(v for v, s0 in zip(r, st, strict=True) if s0 > 1))
            d = np.where(np.isnan(old), 0.0, np.abs(vals - old)) * slope(vals) / r_min**order
            e = d.reshape(len(sub), -1).max(axis=1)
        est_max = max(est_max, float(e.max()))
        hot = (e > tol) | sub_forced
        flagged, forced = sub[hot], sub_forced[hot]
    stats = dict(
        cells=int(np.prod(shape)),
        evaluated=nodes.count,
        lattice=int(np.prod(m)),
        levels=[list(v) for v in levels],
        refined_blocks=counts,
        exact_cells=exact,
        probes=probes,
        est_max=est_max,
    )
    box = cur[: shape[0], : shape[1], : shape[2]]
    return to_p(box.reshape(-1)).reshape(shape), stats
