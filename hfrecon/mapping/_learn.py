"""Numba kernels of the Hilbert map's learning and read-out: predictions for precomputed
features, the SGD step, and the splat of every anchor onto a grid. The features they use come
from `_kernels`; single-threaded, so results are bitwise reproducible."""

from __future__ import annotations

import numpy as np
from numba import njit

from hfrecon.mapping._kernels import _hash_all, _normalise, _quad_d, _readout, new_cache

# numba caches a kernel on its own file's stamp only; these kernels inline _kernels' code,
# so this file must change whenever _kernels.py does (tests/test_numba_stamps.py checks)
INLINED_SOURCES = {"_kernels.py": "a76be3d70c4ff5cb"}


@njit(cache=True, nogil=True)
def predict(idx, val, w, prior, band):
    """P(occupied) (`_readout`) for precomputed sparse features."""
    n, K = idx.shape
    out = np.empty(n, dtype=np.float64)
    for i in range(n):
        z = 0.0
        mass = 0.0
        for j in range(K):
            a = idx[i, j]
            if a < 0:
                break
            z += w[a] * val[i, j]
            mass += val[i, j]
        out[i] = _readout(z, mass, prior, band)
    return out


@njit(cache=True, nogil=True)
def sgd(idx, val, y, sw, orders, w, acc, grad, mark, lr, adagrad, lam, l1_ratio, minibatch):
    """SGD on the regularised logistic NLL over sparse features (seed 3.1, eqs. for J and w).

    Each minibatch sums the per-point NLL gradients at the current weights, adds the penalty's
    gradient for the touched weights (lazy regularisation), and steps w -= eta A g, with A the
    identity or AdaGrad's diag(1/sqrt(sum g^2)). The L1 share of an elastic net is applied as
    its proximal step (soft threshold). `orders` (epochs, n) gives the visiting order per epoch.
    `sw` (n,) scales each point's NLL gradient; empty = every weight 1 (no multiplication).
    """
    weighted = sw.size > 0
    n, K = idx.shape
    touched = np.empty(min(n, minibatch) * K, dtype=np.int64)
    l2 = lam * (1.0 - l1_ratio)
    l1 = lam * l1_ratio
    for e in range(orders.shape[0]):
        for b0 in range(0, n, minibatch):
            b1 = min(n, b0 + minibatch)
            nt = 0
            for ii in range(b0, b1):
                i = orders[e, ii]
                z = 0.0
                for j in range(K):
                    a = idx[i, j]
                    if a < 0:
                        break
                    z += w[a] * val[i, j]
                err = 1.0 / (1.0 + np.exp(-z)) - y[i]
                if weighted:
                    err *= sw[i]
                for j in range(K):
                    a = idx[i, j]
                    if a < 0:
                        break
                    if not mark[a]:
                        mark[a] = True
                        touched[nt] = a
                        nt += 1
                    grad[a] += err * val[i, j]
            _step(touched, nt, w, acc, grad, mark, lr, adagrad, l2, l1)


@njit(cache=True, nogil=True, inline="always")
def _step(touched, nt, w, acc, grad, mark, lr, adagrad, l2, l1):
    """One minibatch's step on the weights it touched (see `sgd`); clears their gradients."""
    for t in range(nt):
        a = touched[t]
        g = grad[a] + l2 * w[a]
        step = lr
        if adagrad:
            acc[a] += g * g
            step = lr / (np.sqrt(acc[a]) + 1e-8)
        wa = w[a] - step * g
        if l1 > 0.0:
            shrink = step * l1
            if wa > shrink:
                wa -= shrink
            elif wa < -shrink:
                wa += shrink
            else:
                wa = 0.0
        w[a] = wa
        grad[a] = 0.0
        mark[a] = False


