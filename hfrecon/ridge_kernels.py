"""Numba kernels of `meshing.ridge_thin` (issue 18): the Hessian of the smoothed field at the
candidate cells by np.gradient's own operations, and the ridge test decided without LAPACK
wherever a rigorous error bound shows it cannot differ from numpy's `eigh`.

`ridge_thin` keeps a cell when the smallest eigenvalue of its Hessian is < 0 and the field at
the cell is >= the field one cell either way along that eigenvalue's eigenvector (trilinear).
`decide` computes the eigenpair here (a closed form, then its Rayleigh quotient and residual)
and bounds how far numpy's eigh (LAPACK dsyevd, backward stable: an exact eigenpair of A + E
with |E| a few ulps of |A|, allowed here 1e-10 |A|_F) can be from it:

- the eigenvalue: lambda_0 <= rho (the Rayleigh quotient); with u1, u2 an orthonormal basis of
  v's complement and mu the smaller eigenvalue of their 2 x 2 block, every other eigenvalue is
  >= mu - |r| and lambda_0 is in rho +- |r| once those intervals are apart (Weyl on the block
  matrix, whose off-diagonal part has norm <= |r|);
- the eigenvector: sin(v, v_0) <= |r| / (lambda_1 - rho) (Davis and Kahan), LAPACK's within
  |E| / (gap - 2|E|), so the two vectors (up to the sign, which the two-sided test ignores)
  are <= phi apart;
- the trilinear field moves by <= R sqrt(3) phi where R is the field's range over the nodes
  the points can read (the 3^3 around the cell while both vectors stay within one cell of it,
  else the 5^3), plus a few ulps of rounding.

A cell is decided (keep / off) only when its comparisons clear those bounds; every other cell
is marked for numpy's eigh, so `ridge_thin` returns the very bytes it returned with eigh on all
(tested against the dense definition and against eigh on every cell)."""

from __future__ import annotations

import math

import numba
import numpy as np

from hfrecon import jit_signals

jit_signals.install()  # before the kernels compile: Ctrl-C waits for numba

KEEP, OFF, UNSURE = 0, 1, 2
_SLOP = 1e-10  # |E| / |A|_F allowed for LAPACK's eigenpair (dsyevd's is a few ulps)


@numba.njit(cache=True, nogil=True, inline="always")
def _grad(s, p0, p1, p2, i):
    # np.gradient(s)[i] at (p0, p1, p2): unit spacing, first-order one-sided at the ends
    n = s.shape[i]
    k = p0 if i == 0 else (p1 if i == 1 else p2)
    d0 = 1 if i == 0 else 0
    d1 = 1 if i == 1 else 0
    d2 = 1 if i == 2 else 0
    if 0 < k < n - 1:
        return (s[p0 + d0, p1 + d1, p2 + d2] - s[p0 - d0, p1 - d1, p2 - d2]) / 2.0
    if k == 0:
        return (s[p0 + d0, p1 + d1, p2 + d2] - s[p0, p1, p2]) / 1.0
    return (s[p0, p1, p2] - s[p0 - d0, p1 - d1, p2 - d2]) / 1.0


