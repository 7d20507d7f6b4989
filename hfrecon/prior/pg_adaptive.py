"""P_g at cell resolution from a hierarchy of lattices (issue 18): the flow's log-density at every
`stride`-th cell per axis, tricubic (Lagrange, 4 nodes an axis) at every cell; in the blocks
where that is measured to be off, a finer lattice, and so on down to the cells themselves.

The log-density is smooth at the lattice's scale almost everywhere (the prior is blurry; a cubic
is far closer than trilinear interpolation of P_g, docs/dev-notes/issue-18-pg-band-13.md), but
not at thin parts (a fin: a few cells across), so one lattice is either too coarse there or too
fine elsewhere (issue-18-pg-14.md). The lattices (`level_strides`): every axis
with a stride > 2 goes to its largest divisor <= half of it, then all go to 1; (6, 6, 2) ->
(3, 3, 2) -> cells. Every lattice's nodes are nodes of the next, and the lattice covers the
grid with its last node past the last cell (evaluated where it lies, a little outside the box).

The check, a measurement: a block (stride^3 cells between nodes) is screened by the lattice's
own 4th differences at its corners (what a cubic's error goes with) times the slope of P_g
there; the flow is evaluated at the centre of each block the screen passes (a node of the
next lattice where that halves every axis; with (3, 3, 2) the point where the finer cubic's z
is checked, below), and a block whose cubic misses P_g there by more than `tol` goes to the next
lattice, with its 26 neighbours where the miss exceeds `spread` x `tol` (a cubic's miss rings
into the blocks whose stencils share its nodes). On a finer lattice the flow is evaluated at
its nodes in the flagged blocks only; the nodes its cubics read outside them take the coarser
cubic's values (small weights, and the coarser cubic is within `tol` there by the check). A
finer block goes on down where the coarser cubic's measured miss over it, divided by r^`order`
for r times the nodes an axis, or the finer cubic's own miss at the coarser block's probe,
exceeds `tol` in P_g (a cubic's gain is r^4 where it resolves the field, less where it does
not; the probe's miss covers an axis the finer lattice keeps). Blocks holding a `focus` cell
go down to the cells. The error against the dense grid is measured over every cell of the box
(`scripts/bench_pg_band.py --adaptive --dense`).

Axis-wise (`axes` > 0, issue-18-pg-15.md): a refined block's next lattice halves only the axes
whose 4th difference at its corners (the largest over them) is at least `axes` x the block's
largest, the others keep their stride (a fin thin in y: (6, 6, 2) -> (6, 3, 2), then (6, 1, 2),
not the cells); so blocks of one level may have different strides, each group refined alike.
`axes` 0 is the scheme above, bit for bit. `fine_tol` (default `tol`) is the finer lattices'
threshold, `tol` the first lattice's probes'.

The same inputs give the same grid: the evaluations run in a fixed order (sorted node indices),
and with a fixed-step solver a point's value does not depend on its batch."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage

from hfrecon.prior.pg_band import band_lattice, gather, verify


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


def level_strides(stride) -> list[tuple[int, int, int]]:
    """The lattices' strides, coarsest first, down to (1, 1, 1): every axis with a stride > 2
    goes to its largest divisor <= half of it (8 -> 4 -> 2, 6 -> 3), and where that would be 1
    (5, 3) or no axis is > 2 the next is the cells; so every lattice's nodes are nodes of the
    next. (6, 6, 2) -> (3, 3, 2) -> (1, 1, 1)."""
    v3 = [int(v) for v in np.broadcast_to(np.asarray(stride, np.int64), (3,))]
    if min(v3) < 1:
        raise ValueError(f"strides must be >= 1, got {stride}")
    out: list[tuple[int, int, int]] = [(v3[0], v3[1], v3[2])]
    while max(out[-1]) > 1:
        half = [max(d for d in range(1, v // 2 + 1) if v % d == 0) if v > 2 else v for v in out[-1]]
        done = max(out[-1]) <= 2 or any(h == 1 < v for h, v in zip(half, out[-1], strict=True))
        out.append((1, 1, 1) if done else (half[0], half[1], half[2]))
    return out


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


def _d4(src: np.ndarray, blocks: np.ndarray, st, m, only: int | None = None) -> np.ndarray:
    """(B,) the largest, over a block's 8 corner nodes, of the sum over the axes (stride > 1) of
    |the lattice's 4th difference| along the axis there (5 nodes, shifted inwards at the ends):
    h^4 times the 4th derivative the cubic's error goes with."""
    corners = blocks[:, None, :] + np.stack(np.meshgrid(*[[0, 1]] * 3, indexing="ij"), -1).reshape(
        -1, 3
    )
    total = np.zeros(corners.shape[:2])
    for a in range(3) if only is None else (only,):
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


