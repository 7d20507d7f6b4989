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

import numpy as np
from numba import njit

from hfrecon.errors import InputError
from hfrecon.mapping._kernels import _hash_all, _normalise, new_cache

# numba caches a kernel on its own file's stamp only; these kernels inline _kernels' code,
# so this file must change whenever _kernels.py does (tests/test_numba_stamps.py checks)
INLINED_SOURCES = {"_kernels.py": "23bc0d5728df0197"}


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


@njit(cache=True, nogil=True)
def bayes_hash(X, s, M, cutoff2, norm, keys, vals, blocks, y, sw, orders, mu, prec, grad, curv,
               mark, minibatch):  # fmt: skip
    """`bayes` with each point's features computed as it is visited (as `_learn.sgd_hash`)."""
    weighted = sw.size > 0
    n = X.shape[0]
    touched = np.empty(min(n, minibatch) * 27, dtype=np.int64)
    top_v = np.empty(27, dtype=np.float64)
    top_i = np.empty(27, dtype=np.int32)
    ax = np.empty((3, 3, 3), dtype=np.float64)
    diag = M[0, 1] == 0.0 and M[0, 2] == 0.0 and M[1, 2] == 0.0
    cache = new_cache()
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
                mass = 0.0
                for j in range(m):
                    z += mu[top_i[j]] * top_v[j]
                    mass += top_v[j]
                err, cur = _visit(z, mass, y[i], sw[i] if weighted else 1.0, weighted)
                for j in range(m):
                    a = top_i[j]
                    if not mark[a]:
                        mark[a] = True
                        touched[nt] = a
                        nt += 1
                    grad[a] += err * top_v[j]
                    curv[a] += cur * top_v[j]
            _newton(touched, nt, mu, prec, grad, curv, mark)


def learn(hm, X: np.ndarray, y: np.ndarray, sw: np.ndarray, orders: np.ndarray) -> None:
    """One frame's dataset into `hm` (a HilbertMap with optimiser "bayes"): its means `_w`,
    precisions `_prec`; `_grad` and `_acc` (the AdaGrad sums, unused here) hold the per-minibatch
    gradient and curvature sums."""
    st, p = hm._store, hm.params
    rest = (y, sw, orders, hm._w, hm._prec, hm._grad, hm._acc, hm._mark, p.minibatch)
    if st.search == "hash" and p.neighbours >= 27 and orders.shape[0] == 1:
        X = np.ascontiguousarray(X, dtype=np.float64)
        bayes_hash(X, st.spacing, hm._M, st.cutoff**2, hm._norm, *st.lookup(), *rest)
    else:
        bayes(*st.features(X, hm._M, p.neighbours, hm._norm), *rest)


def state(hm) -> dict[str, np.ndarray]:
    """The precisions to save with a Bayesian map (nothing for an SGD map: its file unchanged)."""
    if hm.params.optimiser != "bayes":
        return {}
    return {"precision": hm._prec[: hm.num_anchors].copy()}


def restore(hm, s: dict[str, np.ndarray], n: int) -> None:
    """The precisions of a saved state; a state without them (an SGD map's, or one saved before
    the optimiser) starts every anchor at the prior precision."""
    prec = s.get("precision")
    if prec is None:
        hm._prec[:n] = hm.params.bayes_prior
        return
    if prec.shape != (n,) or not np.all(np.isfinite(prec)) or not np.all(prec > 0):
        raise InputError("Hilbert map state: corrupt precision array")
    hm._prec[:n] = prec
