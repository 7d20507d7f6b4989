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
        flat = np.asarray(np.ravel_multi_index(tuple(ijk.T), self.padded), np.int64)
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