@numba.njit(cache=True, nogil=True)
def hessians(s, cand):
    """0.5 (H + H^T) with H[:, i, j] = np.gradient(np.gradient(s)[i])[j] at the integer points
    `cand` (M, 3): the same operations as numpy's in the same order (so the same bits), without
    the whole-box gradient arrays. Every axis of `s` must have >= 2 cells."""
    m_all = cand.shape[0]
    h = np.empty((3, 3))
    out = np.empty((m_all, 3, 3))
    for m in range(m_all):
        c0, c1, c2 = cand[m, 0], cand[m, 1], cand[m, 2]
        for j in range(3):
            n = s.shape[j]
            k = c0 if j == 0 else (c1 if j == 1 else c2)
            e0 = 1 if j == 0 else 0
            e1 = 1 if j == 1 else 0
            e2 = 1 if j == 2 else 0
            for i in range(3):
                if 0 < k < n - 1:
                    a = _grad(s, c0 + e0, c1 + e1, c2 + e2, i)
                    b = _grad(s, c0 - e0, c1 - e1, c2 - e2, i)
                    h[i, j] = (a - b) / 2.0
                elif k == 0:
                    a = _grad(s, c0 + e0, c1 + e1, c2 + e2, i)
                    h[i, j] = (a - _grad(s, c0, c1, c2, i)) / 1.0
                else:
                    b = _grad(s, c0 - e0, c1 - e1, c2 - e2, i)
                    h[i, j] = (_grad(s, c0, c1, c2, i) - b) / 1.0
        for i in range(3):
            for j in range(3):
                out[m, i, j] = 0.5 * (h[i, j] + h[j, i])
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _smallest_eigenvalue(a00, a11, a22, a01, a02, a12):
    # the trigonometric closed form (Smith 1961); only an estimate: `decide` bounds its error
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    if p1 == 0.0:
        return min(a00, min(a11, a22))
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02))  # fmt: skip
    r = det / (2.0 * p * p * p)
    r = min(1.0, max(-1.0, r))
    phi = math.acos(r) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _tri(s, x0, x1, x2):
    # trilinear interpolation, coordinates clamped to the lattice (mode "nearest")
    n0, n1, n2 = s.shape
    x0 = min(max(x0, 0.0), n0 - 1.0)
    x1 = min(max(x1, 0.0), n1 - 1.0)
    x2 = min(max(x2, 0.0), n2 - 1.0)
    i0, i1, i2 = min(int(x0), n0 - 2), min(int(x1), n1 - 2), min(int(x2), n2 - 2)
    f0, f1, f2 = x0 - i0, x1 - i1, x2 - i2
    acc = 0.0
    for d0 in range(2):
        w0 = f0 if d0 else 1.0 - f0
        for d1 in range(2):
            w1 = f1 if d1 else 1.0 - f1
            for d2 in range(2):
                w2 = f2 if d2 else 1.0 - f2
                acc += s[i0 + d0, i1 + d1, i2 + d2] * (w0 * w1 * w2)
    return acc