@njit(cache=True, nogil=True)
def sgd_hash(X, s, M, cutoff2, norm, keys, vals, blocks, y, sw, orders, w, acc, grad, mark, lr,
             adagrad, lam, l1_ratio, minibatch):  # fmt: skip
    """`sgd` with each point's features computed when it is visited (the lattice hash, every
    anchor in reach: `features_hash` with K >= 27) instead of read from an (n, 27) table: the
    same values in the same order, so the same weights bit for bit, without writing and
    reading the table. For one epoch every point is visited once, so nothing is computed twice;
    the block cache misses as often as in data order (consecutive samples lie a block apart)."""
    weighted = sw.size > 0
    n = X.shape[0]
    touched = np.empty(min(n, minibatch) * 27, dtype=np.int64)
    top_v = np.empty(27, dtype=np.float64)
    top_i = np.empty(27, dtype=np.int32)
    ax = np.empty((3, 3, 3), dtype=np.float64)
    diag = M[0, 1] == 0.0 and M[0, 2] == 0.0 and M[1, 2] == 0.0
    cache = new_cache()
    l2 = lam * (1.0 - l1_ratio)
    l1 = lam * l1_ratio
    for e in range(orders.shape[0]):
        for b0 in range(0, n, minibatch):
            b1 = min(n, b0 + minibatch)
            nt = 0
            for ii in range(b0, b1):
                i = orders[e, ii]
                m = _hash_all(
                    X[i], s, M, diag, cutoff2, keys, vals, blocks, top_v, top_i, cache, ax
                )
                _normalise(top_v, m, norm)
                z = 0.0
                for j in range(m):
                    z += w[top_i[j]] * top_v[j]
                err = 1.0 / (1.0 + np.exp(-z)) - y[i]
                if weighted:
                    err *= sw[i]
                for j in range(m):
                    a = top_i[j]
                    if not mark[a]:
                        mark[a] = True
                        touched[nt] = a
                        nt += 1
                    grad[a] += err * top_v[j]
            _step(touched, nt, w, acc, grad, mark, lr, adagrad, l2, l1)


@njit(cache=True, nogil=True)
def splat_grid(anchor_cells, n, s, w, M, cutoff2, origin, res, shape, norm, prior, band):
    """P(occupied) on a regular grid by splatting each anchor's w k(x, t) onto the cells in reach.

    Equals the per-point query (up to summation order) when every anchor in reach contributes
    (k >= 27), and visits only cells near anchors, so unexplored space costs nothing.
    """
    num = np.zeros((shape[0], shape[1], shape[2]))
    den = np.zeros((shape[0], shape[1], shape[2]))
    cutoff = np.sqrt(cutoff2)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for a in range(n):
        for ax in range(3):
            c = (anchor_cells[a, ax] + 0.5) * s
            lo[ax] = max(0, np.int64(np.ceil((c - cutoff - origin[ax]) / res)) - 1)
            hi[ax] = min(shape[ax] - 1, np.int64(np.floor((c + cutoff - origin[ax]) / res)) + 1)
        for i in range(lo[0], hi[0] + 1):
            x0 = origin[0] + res * i
            for j in range(lo[1], hi[1] + 1):
                x1 = origin[1] + res * j
                for k in range(lo[2], hi[2] + 1):
                    x2 = origin[2] + res * k
                    q = _quad_d(
                        x0 - (anchor_cells[a, 0] + 0.5) * s,
                        x1 - (anchor_cells[a, 1] + 0.5) * s,
                        x2 - (anchor_cells[a, 2] + 0.5) * s,
                        M,
                        cutoff2,
                    )
                    if q >= 0.0:
                        kv = np.exp(-0.5 * q)
                        num[i, j, k] += w[a] * kv
                        den[i, j, k] += kv
    out = np.empty((shape[0], shape[1], shape[2]), dtype=np.float32)
    for i in range(shape[0]):
        for j in range(shape[1]):
            for k in range(shape[2]):
                z = num[i, j, k]
                mass = den[i, j, k]
                if norm == 1 and mass > 1.0:
                    z /= mass
                    mass = 1.0
                out[i, j, k] = _readout(z, mass, prior, band)
    return out


@njit(cache=True, nogil=True)
def along_rays(o, d, r, start, length, n, u):
    """Stratified points on [start, start + length] of each ray o + d / r * t: n[i] points on
    ray i, the k-th at t = start + (k + u) / n * length with u the next of `u` (ray by ray).
    The same float operations, in the same order, as numpy's elementwise expression in
    `HilbertMap._along` (one point a loop step instead of a dozen (total,) temporaries).
    Returns the points (total, 3) and each one's ray (total,)."""
    total = u.shape[0]
    pts = np.empty((total, 3), dtype=np.float64)
    ray = np.empty(total, dtype=np.int64)
    q = 0
    for i in range(n.shape[0]):
        for k in range(n[i]):
            t = start[i] + (k + u[q]) / n[i] * length[i]
            for a in range(3):
                pts[q, a] = o[a] + d[i, a] / r[i] * t
            ray[q] = i
            q += 1
    return pts, ray
