"""The Hilbert map's Bayesian optimiser (`hilbert.optimiser = "bayes"`, issue 16): an online
diagonal-Laplace logistic regression over the same sparse RBF features as the SGD (`_learn`).

Each weight w_a has a Gaussian posterior N(mu_a, 1 / lambda_a); a new anchor starts at
N(anchor_prior, 1 / bayes_prior). A minibatch B of the frame's dataset (the SGD's order and size)
takes one Newton step of its NLL plus the Gaussian of what came before, at the current means:

    g_a = sum_{i in B} sw_i (s_i - y_i) phi_ia,           s_i = sigmoid(mu . phi_i)
    h_a = sum_{i in B} sw_i s_i (1 - s_i) phi_ia m_i,     m_i = sum_b phi_ib
    lambda_a <- lambda_a + h_a,   mu_a <- mu_a - g_a / lambda_a

h_a is the row sum of the minibatch's Hessian H = sum_i s_i (1 - s_i) phi_i phi_i^T (all its
entries are >= 0), so diag(h) >= H: a diagonal majorant (Gershgorin). A pure diagonal (h_a =
sum s (1 - s) phi_ia^2) would let the ~27 overlapping weights of a point each take the full step
and over-count its evidence ~m-fold; the row sum shares it among them, so a step never
overshoots the minibatch's quadratic model. The precision counts the evidence: an anchor's step
is 1 / (its evidence so far), so a few noise hits next to free samples move it less and less,
and many consistent hits make it confident; the map does not saturate to the last frames as a
constant learning rate does. Deterministic and single-threaded, like the SGD.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from hfrecon.errors import InputError
from hfrecon.mapping._bayes_fused import bayes_fused
from hfrecon.mapping._kernels import (
    BLOCK_BITS,
    _block_key,
    _find_block,
    _kernel,
    _local,
    _normalise,
    _quad_d,
    _readout,
)
from hfrecon.mapping._scan import features_bits

if TYPE_CHECKING:
    from hfrecon.mapping.anchors import AnchorStore
    from hfrecon.types import GridSpec

Map = Any  # a HilbertMap: not imported, hilbert.py imports this module (no import cycle)

# numba caches a kernel on its own file's stamp only; these kernels inline _kernels' code,
# so this file must change whenever _kernels.py does (tests/test_numba_stamps.py checks)
INLINED_SOURCES = {"_kernels.py": "a76be3d70c4ff5cb", "_scan.py": "42e1fe6dee6eaba7",
                   "_bayes_fused.py": "157275a26433375d"}  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def _visit(z, mass, yi, swi, weighted):
    """(gradient factor, curvature factor) of one point at logit z with kernel mass m."""
    s = 1.0 / (1.0 + np.exp(-z))
    err = s - yi
    cur = s * (1.0 - s) * mass
    if weighted:
        err *= swi
        cur *= swi
    return err, cur


@njit(cache=True, nogil=True, inline="always")
def _newton(touched, nt, mu, prec, grad, curv, mark):
    """One minibatch's diagonal Newton step on the weights it touched; clears their sums."""
    for t in range(nt):
        a = touched[t]
        prec[a] += curv[a]
        mu[a] -= grad[a] / prec[a]
        grad[a] = 0.0
        curv[a] = 0.0
        mark[a] = False


@njit(cache=True, nogil=True)
def bayes(idx, val, y, sw, orders, mu, prec, grad, curv, mark, minibatch):
    """The module's update over precomputed sparse features (idx, val) (n, K)."""
    weighted = sw.size > 0
    n, K = idx.shape
    touched = np.empty(min(n, minibatch) * K, dtype=np.int64)
    for e in range(orders.shape[0]):
        for b0 in range(0, n, minibatch):
            b1 = min(n, b0 + minibatch)
            nt = 0
            for ii in range(b0, b1):
                i = orders[e, ii]
                z = 0.0
                mass = 0.0
                for j in range(K):
                    a = idx[i, j]
                    if a < 0:
                        break
                    z += mu[a] * val[i, j]
                    mass += val[i, j]
                err, cur = _visit(z, mass, y[i], sw[i] if weighted else 1.0, weighted)
                for j in range(K):
                    a = idx[i, j]
                    if a < 0:
                        break
                    if not mark[a]:
                        mark[a] = True
                        touched[nt] = a
                        nt += 1
                    grad[a] += err * val[i, j]
                    curv[a] += cur * val[i, j]
            _newton(touched, nt, mu, prec, grad, curv, mark)


