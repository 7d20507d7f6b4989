"""Numba kernels of the output frames and the voxel clouds (issue 18), at module level so
that numba's on-disk cache holds them across runs (a kernel defined inside a function that
calls another one is compiled again in every process). Imported on first use by
hfrecon.distance, hfrecon.meshing and hfrecon.workspace, so importing those stays light."""

from __future__ import annotations

import numba
import numpy as np

from hfrecon import jit_signals

jit_signals.install()  # before the kernels compile: Ctrl-C waits for numba


@numba.njit(cache=True, nogil=True)
def envelope(f, n, out, v, z, inf):
    # out[p] = min_q (p - q)^2 + f[q] over the finite f[q] (inf: none)
    k = -1
    for q in range(n):
        fq = f[q]
        if fq >= inf:
            continue
        while k >= 0:
            r = v[k]
            s = ((fq + q * q) - (f[r] + r * r)) / (2.0 * q - 2.0 * r)
            if s <= z[k]:
                k -= 1
            else:
                break
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -np.inf
        else:
            r = v[k]
            s = ((fq + q * q) - (f[r] + r * r)) / (2.0 * q - 2.0 * r)
            k += 1
            v[k] = q
            z[k] = s
        z[k + 1] = np.inf
    if k < 0:
        for p in range(n):
            out[p] = inf
        return
    j = 0
    for p in range(n):
        while z[j + 1] < p:
            j += 1
        r = v[j]
        out[p] = (p - r) * (p - r) + f[r]


@numba.njit(cache=True, nogil=True)
def edt_squared(zero):
    nx, ny, nz = zero.shape
    inf = np.int64(1) << 62
    d = np.empty((nx, ny, nz), np.int64)
    for i in range(nx):  # along z: the distance to the nearest zero on the line
        for j in range(ny):
            last = -1
            for k in range(nz):
                if zero[i, j, k]:
                    last = k
                    d[i, j, k] = 0
                else:
                    d[i, j, k] = k - last if last >= 0 else inf
            last = -1
            for k in range(nz - 1, -1, -1):
                if zero[i, j, k]:
                    last = k
                elif last >= 0 and last - k < d[i, j, k]:
                    d[i, j, k] = last - k
            for k in range(nz):
                if d[i, j, k] < inf:
                    d[i, j, k] = d[i, j, k] * d[i, j, k]
    m = max(nx, ny)
    f = np.empty(m, np.int64)
    out = np.empty(m, np.int64)
    v = np.empty(m, np.int64)
    z = np.empty(m + 1, np.float64)
    for i in range(nx):  # along y
        for k in range(nz):
            for j in range(ny):
                f[j] = d[i, j, k]
            envelope(f, ny, out, v, z, inf)
            for j in range(ny):
                d[i, j, k] = out[j]
    for j in range(ny):  # along x
        for k in range(nz):
            for i in range(nx):
                f[i] = d[i, j, k]
            envelope(f, nx, out, v, z, inf)
            for i in range(nx):
                d[i, j, k] = out[i]
    return d


@numba.njit(cache=True, nogil=True)
def component_sizes(n, faces):
    parent = np.arange(n)
    for f in range(faces.shape[0]):
        for e in range(2):  # the edges (0, 1) and (1, 2)
            a, b = faces[f, e], faces[f, e + 1]
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            while parent[b] != b:
                parent[b] = parent[parent[b]]
                b = parent[b]
            if a != b:
                parent[max(a, b)] = min(a, b)
    root = np.empty(faces.shape[0], np.int64)
    count = np.zeros(n, np.int64)
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        while parent[a] != a:
            a = parent[a]
        root[f] = a
        count[a] += 1
    out = np.empty(faces.shape[0], np.int64)
    for f in range(faces.shape[0]):
        out[f] = count[root[f]]
    return out


@numba.njit(cache=True, nogil=True)
def clean_faces(n, faces, min_faces):
    # meshing.clean's faces: no repeated vertex, components of >= min_faces faces (if > 0),
    # renumbered over the vertices they use, in order; and which vertices those are
    keep = np.empty(faces.shape[0], np.bool_)
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        keep[f] = a != b and b != c and a != c
    f1 = faces[keep]
    if min_faces > 0 and f1.shape[0]:
        f1 = f1[component_sizes(n, f1) >= min_faces]
    used = np.zeros(n, np.bool_)
    for f in range(f1.shape[0]):
        for e in range(3):
            used[f1[f, e]] = True
    index = np.empty(n, np.int64)
    k = 0
    for v in range(n):
        index[v] = k - 1 if not used[v] else k
        k += used[v]
    out = np.empty((f1.shape[0], 3), np.int64)
    for f in range(f1.shape[0]):
        for e in range(3):
            out[f, e] = index[f1[f, e]]
    return used, out