def _hull(blocks: np.ndarray, r: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(N,) the nodes of the lattice `step` in the closed blocks (r nodes an axis a block), as
    cell coordinates (N, 3)."""
    g = np.stack(np.meshgrid(*[np.arange(v + 1) for v in r], indexing="ij"), -1).reshape(-1, 3)
    return ((blocks[:, None, :] * r + g[None]) * step).reshape(-1, 3)


def refine(
    evaluate: Callable[[np.ndarray], np.ndarray],
    to_p: Callable[[np.ndarray], np.ndarray],
    slope: Callable[[np.ndarray], np.ndarray],
    shape,
    *,
    stride,
    tol: float,
    screen: float,
    spread: float,
    order: float,
    axes: float = 0.0,
    fine_tol: float | None = None,
    focus: np.ndarray | None = None,
    band: np.ndarray | None = None,
    check: tuple[list, float] | None = None,
) -> tuple[np.ndarray, dict]:
    """(P_g (shape) float64, stats), the module's scheme. `evaluate(ijk (M, 3) int) ->
    log-density (M,)` at integer cell coordinates (possibly past the last cell), `to_p(logp) ->
    P_g`, `slope(logp) -> dP_g / dlogp`; `stride` one int or one an axis; `tol` (P_g) the
    probes' and the finer lattices' threshold, `screen` the 4th-difference screen's (P_g, 1/16
    of the differences times the slope), `spread` and `order` as in the module's text; `band`
    (shape) bool: only its cells need P_g at cell resolution (`band_lattice`); `check` (block
    strides a level, tol in P_g) with a `band`: the a-posteriori check after (`pg_band.verify`)."""
    levels = level_strides(stride)
    shape = tuple(int(v) for v in shape)
    n = np.asarray(shape)
    s0 = np.asarray(levels[0])
    m = [(k - 1) // s + 2 for k, s in zip(shape, levels[0], strict=True)]  # last node > n - 1
    padded = [(k - 1) * s + 1 for k, s in zip(m, levels[0], strict=True)]
    nodes = _Nodes(evaluate, padded)
    nb = tuple(-(-k // s) for k, s in zip(shape, levels[0], strict=True))
    inb = None if band is None else _block_max(np.asarray(band, np.float64), levels[0]) > 0
    if inb is None:
        ax = [np.arange(k) * s for k, s in zip(m, levels[0], strict=True)]
        lat = nodes.get(np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3)).reshape(m)
    else:
        lat = band_lattice(nodes.get, m, levels[0], inb)
    lattice = nodes.count
    mats = [
        cubic_weights(np.arange(p) / float(s), k)
        for p, s, k in zip(padded, levels[0], m, strict=True)
    ]
    cur = tricubic(lat, mats)  # (padded): the current log-density at every node and cell
    box = (slice(shape[0]), slice(shape[1]), slice(shape[2]))
    blocks = np.argwhere(np.ones(nb, bool))
    est = _d4(cur, blocks, levels[0], m) / 16.0 * _block_max(slope(cur[box]), levels[0]).ravel()
    forced = np.zeros(nb, bool)
    if focus is not None:
        forced = _block_max(np.asarray(focus, np.float64), levels[0]) > 0
    todo = blocks[(est > screen) & ~forced.ravel() & (True if inb is None else inb.ravel())]
    c = np.minimum(todo * s0 + s0 // 2, n - 1)  # the blocks' centres
    miss = np.abs(to_p(cur[tuple(c.T)]) - to_p(nodes.get(c))) if len(c) else np.zeros(0)
    hot = forced | _mark(nb, todo[miss > tol])
    ring = ndimage.binary_dilation(_mark(nb, todo[miss > spread * tol]), np.ones((3, 3, 3), bool))
    hot |= np.asarray(ring, bool)
    if inb is not None:
        hot &= inb | forced
    flagged = np.argwhere(hot)
    counts, exact = _descend(
        nodes,
        cur,
        flagged,
        forced[tuple(flagged.T)],
        levels[0],
        padded,
        shape,
        to_p,
        slope,
        tol=tol if fine_tol is None else fine_tol,
        order=order,
        axes=axes,
        band=band,
    )
    probes = len(c)
    checked = {}
    if check is not None and band is not None:  # the a-posteriori check (pg_band.verify)
        checked = verify(nodes, cur, np.asarray(band, bool), to_p, levels=check[0], tol=check[1])
    stats = dict(
        cells=int(np.prod(shape)),
        evaluated=nodes.count,
        lattice=int(np.prod(m)) if inb is None else lattice,
        probes=probes,
        levels=[list(v) for v in levels],
        refined_blocks=counts,
        exact_cells=exact,
        band_blocks=int(np.prod(nb)) if inb is None else int(inb.sum()),
        **checked,
    )
    return to_p(cur[box].reshape(-1)).reshape(shape), stats


def _next_stride(st) -> tuple[int, int, int]:
    """The lattice after `st` in `level_strides` (every axis at once)."""
    nxt = level_strides(st)[1]
    return (nxt[0], nxt[1], nxt[2])


def _split(src: np.ndarray, blocks: np.ndarray, st, m, axes: float) -> np.ndarray:
    """(B, 3) bool: the axes a block's next lattice refines. `axes` 0: every axis `level_strides`
    refines; else only those whose 4th difference (the largest over the block's corners) is at
    least `axes` x the block's largest of those (the axis across a thin part)."""
    full = np.asarray(_next_stride(st)) < np.asarray(st)
    out = np.broadcast_to(full, blocks.shape).copy()
    if axes <= 0.0 or not len(blocks):
        return out
    d = np.where(out, np.stack([_d4(src, blocks, st, m, only=a) for a in range(3)], axis=1), 0.0)
    return out & (d >= axes * d.max(axis=1, keepdims=True))


def _descend(
    nodes, cur, flagged, forced_set, st0, padded, shape, to_p, slope, *, tol, order, axes, band
):
    """Refine the flagged blocks of the lattice `st0` down the lattices (module text); `cur`
    (padded) is updated in place. Returns (flagged blocks a level, exact cells)."""
    n = np.asarray(shape)
    groups = {tuple(st0): (flagged, forced_set)}
    counts, exact = [], 0
    while groups:
        counts.append(sum(len(f) for f, _ in groups.values()))
        new: dict[tuple, list] = {}
        for st, (fl, fs) in sorted(groups.items(), reverse=True):
            src = np.where(np.isnan(nodes.val), cur, nodes.val)  # elsewhere: the coarser cubic
            m = [(p - 1) // s + 1 for p, s in zip(padded, st, strict=True)]
            split = _split(src, fl, st, m, axes)
            split[fs] = np.asarray(_next_stride(st)) < np.asarray(st)
            full = np.asarray(_next_stride(st))
            for key in sorted({tuple(r) for r in split.tolist()}, reverse=True):
                sel = np.all(split == np.asarray(key), axis=1)
                nxt = np.where(np.asarray(key), full, np.asarray(st))
                sub, sub_fs, down = _step(
                    nodes, cur, fl[sel], fs[sel], st, nxt, padded, n, to_p, slope, tol, order, band
                )
                if max(nxt) == 1:
                    exact += len(sub)
                    continue
                t = (int(nxt[0]), int(nxt[1]), int(nxt[2]))
                new.setdefault(t, []).append((sub[down], sub_fs[down]))
        groups = {
            k: (np.concatenate([a for a, _ in v]), np.concatenate([b for _, b in v]))
            for k, v in new.items()
            if sum(len(a) for a, _ in v)
        }
    return counts, exact


def _step(nodes, cur, flagged, forced_set, st, nxt, padded, n, to_p, slope, tol, order, band):
    """One lattice down: the sub-blocks (stride `nxt`) of the `flagged` blocks (stride `st`),
    their cubic written into `cur`; returns (sub-blocks, their forced flags, which go on). With
    a `band`, only the sub-blocks meeting it (or forced), their nodes from their own hulls."""
    r = np.asarray(st) // np.asarray(nxt)
    off = np.stack(np.meshgrid(*[np.arange(v) for v in r], indexing="ij"), -1).reshape(-1, 3)
    sub = (flagged[:, None, :] * r + off[None]).reshape(-1, 3)
    sub_forced = np.repeat(forced_set, len(off))
    keep = np.all(sub * np.asarray(nxt) < n, axis=1)  # blocks holding a cell of the box
    if band is not None:
        meets = _block_max(np.asarray(band, np.float64), nxt) > 0
        keep[keep] &= meets[tuple(sub[keep].T)] | sub_forced[keep]
    sub, sub_forced = sub[keep], sub_forced[keep]
    parent = np.repeat(np.arange(len(flagged)), len(off))[keep]
    if max(nxt) == 1:  # the cells themselves
        cur[tuple(sub.T)] = nodes.get(sub)
        return sub, sub_forced, np.zeros(len(sub), bool)
    if band is None:
        hull = _hull(flagged, r, np.asarray(nxt))
    else:
        hull = _hull(sub, np.ones(3, np.int64), np.asarray(nxt))
    nodes.get_flat(np.unique(np.ravel_multi_index(tuple(hull.T), nodes.padded)))
    src = np.where(np.isnan(nodes.val), cur, nodes.val)  # outside the blocks: the coarser cubic
    mn = [(p - 1) // s + 1 for p, s in zip(padded, nxt, strict=True)]
    vals = _block_cubic(src, sub, nxt, mn)
    old = _scatter(cur, sub, nxt, vals)
    d = np.where(np.isnan(old), 0.0, np.abs(vals - old)) * slope(vals)
    if band is not None:  # the band's cells only
        d = np.where(gather(band, sub, nxt), d, 0.0)
    e = d.reshape(len(sub), -1).max(axis=1) / float(min(v for v in r if v > 1)) ** order
    # and the finer cubic's own miss at the coarser block's probe, where that is not a node
    # of it (an axis the finer lattice keeps, z in (6, 6, 2) -> (3, 3, 2)): measured
    c = np.minimum(flagged * np.asarray(st) + np.asarray(st) // 2, n - 1)
    flow = nodes.val[tuple(c.T)]
    pm = np.where(np.isnan(flow), 0.0, np.abs(to_p(cur[tuple(c.T)]) - to_p(flow)))
    e = np.maximum(e, pm[parent])
    return sub, sub_forced, (e > tol) | sub_forced