@njit(cache=True, nogil=True, inline="always")
def _features(x, s, M, diagonal, cutoff2, keys, vals, blocks, out_v, out_i, found, ax, done):
    """`_kernels._hash_all` (every anchor in reach, in its scan order, with its values) with a
    diagonal L's nine axis factors exp(-M_aa d^2 / 2) computed when an anchor first needs
    them (`done`), not all nine up front: most free samples have a few anchors in reach. The
    blocks of the 27 cells are looked up when a cell in reach first needs one (`found` (8,),
    -2: not yet), the point's own block first, not all eight of `_fill_cache` (the minibatch's
    shuffled points share no block with the point before: ~2 of 8 look-ups are needed).
    The same expressions and the same anchors in the same order, so the same bits."""
    cx0 = np.int64(np.floor(x[0] / s))
    cy0 = np.int64(np.floor(x[1] / s))
    cz0 = np.int64(np.floor(x[2] / s))
    bx = (cx0 - 1) >> BLOCK_BITS
    by = (cy0 - 1) >> BLOCK_BITS
    bz = (cz0 - 1) >> BLOCK_BITS
    for q in range(8):
        found[q] = -2
    q = 4 * ((cx0 >> BLOCK_BITS) - bx) + 2 * ((cy0 >> BLOCK_BITS) - by) + (cz0 >> BLOCK_BITS) - bz
    found[q] = _find_block(keys, vals, _block_key(cx0, cy0, cz0))
    m = 0
    for a in range(3):  # `_axes` without the factors
        d = x[0] - (cx0 + (a - 1) + 0.5) * s
        ax[0, 0, a], ax[1, 0, a] = d, d * d
        d = x[1] - (cy0 + (a - 1) + 0.5) * s
        ax[0, 1, a], ax[1, 1, a] = d, d * d
        d = x[2] - (cz0 + (a - 1) + 0.5) * s
        ax[0, 2, a], ax[1, 2, a] = d, d * d
        done[0, a] = done[1, a] = done[2, a] = False
    for i in range(3):
        r0 = ax[1, 0, i]
        if r0 > cutoff2:
            continue
        cx = cx0 + i - 1
        ix = (cx >> BLOCK_BITS) - bx
        for j in range(3):
            r1 = r0 + ax[1, 1, j]
            if r1 > cutoff2:
                continue
            cy = cy0 + j - 1
            iy = (cy >> BLOCK_BITS) - by
            for k in range(3):
                if r1 + ax[1, 2, k] > cutoff2:
                    continue
                cz = cz0 + k - 1
                q = 4 * ix + 2 * iy + ((cz >> BLOCK_BITS) - bz)
                b = found[q]
                if b == -2:
                    b = _find_block(keys, vals, _block_key(cx, cy, cz))
                    found[q] = b
                if b < 0:
                    continue
                aid = blocks[b, _local(cx, cy, cz)]
                if aid < 0:
                    continue
                if diagonal:
                    if not done[0, i]:
                        d = ax[0, 0, i]
                        ax[2, 0, i] = np.exp(-0.5 * M[0, 0] * d * d)
                        done[0, i] = True
                    if not done[1, j]:
                        d = ax[0, 1, j]
                        ax[2, 1, j] = np.exp(-0.5 * M[1, 1] * d * d)
                        done[1, j] = True
                    if not done[2, k]:
                        d = ax[0, 2, k]
                        ax[2, 2, k] = np.exp(-0.5 * M[2, 2] * d * d)
                        done[2, k] = True
                    out_v[m] = ax[2, 0, i] * ax[2, 1, j] * ax[2, 2, k]
                else:
                    out_v[m] = _kernel(ax, i, j, k, M, False)
                out_i[m] = aid
                m += 1
    return m


@njit(cache=True, nogil=True)
def bayes_hash(X, s, M, cutoff2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot,
               minibatch):  # fmt: skip
    """`bayes` with each point's features computed as it is visited (as `_learn.sgd_hash`), and
    the minibatch's sums kept beside the weights it touched (issue 18): `slot` (>= the anchors,
    all 0 on entry and on return) holds 1 + an anchor's row in the minibatch's table of (mean,
    gradient sum, curvature sum), so a visit reads and writes that small table, not four arrays
    the size of the map; the features by `_scan.features_bits` (a diagonal L: from the presence
    bits `bits`) or `_features`. A point with no anchor in reach adds to no sum and is skipped.
    The same sums in the same order as `bayes`: the same bits. Each case its own kernel (one loop
    for all ran the default's slower; issue 18, fourteenth pass), the default's `_bayes_fused`."""
    args = (X, s, M, cutoff2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot)
    if M[0, 1] != 0.0 or M[0, 2] != 0.0 or M[1, 2] != 0.0:
        _steps_full(*args, minibatch)
    elif norm != 0:
        _steps_diagonal(*args, minibatch)
    else:
        bayes_fused(X, s, M, cutoff2, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot,
                    minibatch)  # fmt: skip