@numba.njit(cache=True, nogil=True)
def set_insert(table, full, keys, new):
    mask = np.uint64(len(table) - 1)
    added = 0
    for i in range(len(keys)):
        k = keys[i]
        h = (np.uint64(k) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(29)
        h &= mask
        while full[h] and table[h] != k:
            h = (h + np.uint64(1)) & mask
        new[i] = not full[h]
        if new[i]:
            full[h] = True
            table[h] = k
            added += 1
    return added


# Trilinear interpolation as scipy.ndimage.map_coordinates(order=1, mode="nearest") computes it,
# to the bit, for coordinates inside [0, n - 1] on axes of n >= 2 cells (`inside_lattice`; the
# callers send anything else to scipy): per axis i = floor(c), x = c - i, weights w0 = 1 - x and
# w1 = 1 - w0 (the spline weights sum to 1 by construction), the second node i + 1 or, at c = n - 1,
# n - 2 (its weight is then 0); the value is the sum over the 8 corners, the last axis fastest, of
# ((v w_a) w_b) w_c in float64, from 0 (tested against scipy bit for bit).


def inside_lattice(shape, axes) -> bool:
    """Whether every coordinate of `axes` (one array per axis, any shape) lies in [0, n - 1] of
    its axis of `shape`, and every axis has 2 cells or more (NaN: False)."""
    return all(
        n >= 2 and a.size > 0 and bool(np.all((a >= 0.0) & (a <= n - 1)))
        for n, a in zip(shape, axes, strict=True)
    )


@numba.njit(cache=True, nogil=True)
def _axis(c, n):
    i = int(np.floor(c))
    w0 = 1.0 - (c - np.floor(c))
    j = i + 1
    if j >= n:
        j = n - 2
    return i, j, w0, 1.0 - w0


@numba.njit(cache=True, nogil=True)
def _corners(v, i0, j0, a0, b0, i1, j1, a1, b1, i2, j2, a2, b2):
    t = 0.0
    for p in range(2):
        x, wx = (i0, a0) if p == 0 else (j0, b0)
        for q in range(2):
            y, wy = (i1, a1) if q == 0 else (j1, b1)
            for r in range(2):
                z, wz = (i2, a2) if r == 0 else (j2, b2)
                coeff = np.float64(v[x, y, z])
                coeff *= wx
                coeff *= wy
                coeff *= wz
                t += coeff
    return t


@numba.njit(cache=True, nogil=True)
def trilinear_points(v, coords):
    """v (n0, n1, n2), coords (3, N) float64 index coordinates -> (N,) float64."""
    n0, n1, n2 = v.shape
    m = coords.shape[1]
    out = np.empty(m, np.float64)
    for k in range(m):
        i0, j0, a0, b0 = _axis(coords[0, k], n0)
        i1, j1, a1, b1 = _axis(coords[1, k], n1)
        i2, j2, a2, b2 = _axis(coords[2, k], n2)
        out[k] = _corners(v, i0, j0, a0, b0, i1, j1, a1, b1, i2, j2, a2, b2)
    return out


@numba.njit(cache=True, nogil=True)
def _axis_table(ax, n):
    """`_axis` at every coordinate of `ax`: nodes (m, 2) int64 and weights (m, 2) float64."""
    k = np.empty((len(ax), 2), np.int64)
    w = np.empty((len(ax), 2), np.float64)
    for b in range(len(ax)):
        k[b, 0], k[b, 1], w[b, 0], w[b, 1] = _axis(ax[b], n)
    return k, w


@numba.njit(cache=True, nogil=True)
def trilinear_lattice(v, ax0, ax1, ax2):
    """v (n0, n1, n2) at every (ax0[a], ax1[b], ax2[c]) index coordinate -> (len(ax0), len(ax1),
    len(ax2)) float64: map_coordinates of their meshgrid (indexing "ij")."""
    n0, n1, n2 = v.shape
    out = np.empty((len(ax0), len(ax1), len(ax2)), np.float64)
    k1, w1 = _axis_table(ax1, n1)
    k2, w2 = _axis_table(ax2, n2)
    for a in range(len(ax0)):
        i0, j0, a0, b0 = _axis(ax0[a], n0)
        for b in range(len(ax1)):
            for c in range(len(ax2)):
                out[a, b, c] = _corners(
                    v, i0, j0, a0, b0, k1[b, 0], k1[b, 1], w1[b, 0], w1[b, 1],
                    k2[c, 0], k2[c, 1], w2[c, 0], w2[c, 1],
                )  # fmt: skip
    return out