@numba.njit(cache=True, nogil=True)
def decide(s, cand, hs):
    """Per candidate KEEP, OFF or UNSURE (left to numpy's eigh): the ridge test of
    `meshing.ridge_thin` on the symmetric Hessians `hs` (M, 3, 3) of `s` at `cand` (M, 3),
    decided only where the bounds of the module's docstring prove numpy's answer."""
    n0, n1, n2 = s.shape
    out = np.empty(cand.shape[0], np.int8)
    v = np.empty(3)
    av = np.empty(3)
    u1 = np.empty(3)
    u2 = np.empty(3)
    for m in range(cand.shape[0]):
        a00, a11, a22 = hs[m, 0, 0], hs[m, 1, 1], hs[m, 2, 2]
        a01, a02, a12 = hs[m, 0, 1], hs[m, 0, 2], hs[m, 1, 2]
        nrm2 = a00 * a00 + a11 * a11 + a22 * a22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)
        if not np.isfinite(nrm2) or nrm2 > 1e300:
            out[m] = UNSURE
            continue
        if nrm2 == 0.0:  # the zero matrix: eigh's eigenvalues are 0, not < 0
            out[m] = OFF
            continue
        nrm = math.sqrt(nrm2)
        slop = _SLOP * nrm
        # Gershgorin: every eigenvalue > slop, so LAPACK's smallest is > 0
        g0, g1 = a00 - abs(a01) - abs(a02), a11 - abs(a01) - abs(a12)
        g = min(g0, min(g1, a22 - abs(a02) - abs(a12)))
        if g > slop:
            out[m] = OFF
            continue
        lam = _smallest_eigenvalue(a00, a11, a22, a01, a02, a12)
        # the eigenvector: the longest cross product of two rows of A - lam I
        r0x, r0y, r0z = a00 - lam, a01, a02
        r1x, r1y, r1z = a01, a11 - lam, a12
        r2x, r2y, r2z = a02, a12, a22 - lam
        best = -1.0
        for k in range(3):
            if k == 0:
                cx, cy, cz = r0y * r1z - r0z * r1y, r0z * r1x - r0x * r1z, r0x * r1y - r0y * r1x
            elif k == 1:
                cx, cy, cz = r0y * r2z - r0z * r2y, r0z * r2x - r0x * r2z, r0x * r2y - r0y * r2x
            else:
                cx, cy, cz = r1y * r2z - r1z * r2y, r1z * r2x - r1x * r2z, r1x * r2y - r1y * r2x
            c2 = cx * cx + cy * cy + cz * cz
            if c2 > best:
                best, v[0], v[1], v[2] = c2, cx, cy, cz
        if not best > 0.0 or not np.isfinite(best):
            out[m] = UNSURE
            continue
        inv = 1.0 / math.sqrt(best)
        v[0], v[1], v[2] = v[0] * inv, v[1] * inv, v[2] * inv
        av[0] = a00 * v[0] + a01 * v[1] + a02 * v[2]
        av[1] = a01 * v[0] + a11 * v[1] + a12 * v[2]
        av[2] = a02 * v[0] + a12 * v[1] + a22 * v[2]
        rho = v[0] * av[0] + v[1] * av[1] + v[2] * av[2]
        res = math.sqrt((av[0] - rho * v[0]) ** 2 + (av[1] - rho * v[1]) ** 2
                        + (av[2] - rho * v[2]) ** 2) + 1e-12 * nrm  # fmt: skip
        negative = rho + slop < 0.0  # lambda_0 <= rho: LAPACK's < 0
        # an orthonormal basis of v's complement and the 2 x 2 block there
        x0, x1, x2 = abs(v[0]), abs(v[1]), abs(v[2])
        k = 0 if x0 <= x1 and x0 <= x2 else (1 if x1 <= x2 else 2)
        ex, ey, ez = (1.0 if k == 0 else 0.0), (1.0 if k == 1 else 0.0), (1.0 if k == 2 else 0.0)
        u1[0], u1[1], u1[2] = v[1] * ez - v[2] * ey, v[2] * ex - v[0] * ez, v[0] * ey - v[1] * ex
        inv = 1.0 / math.sqrt(u1[0] ** 2 + u1[1] ** 2 + u1[2] ** 2)
        u1[0], u1[1], u1[2] = u1[0] * inv, u1[1] * inv, u1[2] * inv
        u2[0] = v[1] * u1[2] - v[2] * u1[1]
        u2[1] = v[2] * u1[0] - v[0] * u1[2]
        u2[2] = v[0] * u1[1] - v[1] * u1[0]
        c00 = c11 = c01 = 0.0
        for i in range(3):
            for j in range(3):
                aij = hs[m, i, j]
                c00 += u1[i] * aij * u1[j]
                c11 += u2[i] * aij * u2[j]
                c01 += u1[i] * aij * u2[j]
        mu = 0.5 * (c00 + c11) - math.sqrt(0.25 * (c00 - c11) ** 2 + c01 * c01)
        rest = mu - res - slop  # every other eigenvalue is above this
        gap = rest - (rho + res + slop)  # > 0: lambda_0 is alone in rho +- res
        if gap > 0.0 and rho - res - slop > 0.0:
            out[m] = OFF
            continue
        if not gap > 4.0 * slop:
            out[m] = UNSURE
            continue
        phi = 0.5 * math.pi * (res / (rest - rho) + slop / (gap - 2.0 * slop)) + 1e-12
        if not phi < 0.5:
            out[m] = UNSURE
            continue
        c0, c1, c2 = cand[m, 0], cand[m, 1], cand[m, 2]
        # the nodes the two vectors' points can read: the 3^3 around the cell while every
        # coordinate stays within one cell of it (|v_i| + phi <= 1), else the 5^3
        r = 1 if max(abs(v[0]), max(abs(v[1]), abs(v[2]))) + phi <= 1.0 - 1e-9 else 2
        lo_v, hi_v, big = np.inf, -np.inf, 0.0
        for i in range(max(c0 - r, 0), min(c0 + r + 1, n0)):
            for j in range(max(c1 - r, 0), min(c1 + r + 1, n1)):
                for q in range(max(c2 - r, 0), min(c2 + r + 1, n2)):
                    x = s[i, j, q]
                    lo_v, hi_v, big = min(lo_v, x), max(hi_v, x), max(big, abs(x))
        margin = (hi_v - lo_v) * math.sqrt(3.0) * phi * (1.0 + 1e-9) + 1e-12 * big + 1e-300
        here = s[c0, c1, c2]
        ahead = _tri(s, c0 + v[0], c1 + v[1], c2 + v[2])
        behind = _tri(s, c0 - v[0], c1 - v[1], c2 - v[2])
        if ahead - here > margin or behind - here > margin:
            out[m] = OFF
        elif here - ahead > margin and here - behind > margin and negative:
            out[m] = KEEP
        else:
            out[m] = UNSURE
    return out