@njit(cache=True, nogil=True)
def _steps_diagonal(X, s, M, cutoff2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec,
                    slot, minibatch):  # fmt: skip
    _steps(X, s, M, cutoff2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot,
           minibatch, True)  # fmt: skip


@njit(cache=True, nogil=True)
def _steps_full(X, s, M, cutoff2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot,
                minibatch):  # fmt: skip
    _steps(X, s, M, cutoff2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot,
           minibatch, False)  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def _steps(X, s, M, cutoff2, norm, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot,
           minibatch, diag):  # fmt: skip
    """`bayes_hash`'s loop; `diag` (a constant): M is diagonal."""
    weighted = sw.size > 0
    n = X.shape[0]
    cap = min(n, minibatch) * 27
    touched = np.empty(cap, dtype=np.int64)
    loc = np.empty((cap, 3), dtype=np.float64)  # per touched anchor: mu, gradient, curvature
    top_v = np.empty(27, dtype=np.float64)
    top_i = np.empty(27, dtype=np.int32)
    top_t = np.empty(27, dtype=np.int64)
    ax = np.empty((3, 3, 3), dtype=np.float64)
    done = np.zeros((3, 3), dtype=np.bool_)
    found = np.empty(8, dtype=np.int64)
    for e in range(orders.shape[0]):
        for b0 in range(0, n, minibatch):
            b1 = min(n, b0 + minibatch)
            nt = 0
            for ii in range(b0, b1):
                i = orders[e, ii]
                if diag:
                    m = features_bits(
                        X[i], s, M, cutoff2, keys, vals, blocks, bits, top_v, top_i, found, ax
                    )
                else:
                    m = _features(
                        X[i], s, M, diag, cutoff2, keys, vals, blocks, top_v, top_i, found, ax, done
                    )
                if m == 0:  # no anchor in reach: no sum changes (z = 0, nothing to add to)
                    continue
                _normalise(top_v, m, norm)
                z = 0.0
                mass = 0.0
                for j in range(m):
                    a = top_i[j]
                    t = slot[a] - 1
                    if t < 0:  # the minibatch's first visit of anchor a
                        t = nt
                        slot[a] = nt + 1
                        touched[nt] = a
                        loc[nt, 0] = mu[a]
                        loc[nt, 1] = 0.0
                        loc[nt, 2] = 0.0
                        nt += 1
                    top_t[j] = t
                    z += loc[t, 0] * top_v[j]
                    mass += top_v[j]
                err, cur = _visit(z, mass, y[i], sw[i] if weighted else 1.0, weighted)
                for j in range(m):
                    t = top_t[j]
                    loc[t, 1] += err * top_v[j]
                    loc[t, 2] += cur * top_v[j]
            for t in range(nt):  # `_newton` on the table
                a = touched[t]
                prec[a] += loc[t, 2]
                mu[a] -= loc[t, 1] / prec[a]
                slot[a] = 0


def learn(hm: Map, X: np.ndarray, y: np.ndarray, sw: np.ndarray, orders: np.ndarray) -> None:
    """One frame's dataset into `hm` (a HilbertMap with optimiser "bayes"): its means `_w`,
    precisions `_prec`. `bayes`: `_grad` and `_acc` (the AdaGrad sums, unused here) hold the
    per-minibatch gradient and curvature sums; `bayes_hash`: `_grad`'s zeros, read as int32,
    are its `slot` (its sums stay in its own table, and it leaves the zeros as it found them)."""
    st: AnchorStore = hm._store
    p = hm.params
    if st.search == "hash" and p.neighbours >= 27 and orders.shape[0] == 1:
        X = np.ascontiguousarray(X, dtype=np.float64)
        slot = hm._grad.view(np.int32)  # 2 int32 an anchor, all 0 (float 0.0) between calls
        bayes_hash(X, st.spacing, hm._M, st.cutoff**2, hm._norm, *st.lookup(), st.bits, y, sw,
                   orders, hm._w, hm._prec, slot, p.minibatch)  # fmt: skip
    else:
        rest = (y, sw, orders, hm._w, hm._prec, hm._grad, hm._acc, hm._mark, p.minibatch)
        bayes(*st.features(X, hm._M, p.neighbours, hm._norm), *rest)


def state(hm: Map) -> dict[str, np.ndarray]:
    """The precisions to save with a Bayesian map (nothing for an SGD map: its file unchanged)."""
    if hm.params.optimiser == "sgd":
        return {}
    return {"precision": hm._prec[: hm.num_anchors].copy()}


def restore(hm: Map, s: dict[str, np.ndarray], n: int) -> None:
    """The precisions of a saved state; a state without them (an SGD map's, or one saved before
    the optimiser) starts every anchor at the prior precision."""
    prec = s.get("precision")
    if prec is None:
        hm._prec[:n] = hm.params.bayes_prior
        return
    if prec.shape != (n,) or not np.all(np.isfinite(prec)) or not np.all(prec > 0):
        raise InputError("Hilbert map state: corrupt precision array")
    hm._prec[:n] = prec


# -- the moderated readout (optimiser "bayes_moderated") ---------------------------------------
# P = sigmoid(z / sqrt(1 + pi/8 v)), z = mu . phi, v = sum_a phi_a^2 / lambda_a (MacKay's probit
# approximation of the predictive mean under the diagonal posterior): a logit built on little
# evidence is pulled towards 0.5. At temperature T the means are mu / T, the variance is not.
_PI8 = np.pi / 8.0


@njit(cache=True, nogil=True)
def predict_moderated(idx, val, w, prec, prior, band):
    """The moderated P(occupied) (`_readout` of the moderated logit) for precomputed features."""
    n, K = idx.shape
    out = np.empty(n, dtype=np.float64)
    for i in range(n):
        z = 0.0
        mass = 0.0
        var = 0.0
        for j in range(K):
            a = idx[i, j]
            if a < 0:
                break
            z += w[a] * val[i, j]
            mass += val[i, j]
            var += val[i, j] * val[i, j] / prec[a]
        out[i] = _readout(z / np.sqrt(1.0 + _PI8 * var), mass, prior, band)
    return out


@njit(cache=True, nogil=True)
def splat_moderated(anchor_cells, n, s, w, prec, M, cutoff2, origin, res, shape, norm, prior,
                    band):  # fmt: skip
    """`_learn.splat_grid`, moderated: each anchor splats w k, k and k^2 / lambda."""
    num = np.zeros((shape[0], shape[1], shape[2]))
    den = np.zeros((shape[0], shape[1], shape[2]))
    var = np.zeros((shape[0], shape[1], shape[2]))
    cutoff = np.sqrt(cutoff2)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for a in range(n):
        for ax in range(3):
            c = (anchor_cells[a, ax] + 0.5) * s
            lo[ax] = max(0, np.int64(np.ceil((c - cutoff - origin[ax]) / res)) - 1)
            hi[ax] = min(shape[ax] - 1, np.int64(np.floor((c + cutoff - origin[ax]) / res)) + 1)
        for i in range(lo[0], hi[0] + 1):
            d0 = origin[0] + res * i - (anchor_cells[a, 0] + 0.5) * s
            for j in range(lo[1], hi[1] + 1):
                d1 = origin[1] + res * j - (anchor_cells[a, 1] + 0.5) * s
                for k in range(lo[2], hi[2] + 1):
                    d2 = origin[2] + res * k - (anchor_cells[a, 2] + 0.5) * s
                    q = _quad_d(d0, d1, d2, M, cutoff2)
                    if q >= 0.0:
                        kv = np.exp(-0.5 * q)
                        num[i, j, k] += w[a] * kv
                        den[i, j, k] += kv
                        var[i, j, k] += kv * kv / prec[a]
    out = np.empty((shape[0], shape[1], shape[2]), dtype=np.float32)
    for i in range(shape[0]):
        for j in range(shape[1]):
            for k in range(shape[2]):
                z, mass, v = num[i, j, k], den[i, j, k], var[i, j, k]
                if norm == 1 and mass > 1.0:
                    z /= mass
                    v /= mass * mass
                    mass = 1.0
                out[i, j, k] = _readout(z / np.sqrt(1.0 + _PI8 * v), mass, prior, band)
    return out


def query_moderated(hm: Map, X: np.ndarray, w: np.ndarray, readout) -> np.ndarray:
    """The moderated P(occupied) (n,) at points X (n,3) of `hm` with (scaled) means `w`."""
    st, p = hm._store, hm.params
    idx, val = st.features(np.ascontiguousarray(X, dtype=np.float64), hm._M, p.neighbours, hm._norm)
    return predict_moderated(idx, val, w, hm._prec, *readout)


def grid_moderated(hm: Map, w: np.ndarray, readout, spec: GridSpec) -> np.ndarray:
    """The moderated P(occupied) at the cell centres of `spec` (float32), by splatting."""
    st = hm._store
    return splat_moderated(
        st.cells, st.size, st.spacing, w, hm._prec, hm._M, st.cutoff**2,
        np.asarray(spec.origin, dtype=np.float64), float(spec.resolution),
        np.asarray(spec.shape, dtype=np.int64), hm._norm, *readout,
    )  # fmt: skip
